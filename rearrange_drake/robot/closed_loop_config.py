"""The scenario's ``closed_loop`` section: how the planner system runs the loop (SI units).

Loaded with the rest of the Scenario by Drake's typed YAML loader, e.g.::

    closed_loop:
      algorithm: ils
      deviation_m: 0.002
      replan_time_s: 3.0
      max_sim_time_s: 1800
"""

# No ``from __future__ import annotations``: Drake's yaml_load_typed reads field types at run time.
import dataclasses as dc
import math
from typing import Optional

from ..core.planning import ALGORITHMS
from ..core.planning.replanning import PLANNER_OVERRIDES
from ..core.problem import check_planner_value


HARDWARE_OBSERVE_S = 0.5
"""``observe_s`` on hardware when the scenario leaves it unset: a real camera's estimates are
noisier than rendered ones (``ClosedLoopConfig.observe_s``)."""


def resolved_planning_clock(config: "ClosedLoopConfig", *, hardware: bool) -> str:
    """The clock ``config``'s planning budgets count: its ``planning_clock``, or when None
    ``cpu`` in simulation and ``wall`` on hardware."""
    if config.planning_clock is not None:
        return config.planning_clock
    return "wall" if hardware else "cpu"


def resolved_observe_s(config: "ClosedLoopConfig", *, hardware: bool) -> float:
    """The averaging window (s) ``config`` asks for: its ``observe_s``, or when None 0 in
    simulation and :data:`HARDWARE_OBSERVE_S` on hardware."""
    if config.observe_s is not None:
        return float(config.observe_s)
    return HARDWARE_OBSERVE_S if hardware else 0.0


@dc.dataclass
class ClosedLoopConfig:
    """Settings of :class:`~rearrange_drake.robot.systems.rearrangement_planner.RearrangementPlanner`.

    Planning (the problem's own planner parameters are used for the search itself):

    - ``algorithm``: ``ils`` (Iterated Local Search) or ``egreedy`` (the paper's real-robot policy).
    - ``stall_algorithm``: the algorithm of the replans after a stalled one (None: ``algorithm``),
      until a replan gets somewhere again. ``algorithm: egreedy`` with ``stall_algorithm: ils``
      plans with the paper's real-robot policy while its greedy pushes make progress, and with
      ILS, whose annealed random pushes leave a local minimum, when they stop: in Drake the
      egreedy loop placed 28 of Word-IcRa's 32 blocks in 369 pushes and then stalled; with ILS
      after a stall the same seed never stalled out, and had 22 (most 29) when stopped after 716
      pushes (``benchmarks/closed_loop.md``).
    - ``deviation_m`` / ``deviation_rad``: the plan is followed while every block lands within
      this distance / yaw of the surrogate's prediction; beyond, the rest of the plan is
      repaired (``repair``) or replanned.
    - ``first_plan_time_s``: wall-clock budget of the first plan (None: the problem's time limit);
      ``replan_time_s``: budget of each replan; ``max_iterations``: a cap on policy steps per plan
      (None: none), which makes runs repeatable for a seed when the budgets do not end a search first.
    - ``max_stalled_replans``: replans in a row that find no plan lowering the cost or reaching
      TERMINAL before the run fails (5: a Word-IcRa run stalled at 31/32 with 3, where plans of
      2-14 CPU s from its last state reach TERMINAL, ``benchmarks/closed_loop.md``);
      ``stall_budget_growth``: each replan after a stalled one gets this many times the budget of
      the one before, up to the first plan's (2: 3, 6, 12, 24, 48 s; 1: ``replan_time_s`` every time).
      Simulated time stands still while the planner plans, so a harder state costs wall time only.
    - ``block_margin_m``: planned pushes keep blocks this far inside the planner's block region,
      a margin against the surrogate's per-push error.
    - ``pusher_margin_m``: the pusher may use the table this far beyond the workspace (within
      the table), to push back blocks that real physics carried past the workspace edge.
    - ``goal_margin_m``: plan to, and call the job done at, every goal tolerance less this
      margin (at most half the tolerance): a margin against the estimate's error, so that a
      state seen as solved is solved.
    - ``prepush_clearance_m``: how far behind a block's face the fence lands before a push
      (None: the problem's ``planner.prepush_clearance``, by default 5% of the smallest block
      side); more leaves room for the arm's tracking error, so the fence does not land on the
      block's edge and tip it.
    - ``push_offsets``: the planner's ``push_offsets`` instead of the problem's (None: the
      problem's): ``centre`` samples only pushes whose fence face spans the targeted block's
      centre line, whose turning the Drake plant follows far better than that of pushes on a
      corner (``benchmarks/surrogate_vs_drake.md``); ``full`` is the paper's sampler.
    - ``disturb_penalty_m``: the planner's ``disturb_penalty`` (cost units in metres: weighted
      length) instead of the problem's (None: the problem's): what a greedy push pays for each
      placed block it moves by more than a third of its tolerance, so that plans place blocks
      without nudging the placed ones, which a real plant turns into losses the surrogate does
      not predict (``benchmarks/closed_loop.md``).
    - ``clear_holes``: the planner's ``clear_holes`` instead of the problem's (None: the
      problem's). True (the default): a letter's own block in one of its holes is pushed out
      first while the letter's other blocks wait, so that the letter does not close around it
      (closed-loop runs on letters ended that way: Character N seed 13 in the planar proxy, a
      Word-IcRa run at 31/32 in Drake; the proxy's Character runs: 32/33 with it, 37/40
      without: ``benchmarks/closed_loop.md``). No effect on problems without letter-like goals.
    - ``greedy_distance_m``: the furthest a greedy push travels (the planner's d_g, in metres)
      instead of the problem's (None: the problem's). The surrogate's prediction of a push grows
      worse with its length (Word-IcRa in Drake: 90th percentile of the largest block error 2 mm
      for pushes under 10 mm, 39 mm for 90-100 mm ones); a 40 mm cap did not get further there
      than the problem's 100 mm (``benchmarks/closed_loop.md``).
    - ``random_candidates``: random pushes sampled per random step instead of the problem's
      planner parameter (None: the problem's; 1 is the paper's policy): the one that moves the
      fewest placed blocks by more than a third of their tolerance in the surrogate is executed.
      In the Drake Word-IcRa logs the random pushes the surrogate has disturb placed blocks lost
      95 blocks and placed 11; the others lost 11. It applies to the search's random pushes too,
      which it makes worse at leaving local minima: planar Word-IcRa with 16 and a 1 mm
      ``disturb_penalty_m`` solved 1 of 3 seeds, against 3 of 3 with either alone
      (``benchmarks/closed_loop.md``).
    - ``head_random_candidates``: random pushes sampled for a random push at the head of a
      plan, the one the loop sends when no greedy push sampled from the observed state lowers
      the cost (None: as every random push, ``random_candidates``): the one that moves the
      fewest placed blocks in the surrogate is sent, while the search's other random pushes,
      with which it leaves local minima, stay the planner's. A shorter plan found after
      TERMINAL starts the same way (and with ``greedy_head_steps`` greedy steps).
    - ``head_turn_cost_m_per_rad`` and ``head_greedy_candidates`` K: set, the first greedy push
      of a replan is, of K greedy pushes sampled from the observed state that lower the cost,
      the one the arm reaches soonest from where its last push ended: the least transit
      distance plus ``head_turn_cost_m_per_rad`` times the fence's turn (a quarter turn of the
      wrist costs about as much as 0.35 m of transit on the iiwa, the default;
      ``benchmarks/push_cycle.md``). A replan warm-started from the rest of the plan starts
      with one of that plan's next K pushes, or a greedy push put before them, where that leaves
      the warm start as good. None: as every greedy push (the paper's).
    - ``head_disturb_margin_m`` (metres; needs ``head_turn_cost_m_per_rad``): set, a greedy push
      the loop would follow or repair is not sent if, rolled out on the surrogate from the
      observed state with its line shifted sideways by this much either way, it moves a placed
      block by more than a third of its tolerance: the loop replans, and the replan's head is
      one of the greedy pushes considered that disturbs the fewest placed blocks so, then the
      one the arm reaches soonest. Of the 6490 greedy pushes in nine Drake Word-IcRa logs, the
      4485 that disturb no placed block with 2 mm placed 888 blocks and lost 181; the other
      2005 placed 541 and lost 860. But with 2 mm the loop lost no fewer blocks on Word-IcRa,
      in Drake or in the Box2D proxy (one seed each): the pushes it sent instead lost blocks
      too (``benchmarks/closed_loop.md``). None: off.
    - ``replan_shorten_time_s``: at most this much of each replan after the first goes to
      shortening its plan once TERMINAL (the problem's ``planner.shorten_time_s`` bounds it and
      sets the first plan's; ``benchmarks/plan_length.md``).

    - ``planning_clock``: what ``first_plan_time_s``, ``replan_time_s`` and
      ``replan_shorten_time_s`` count: ``cpu`` (this process's CPU seconds: the same search
      however loaded the machine is; simulated time stands still while the planner plans) or
      ``wall`` (a bounded pause for a real robot). None: ``cpu`` in simulation, ``wall`` on
      hardware. With wall budgets the closed loop's plans got worse as the machine got busier
      (``benchmarks/closed_loop.md``).
    - ``greedy_head_steps``: > 0: the push sent after a replan is random only when no greedy
      push sampled from the observed state lowers the cost: each plan's first this many policy
      steps are greedy, and a warm start drops the leading random pushes of the rest of the plan.
      0: the paper's annealing (a fresh plan's first push is random with probability 0.36) and
      warm starts as they come. In the planar proxy (Sorting-24, 10 seeds side by side) 3 cut
      the random pushes executed from 99 of 975 to 21 of 878 (``benchmarks/closed_loop.md``).
    - ``replan_at_random``: when the push the plan would send next is random, replan from the
      observed state instead of sending it (:class:`~rearrange_drake.core.planning.replanning.ReplanSettings`):
      with ``greedy_head_steps`` > 0 every push sent is then random only when no greedy push
      lowers the cost. False: random pushes in a plan are followed as planned. In the planar
      proxy (10 seeds per problem, side by side) it cut the random pushes executed on
      Sorting-24 from 46 to 16 and its median pushes from 117 to 77, with the same success
      (``benchmarks/closed_loop.md``).

    Execution:

    - ``settle_s``: after a push ends, wait for an estimate at least this much newer before
      deciding (the blocks come to rest, the cameras see them).
    - ``observe_s``: then average the estimates of this many more seconds and decide from the
      average (0: from that one estimate; None: 0 in simulation, :data:`HARDWARE_OBSERVE_S` on
      hardware). Averaging k frames divides independent per-frame noise by sqrt(k); it costs
      ``observe_s`` of robot time per push. It pays where the estimates' noise is a fair
      fraction of ``goal_margin_m``: in the planar proxy with 0.3 mm noise per frame, 0.5 s took
      Separate-25 (tolerance 0.64 mm) from 15 to 20 of 20 runs solved and from 706 to 137
      pushes; the rendered AprilTags' 0.03 mm (``benchmarks/perception.md``) need none.
    - ``confirm_s``: an observation within the goals' tolerances is confirmed by averaging the
      estimates of the next ``confirm_s`` seconds (the blocks at rest): the run is solved only if
      the average is within the tolerances less ``goal_margin_m``, else the loop goes on from the
      average (0: one observation decides, within the tightened tolerances). A block a fraction
      of a millimetre outside its tolerance is otherwise seen inside it by one noisy frame in a
      few, and with noise comparable to the margin no single frame has every block inside the
      tightened tolerances (``benchmarks/closed_loop.md``).
    - ``max_pushes``, ``max_sim_time_s`` (simulated or robot seconds; the paper capped its real
      runs at 30 minutes): the run ends, not solved, past either.
    - ``first_estimate_timeout_s``: a block never seen by then fails the run, naming it.
    - ``max_unseen_s``: a block seen before but not for this long fails the run (tipped over,
      lifted or carried out of view); shorter gaps keep its last estimate.
    - ``period_s``: how often the planner system checks its inputs.
    - ``estimate_while_pushing`` (simulation): keep the AprilTag estimator rendering and
      estimating while a push executes. False (default): it estimates only while no push is
      executing (:class:`~rearrange_drake.robot.systems.estimation_gate.EstimationGate`), since
      the loop decides from estimates made after a push ends; this skips most of the renders.
      Ignored on hardware and with the ``ground_truth`` estimator.
    """

    algorithm: str = "ils"
    stall_algorithm: Optional[str] = None
    engine: str = "quasistatic"
    deviation_m: float = 0.002
    deviation_rad: float = 0.2
    repair: bool = True
    first_plan_time_s: Optional[float] = None
    replan_time_s: float = 3.0
    max_iterations: Optional[int] = None
    max_stalled_replans: int = 5
    stall_budget_growth: float = 2.0
    block_margin_m: float = 0.0
    pusher_margin_m: float = 0.04
    goal_margin_m: float = 0.0002
    replan_shorten_time_s: float = 1.0
    prepush_clearance_m: Optional[float] = None
    push_offsets: Optional[str] = None
    disturb_penalty_m: Optional[float] = None
    clear_holes: Optional[bool] = True
    greedy_distance_m: Optional[float] = None
    random_candidates: Optional[int] = None
    head_random_candidates: Optional[int] = None
    head_turn_cost_m_per_rad: Optional[float] = 0.35
    head_greedy_candidates: int = 8
    head_disturb_margin_m: Optional[float] = None
    planning_clock: Optional[str] = None
    greedy_head_steps: int = 3
    replan_at_random: bool = True
    settle_s: float = 0.2
    observe_s: Optional[float] = None
    confirm_s: float = 1.0
    max_pushes: int = 2000
    max_sim_time_s: float = 1800.0
    first_estimate_timeout_s: float = 5.0
    max_unseen_s: float = 30.0
    period_s: float = 0.05
    estimate_while_pushing: bool = False


def closed_loop_errors(config: ClosedLoopConfig) -> list[tuple[str, str]]:
    """(field, message) for each invalid value of ``config`` (empty when valid)."""
    out = []
    if config.algorithm not in ALGORITHMS:
        out.append(("algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {config.algorithm!r}"))
    if config.stall_algorithm is not None and config.stall_algorithm not in ALGORITHMS:
        out.append(("stall_algorithm", f"must be one of {', '.join(ALGORITHMS)} (or unset), "
                                       f"got {config.stall_algorithm!r}"))
    if config.engine not in ("quasistatic", "box2d"):
        out.append(("engine", f"must be quasistatic or box2d, got {config.engine!r}"))

    def nonneg(name, allow_none=False, positive=False, allow_inf=False):
        v = getattr(config, name)
        if v is None and allow_none:
            return
        ok = isinstance(v, (int, float)) and not math.isnan(v) and (allow_inf or math.isfinite(v))
        ok = ok and (v > 0 if positive else v >= 0)
        if not ok:
            out.append((name, f"must be {'> 0' if positive else '>= 0'}, got {v!r}"))

    nonneg("deviation_m", allow_inf=True)
    nonneg("deviation_rad", allow_inf=True)
    nonneg("first_plan_time_s", allow_none=True, positive=True)
    nonneg("replan_time_s", positive=True)
    nonneg("block_margin_m")
    nonneg("pusher_margin_m")
    nonneg("goal_margin_m")
    nonneg("replan_shorten_time_s")
    nonneg("prepush_clearance_m", allow_none=True)
    nonneg("disturb_penalty_m", allow_none=True)
    nonneg("greedy_distance_m", allow_none=True, positive=True)
    nonneg("head_turn_cost_m_per_rad", allow_none=True)
    nonneg("head_disturb_margin_m", allow_none=True)
    if config.head_disturb_margin_m is not None and config.head_turn_cost_m_per_rad is None:
        out.append(("head_disturb_margin_m", "needs head_turn_cost_m_per_rad (the replan's head is chosen with both)"))
    nonneg("settle_s")
    nonneg("observe_s", allow_none=True)
    nonneg("confirm_s")
    nonneg("max_sim_time_s", positive=True)
    nonneg("first_estimate_timeout_s")
    nonneg("max_unseen_s", positive=True)
    nonneg("period_s", positive=True)
    # those under the planner's own names (not ``NAME_m``), and one under the rule of another
    checks = [(name, name) for name in PLANNER_OVERRIDES] + [("head_random_candidates", "random_candidates")]
    for name, key in checks:
        value = getattr(config, name, None)
        if value is not None:
            try:
                check_planner_value(key, value)
            except ValueError as exc:
                out.append((name, f"{exc} (or unset)"))
    if config.planning_clock not in (None, "cpu", "wall"):
        out.append(("planning_clock", f"must be cpu or wall (or unset), got {config.planning_clock!r}"))
    if not (isinstance(config.greedy_head_steps, int) and config.greedy_head_steps >= 0):
        out.append(("greedy_head_steps", f"must be an integer >= 0, got {config.greedy_head_steps!r}"))
    for name in ("repair", "replan_at_random", "estimate_while_pushing"):
        if not isinstance(getattr(config, name), bool):
            out.append((name, f"must be true or false, got {getattr(config, name)!r}"))
    try:
        check_planner_value("greedy_candidates", config.head_greedy_candidates)
    except ValueError as exc:
        out.append(("head_greedy_candidates", str(exc)))
    for name in ("max_stalled_replans", "max_pushes"):
        v = getattr(config, name)
        if not (isinstance(v, int) and v >= 1):
            out.append((name, f"must be an integer >= 1, got {v!r}"))
    g = config.stall_budget_growth
    if not (isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g) and g >= 1):
        out.append(("stall_budget_growth", f"must be a number >= 1, got {g!r}"))
    if config.max_iterations is not None and not (isinstance(config.max_iterations, int) and config.max_iterations >= 1):
        out.append(("max_iterations", f"must be an integer >= 1, got {config.max_iterations!r}"))
    return out


__all__ = ["ClosedLoopConfig", "HARDWARE_OBSERVE_S", "closed_loop_errors", "resolved_observe_s",
           "resolved_planning_clock"]
