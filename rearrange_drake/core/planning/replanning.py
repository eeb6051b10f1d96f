"""Closed-loop replanning: follow a plan while the world agrees with it, repair or replan when not.

The robot executes one push at a time and observes the blocks after each. :class:`Replanner`
decides, at every push boundary, what to send next:

1. **follow**: the observed state is within ``deviation`` (position, problem units) and
   ``deviation_rad`` (yaw, modulo each block's symmetry) of the state the surrogate predicted
   after the push just executed: send the plan's next push unchanged.
2. **repair**: the state diverged. Re-simulate the rest of the plan from the observed state
   (greedy pushes re-steered to their cost minimum, pushes that became invalid dropped). If the
   repaired plan still reaches TERMINAL, follow it.
3. **replan**: otherwise run the planner (ILS by default) from the observed state with a short
   budget, warm-started from the repaired plan's prefix that lowers the cost most (ILS goes on
   from its end, so a repair that no longer finishes the job is extended, not thrown away).

An aborted push (the arm could not reach it, the fence landed on a block) is recorded as
*forbidden* from the observed state: no plan sent from a state within the deviation of that one
starts with the same push again. When replanning finds nothing that lowers the cost or
reaches TERMINAL, ``max_stalled_replans`` times in a row (each of these replans with a larger
budget when ``stall_budget_growth`` > 1), the loop gives up with a reason that names the blocks
not at goal instead of spending its budget over and over.

Goals are resolved once, in the task; observed states are planned from as they are (blocks a
fraction of a unit into each other, or past the region the planner would keep them in, are
normal observations, not errors). Everything is in the problem's units; random choices come
from generators seeded with ``seed`` and the replan count.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..goals import Goals
from ..problem import Task, check_planner_value
from .actions import Push
from .forbidden import Forbidden, pose_errors, rejecter
from .planner import ALGORITHMS, Planner
from .policy import PlanStep
from .shorten import resimulate
from .transit import HeadTransit, end_pose

DECISIONS = ("follow", "repair", "replan", "solved", "failed")
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


PLANNER_OVERRIDES = ("prepush_clearance", "push_offsets", "disturb_penalty", "clear_holes", "greedy_distance",
                     "random_candidates")
"""The :class:`ReplanSettings` fields that, when not None, replace the problem's planner parameter of
the same name (each checked by :func:`~rearrange_drake.core.problem.check_planner_value`)."""


@dataclass(frozen=True)
class ReplanSettings:
    """How the closed loop plans (problem units; times in seconds of planning, of ``clock``).

    - ``algorithm``: ``ils`` or ``egreedy`` (the problem's parameters for either).
    - ``stall_algorithm``: the algorithm of every replan after a stalled one (None: ``algorithm``),
      until a replan gets somewhere again: e.g. ``egreedy`` while its greedy pushes make
      progress, ``ils``, whose annealed random pushes leave a local minimum, when they do not.
    - ``deviation`` / ``deviation_rad``: the largest position / yaw error of any block against
      the prediction for which the plan is still followed. ``0`` (both) replans or repairs after
      every push; ``inf`` never counts as diverged.
    - ``repair``: try re-simulating the rest of the plan before replanning.
    - ``first_plan_time_s``: budget of the first plan (None: the problem's time limit);
      ``replan_time_s``: budget of each later replan; ``max_iterations``: a cap on policy
      steps per plan instead (None: no cap); with it, and budgets that do not end the search
      first, the loop is deterministic for a seed.
    - ``max_stalled_replans``: consecutive replans that find no plan lowering the cost or
      reaching TERMINAL before the loop fails; ``stall_budget_growth`` g: each replan after a
      stalled one gets g times the budget of the one before (``replan_time_s`` g^k after k
      stalls), up to the first plan's budget (1: the same budget every time).
    - ``block_margin``: pushes must keep blocks this far inside the planner's block region
      (a safety margin against the model's per-push error).
    - ``pusher_bounds``: (xmin, xmax, ymin, ymax) where the pusher may go (None: the workspace);
      a robot can use the table beyond the workspace to bring back blocks pushed past its edge.
    - ``goal_margin``: plan to, and call the job done at, every goal's tolerance less this
      margin (at most half the tolerance), so that a state observed with some error as
      TERMINAL is TERMINAL in truth too.
    - ``shorten_time_s``: at most this long (wall seconds) of each replan after the first goes
      to shortening its plan once it reaches TERMINAL (the problem's ``planner.shorten_time_s``
      bounds it, and bounds the first plan's), so that replans stay quick.
    - ``prepush_clearance``: the planner's pre-push clearance (length units) instead of the
      problem's ``planner.prepush_clearance`` (None: the problem's).
    - ``push_offsets``: the planner's ``push_offsets`` (``full`` | ``centre``) instead of the
      problem's (None: the problem's).
    - ``disturb_penalty``: the planner's ``disturb_penalty`` (cost units) instead of the
      problem's (None: the problem's).
    - ``clear_holes``: the planner's ``clear_holes`` instead of the problem's (None: the
      problem's).
    - ``greedy_distance``: the planner's d_g (length units: the furthest a greedy push travels)
      instead of the problem's (None: the problem's).
    - ``random_candidates``: the planner's ``random_candidates`` (random pushes sampled per
      random step, the one that disturbs the fewest placed blocks executed) instead of the
      problem's (None: the problem's).
    - ``head_random_candidates``: K > 1: a random push at the head of a plan (the one the loop
      sends when no greedy push lowers the cost) is the one of K sampled that disturbs the
      fewest placed blocks; the search's other random pushes stay the planner's (None: the
      planner's ``random_candidates``, as every random push).
    - ``head_turn_cost`` (length units per radian) and ``head_greedy_candidates`` K: set, a
      replan's first greedy push is, of K greedy pushes sampled from the observed state that
      lower the cost, the cheapest for the robot to reach from where its last push ended: the
      distance plus ``head_turn_cost`` times the fence's turn
      (:class:`~rearrange_drake.core.planning.transit.HeadTransit`); a replan warm-started from
      the rest of the plan starts instead with one of the warm start's first K pushes, the
      cheapest to reach that, moved to the front, leaves the warm start as good. None: as every
      greedy push.
    - ``head_disturb_margin`` (length units; needs ``head_turn_cost``): set, the greedy push the
      loop sends should disturb no placed block even with its line shifted sideways by this
      much either way (:meth:`~rearrange_drake.core.planning.policy.EpsilonGreedyPolicy.disturbed_with_margin`,
      rolled out from the observed state). A followed or repaired push that would is not sent:
      the loop replans, and the replan's head is, of the greedy pushes considered (the warm
      start's first ``head_greedy_candidates``, then as many sampled), one that disturbs the
      fewest placed blocks so, then the cheapest to reach; one that disturbs fewer than the
      warm start's head goes first even where the warm start does less after it. The replan's
      push is sent whatever it disturbs. None: the search's pushes as they come.
    - ``clock``: what the planning budgets count: ``wall`` seconds, or ``cpu`` seconds of this
      process (the same search whatever else runs on the machine; the pause of the loop then
      grows with the load).
    - ``greedy_head_steps``: > 0: the push sent after a replan is random only when no greedy
      push sampled from the observed state lowers the cost. Each plan's search takes its first
      this many policy steps from the observed state greedy (``Planner.plan``), and a warm start
      drops the leading random pushes of the rest of the plan (the rest re-simulated without
      them). 0: the paper's annealing from the first step, and warm starts as they come.
    - ``replan_at_random``: a random push is never sent because the plan holds it: when the
      push the plan would send next (followed or repaired) is random, the loop replans from the
      observed state instead (warm-started from the rest of the plan without its leading random
      pushes), so that with ``greedy_head_steps`` > 0 every push sent is random only when no
      greedy push sampled from the observed state lowers the cost. A random push helps a search
      out of a local minimum in the surrogate, where the plan then recovers; executed, it
      scatters placed blocks in ways the surrogate did not predict, and the recovery it was
      planned with is lost at the next divergence. False: random pushes are followed as planned.
    """

    algorithm: str = "ils"
    stall_algorithm: str | None = None
    deviation: float = 2.0
    deviation_rad: float = 0.2
    repair: bool = True
    first_plan_time_s: float | None = None
    replan_time_s: float = 3.0
    max_iterations: int | None = None
    max_stalled_replans: int = 3
    stall_budget_growth: float = 1.0
    block_margin: float = 0.0
    pusher_bounds: tuple[float, float, float, float] | None = None
    engine: str = "quasistatic"
    goal_margin: float = 0.0
    shorten_time_s: float = 1.0
    prepush_clearance: float | None = None
    push_offsets: str | None = None
    disturb_penalty: float | None = None
    clear_holes: bool | None = None
    greedy_distance: float | None = None
    random_candidates: int | None = None
    head_random_candidates: int | None = None
    head_turn_cost: float | None = None
    head_greedy_candidates: int = 8
    head_disturb_margin: float | None = None
    clock: str = "wall"
    greedy_head_steps: int = 0
    replan_at_random: bool = False

    def __post_init__(self):
        for name in ("deviation", "deviation_rad", "replan_time_s", "block_margin", "goal_margin", "shorten_time_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and not math.isnan(v)):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        checks = [(name, name, value) for name, value in self.planner_overrides().items()]
        if self.head_random_candidates is not None:  # the rule of the planner's random_candidates
            checks.append(("head_random_candidates", "random_candidates", self.head_random_candidates))
        for name, key, value in checks:
            try:
                check_planner_value(key, value)
            except ValueError as exc:
                raise ValueError(f"{name} {exc} (or None)") from None
        if self.stall_algorithm is not None and self.stall_algorithm not in ALGORITHMS:
            raise ValueError(f"stall_algorithm must be one of {', '.join(ALGORITHMS)} (or None), "
                             f"got {self.stall_algorithm!r}")
        t = self.head_turn_cost
        if t is not None and not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
            raise ValueError(f"head_turn_cost must be a number >= 0 (or None), got {t!r}")
        try:
            check_planner_value("greedy_candidates", self.head_greedy_candidates)
        except ValueError as exc:
            raise ValueError(f"head_greedy_candidates {exc}") from None
        m = self.head_disturb_margin
        if m is not None:
            if not (isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m) and m >= 0):
                raise ValueError(f"head_disturb_margin must be a number >= 0 (or None), got {m!r}")
            if self.head_turn_cost is None:
                raise ValueError("head_disturb_margin needs head_turn_cost (the replan's head is chosen with both)")
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if not (isinstance(self.greedy_head_steps, int) and self.greedy_head_steps >= 0):
            raise ValueError(f"greedy_head_steps must be an integer >= 0, got {self.greedy_head_steps!r}")
        if self.max_stalled_replans < 1:
            raise ValueError(f"max_stalled_replans must be >= 1, got {self.max_stalled_replans}")
        g = self.stall_budget_growth
        if not (isinstance(g, (int, float)) and math.isfinite(g) and g >= 1):
            raise ValueError(f"stall_budget_growth must be a number >= 1, got {g!r}")

    def planner_overrides(self) -> dict:
        """The planner parameters (:data:`PLANNER_OVERRIDES`) set here, by name, to replace the
        problem's."""
        return {name: getattr(self, name) for name in PLANNER_OVERRIDES if getattr(self, name) is not None}


@dataclass(frozen=True)
class Decision:
    """What to do at a push boundary.

    ``kind``: follow | repair | replan (``step`` is the push to send, with the surrogate's
    predicted state after it), solved, or failed (``reason`` says why). ``plan`` holds the
    pushes after ``step`` (the rest of the current plan). ``planning_wall_s``: time spent
    deciding; ``deviation`` / ``deviation_rad``: the observed error against the last prediction
    (NaN when there was none).
    """

    kind: str
    step: PlanStep | None = None
    plan: tuple[PlanStep, ...] = ()
    reason: str = ""
    planning_wall_s: float = 0.0
    deviation: float = math.nan
    deviation_rad: float = math.nan
    stalled: int = 0
    forbidden: tuple[Forbidden, ...] = ()
    replans: int = 0
    repairs: int = 0


@dataclass(frozen=True)
class LoopMemory:
    """What the replanner carries from one boundary to the next (immutable, so that it can
    live in a simulator's state): the rest of the plan, the push just sent, forbidden pushes,
    the count of consecutive stalled replans, the replan / repair counters, and the algorithm
    of the plan being followed."""

    plan: tuple[PlanStep, ...] = ()
    sent: PlanStep | None = None
    forbidden: tuple[Forbidden, ...] = ()
    stalled: int = 0
    replans: int = 0
    repairs: int = 0
    planned_once: bool = False
    algorithm: str = ""


class Replanner:
    """Decides the next push from observed states (see the module docstring).

    ``task``: the problem with its goals resolved once for the whole run; ``settings``:
    :class:`ReplanSettings`; ``seed``: seeds every plan (plan k uses ``[seed, k]``).
    Stateless between calls apart from caches: what must persist is in :class:`LoopMemory`,
    passed in and returned.
    """

    def __init__(self, task: Task, settings: ReplanSettings | None = None, *, seed: int = 0):
        self.settings = settings or ReplanSettings()
        s = self.settings
        self.task = tightened(task, s.goal_margin)
        self.seed = int(seed)
        params = replace(self.task.problem.planner, **s.planner_overrides())

        def make(algorithm):
            return Planner(self.task, algorithm=algorithm, engine=s.engine, params=params,
                           pusher_bounds=s.pusher_bounds, block_margin=s.block_margin, clock=CLOCKS[s.clock])

        self.planner = make(s.algorithm)
        # the planner of the replans after a stalled one (the same one unless stall_algorithm differs)
        self.stall_planner = (make(s.stall_algorithm) if s.stall_algorithm not in (None, s.algorithm)
                              else self.planner)
        self.goals: Goals = self.planner.engine.goals
        first = self.planner.params
        self._params = {False: first, True: replace(first, shorten_time_s=min(first.shorten_time_s,
                                                                               s.shorten_time_s))}

    def warmup(self) -> float:
        """Load the surrogate's kernels (seconds)."""
        return self.planner.warmup() + (self.stall_planner.warmup() if self.stall_planner is not self.planner else 0.0)

    # ------------------------------------------------------------------ decisions
    def start(self, observed: np.ndarray, memory: LoopMemory = LoopMemory()) -> tuple[Decision, LoopMemory]:
        """The first decision of a run, from the first observation."""
        return self._decide(np.asarray(observed, dtype=np.float64), memory, outcome=None)

    def after_push(self, observed: np.ndarray, memory: LoopMemory, *, aborted: bool) -> tuple[Decision, LoopMemory]:
        """The decision after the push in ``memory.sent`` ended (done, or ``aborted``)."""
        return self._decide(np.asarray(observed, dtype=np.float64), memory,
                            outcome="aborted" if aborted else "done")

    def _decide(self, x: np.ndarray, mem: LoopMemory, outcome: str | None) -> tuple[Decision, LoopMemory]:
        t0 = time.perf_counter()
        s = self.settings
        dev = dev_rad = math.nan
        forbidden = mem.forbidden
        if outcome == "aborted" and mem.sent is not None:
            p = mem.sent.push
            forbidden = forbidden + (Forbidden(x.copy(), (p.start[0], p.start[1]), p.direction,
                                               s.deviation, s.deviation_rad),)
        # forget forbidden pushes from states the world has since left
        forbidden = tuple(f for f in forbidden if f.near(self.task, x))
        if self.goals.is_terminal(x):
            d = Decision("solved", planning_wall_s=time.perf_counter() - t0, forbidden=forbidden,
                         replans=mem.replans, repairs=mem.repairs)
            return d, replace(mem, plan=(), sent=None, forbidden=forbidden)
        plan = mem.plan
        kind = None
        algorithm = mem.algorithm  # a followed or repaired plan keeps its algorithm
        if outcome == "done" and mem.sent is not None and mem.sent.state is not None:
            pos, yaw = pose_errors(self.task, x, mem.sent.state)
            dev, dev_rad = float(pos.max()), float(yaw.max())
            if (dev <= s.deviation and dev_rad <= s.deviation_rad and plan and not self._replan_first(plan)
                    and not self._risky_head(x, plan)):
                kind = "follow"
        if outcome == "aborted":
            plan = mem.plan  # the rest assumed the aborted push happened: repair or replan it
        replans, repairs, stalled = mem.replans, mem.repairs, mem.stalled
        cost_x = self.goals.cost(x)
        if kind is None and s.repair and plan and mem.planned_once:
            repaired = self.resimulate(x, plan)
            # never keep a forbidden push, neither in a repair nor in the warm start
            allowed = self._allowed_prefix(x, repaired, forbidden)
            if (repaired and len(allowed) == len(repaired) and self.goals.is_terminal(repaired[-1].state)
                    and not self._replan_first(repaired) and not self._risky_head(x, repaired)):
                plan, kind = tuple(repaired), "repair"
                repairs += 1
            if (kind is None and (s.greedy_head_steps or s.replan_at_random) and repaired
                    and not repaired[0].push.greedy):
                allowed = self._allowed_prefix(x, self._greedy_headed(x, repaired), forbidden)
            warm = tuple(_best_prefix(allowed, self.goals)) if kind is None else ()
        else:
            warm = ()
        head = self._head_transit(mem, outcome) if kind is None else None
        if head is not None and warm:
            warm = tuple(self._cheaper_head(x, list(warm), head, forbidden,
                                            np.random.default_rng([self.seed, replans + 1, 1])))
        if kind is None:
            replans += 1
            budget = s.first_plan_time_s if not mem.planned_once else self._replan_budget(stalled)
            planner = self.stall_planner if stalled else self.planner
            planner.params = self._params[mem.planned_once]
            algorithm = planner.algorithm
            result = planner.plan(
                x, rng=np.random.default_rng([self.seed, replans]), time_limit_s=budget,
                max_iterations=s.max_iterations, warm_start=list(warm) if self._progress(warm, cost_x) else None,
                forbidden=forbidden, greedy_head_steps=s.greedy_head_steps,
                head_random_candidates=s.head_random_candidates, head_transit=head)
            steps = tuple(result.steps)
            if not self._progress(steps, cost_x):
                stalled += 1
                wall = time.perf_counter() - t0
                reason = self._stall_reason(x, stalled)
                if stalled >= s.max_stalled_replans:
                    d = Decision("failed", reason=reason, planning_wall_s=wall, deviation=dev, deviation_rad=dev_rad,
                                 stalled=stalled, forbidden=forbidden, replans=replans, repairs=repairs)
                    return d, replace(mem, plan=(), sent=None, forbidden=forbidden, stalled=stalled,
                                      replans=replans, repairs=repairs, planned_once=True)
                # nothing improves: try again at the next boundary with a fresh seed, sending
                # the least bad push found (or none)
                if not steps:
                    return self._decide_again(x, mem, forbidden, stalled, replans, repairs, wall, dev, dev_rad)
            else:
                stalled = 0
            plan, kind = steps, "replan"
        else:
            stalled = 0 if kind in ("follow", "repair") and outcome == "done" else stalled
        step, rest = plan[0], tuple(plan[1:])
        wall = time.perf_counter() - t0
        d = Decision(kind, step=step, plan=rest, planning_wall_s=wall, deviation=dev, deviation_rad=dev_rad,
                     stalled=stalled, forbidden=forbidden, replans=replans, repairs=repairs)
        return d, LoopMemory(plan=rest, sent=step, forbidden=forbidden, stalled=stalled, replans=replans,
                             repairs=repairs, planned_once=True, algorithm=algorithm)

    def _decide_again(self, x, mem, forbidden, stalled, replans, repairs, wall, dev, dev_rad):
        """No push at all was found: retry planning immediately (the stall counter bounds it)."""
        mem2 = replace(mem, plan=(), sent=None, forbidden=forbidden, stalled=stalled, replans=replans,
                       repairs=repairs, planned_once=True)
        d, m = self._decide(x, mem2, outcome=None)
        return replace(d, planning_wall_s=d.planning_wall_s + wall,
                       deviation=dev if math.isnan(d.deviation) else d.deviation,
                       deviation_rad=dev_rad if math.isnan(d.deviation_rad) else d.deviation_rad), m

    # ------------------------------------------------------------------ helpers
    def _replan_budget(self, stalled: int) -> float:
        """A replan's budget after ``stalled`` stalled replans in a row: ``replan_time_s`` times
        ``stall_budget_growth`` ** stalled, at most the first plan's (at least ``replan_time_s``)."""
        s = self.settings
        budget = s.replan_time_s * s.stall_budget_growth ** stalled
        cap = s.first_plan_time_s if s.first_plan_time_s is not None else self._params[False].time_limit_s
        return budget if cap is None else min(budget, max(float(cap), s.replan_time_s))

    def _head_transit(self, mem: LoopMemory, outcome: str | None) -> HeadTransit | None:
        """How the replan's first greedy push is chosen (``head_turn_cost``): from where the push
        just sent ended (its start if it was aborted); None before the first push, or unset."""
        s = self.settings
        if s.head_turn_cost is None or mem.sent is None or outcome is None:
            return None
        done = mem.sent.distance if outcome == "done" else 0.0
        return HeadTransit(end_pose(mem.sent.push, done), float(s.head_turn_cost), s.head_greedy_candidates,
                           disturb_margin=s.head_disturb_margin)

    def _head_disturbs(self, x: np.ndarray, step: PlanStep, at_goal: np.ndarray) -> int:
        """The placed blocks (``at_goal`` in ``x``) that ``step``, rolled out from ``x``, disturbs
        with ``head_disturb_margin`` (0 for a random push: the guard is for greedy ones)."""
        if not step.push.greedy or not at_goal.any():
            return 0
        return int(self.planner.policy.disturbed_with_margin(
            x, at_goal, step.state[None], [step.push], np.array([step.distance]),
            margin=self.settings.head_disturb_margin)[0])

    def _risky_head(self, x: np.ndarray, plan) -> bool:
        """Whether the next push of ``plan`` may not be sent as it is: ``head_disturb_margin`` is
        set and that push, rolled out again from the observed ``x``, disturbs placed blocks with
        it (a push that does nothing from ``x`` is left to the loop's other rules)."""
        if self.settings.head_disturb_margin is None or not plan or not plan[0].push.greedy:
            return False
        first = self.resimulate(x, plan[:1])
        return bool(first) and self._head_disturbs(x, first[0], self.goals.status(x)[0]) > 0

    def _cheaper_head(self, x: np.ndarray, warm: list[PlanStep], head: HeadTransit, forbidden,
                      rng: np.random.Generator) -> list[PlanStep]:
        """The warm start ``warm`` (pushes from ``x``) starting with a push cheaper to reach than
        its first (:meth:`HeadTransit.cost`), where that leaves it as good: ends TERMINAL where
        ``warm`` did, else at no higher cost, with no forbidden push. Tried in turn: each of its
        greedy pushes 1 .. ``head.candidates`` - 1, cheapest first, moved to the front (the rest
        re-simulated after it); then the greedy push from ``x`` of ``head.candidates`` sampled
        (with ``rng``) that is cheapest to reach, put before it. ``warm`` itself if none is.
        With ``head.disturb_margin`` set, pushes are ranked by the placed blocks they disturb
        with the margin first (:meth:`_head_disturbs`), then by transit; one that disturbs fewer
        than the warm start's head is taken wherever the re-simulated warm start after it goes
        (the search goes on from there), the "as good" test applies among equals."""
        at_goal = self.goals.status(x)[0]
        guarded = head.disturb_margin is not None

        def key(step: PlanStep) -> tuple[int, float]:  # step rolled out from x
            return (self._head_disturbs(x, step, at_goal) if guarded else 0, head.cost(step.push))

        here = key(warm[0])
        terminal = warm[-1].state is not None and bool(self.goals.is_terminal(warm[-1].state))

        def as_good(order, first, spares_more=False):
            out = self.resimulate(x, order)
            if not out or out[0].push is not first or len(self._allowed_prefix(x, out, forbidden)) < len(out):
                return None
            if spares_more:  # a head that disturbs fewer placed blocks than the warm start's
                return out
            ok = self.goals.is_terminal(out[-1].state) if terminal else out[-1].cost <= warm[-1].cost + 1e-9
            return out if ok else None

        def better(k: tuple[int, float]) -> bool:
            return k[0] < here[0] or (k[0] == here[0] and k[1] < here[1] - 1e-9)

        later = []
        for j in range(1, min(len(warm), head.candidates)):
            if not warm[j].push.greedy:
                continue
            if not guarded:  # the transit alone: no rollout needed to rank it
                later.append(((0, head.cost(warm[j].push)), j))
                continue
            first = self.resimulate(x, [warm[j]])
            if first:
                later.append((key(first[0]), j))
        for k, j in sorted(later):
            if not better(k):
                break
            out = as_good([warm[j]] + warm[:j] + warm[j + 1:], warm[j].push, spares_more=k[0] < here[0])
            if out is not None:
                return out
        policy = self.planner.policy
        policy.reject = rejecter(self.task, forbidden) if forbidden else None
        try:
            step = policy.nearest_greedy(x, self.goals.cost(x), rng, head)
        finally:
            policy.reject = None
        if step is not None and better(key(step)):
            out = as_good([step] + warm, step.push, spares_more=key(step)[0] < here[0])
            if out is not None:
                return out
        return warm

    def _progress(self, steps, cost_x: float) -> bool:
        """Whether pushes ``steps`` from a state of cost ``cost_x`` get anywhere: they end
        TERMINAL or lower the cost. (ILS accepts a TERMINAL plan whatever its cost, and where
        a goal's cost counts distance inside its tolerance, as a sorting region's does, a
        TERMINAL state can cost more than a state with blocks outside their regions.)"""
        if not steps:
            return False
        end = steps[-1]
        return end.cost < cost_x - 1e-12 or (end.state is not None and bool(self.goals.is_terminal(end.state)))

    def resimulate(self, x: np.ndarray, steps) -> list[PlanStep]:
        """The pushes of ``steps`` rolled out again from ``x`` (:func:`.shorten.resimulate`)."""
        return resimulate(self.planner.engine, self.goals, x, steps)

    def _greedy_headed(self, x: np.ndarray, steps) -> list[PlanStep]:
        """``steps`` (rolled out from ``x``) without their leading random pushes, the rest
        re-simulated from ``x`` (until the first push is greedy, or nothing is left)."""
        steps = list(steps)
        while steps and not steps[0].push.greedy:
            k = next((i for i, st in enumerate(steps) if st.push.greedy), None)
            if k is None:
                return []
            steps = self.resimulate(x, steps[k:])
        return steps

    def _replan_first(self, steps) -> bool:
        """Whether ``steps`` may not be sent as they are: they start with a random push and
        ``replan_at_random`` is set."""
        return self.settings.replan_at_random and not steps[0].push.greedy

    def _is_forbidden(self, x: np.ndarray, push: Push, forbidden) -> bool:
        return any(f.matches(self.task, x, push) for f in forbidden)

    def _allowed_prefix(self, x: np.ndarray, steps, forbidden) -> list[PlanStep]:
        """The steps of ``steps`` (from ``x``) before the first forbidden one."""
        out: list[PlanStep] = []
        state = x
        for st in steps:
            if self._is_forbidden(state, st.push, forbidden):
                break
            out.append(st)
            state = st.state
        return out

    def _stall_reason(self, x: np.ndarray, stalled: int) -> str:
        at_goal, _ = self.goals.status(x)
        constrained = self.goals.arrays.block_group >= 0
        missing = [int(i) for i in np.flatnonzero(constrained & ~at_goal)]
        where = ", ".join(f"{i} at ({x[i, 0]:.1f}, {x[i, 1]:.1f})" for i in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        return (f"no push found that lowers the cost from the observed state ({stalled} replan"
                f"{'s' if stalled != 1 else ''} in a row); blocks not at goal: {where}{more}")


def tightened(task: Task, margin: float) -> Task:
    """``task`` with every goal's tolerance less ``margin`` (at most half of it taken off)."""
    if margin <= 0:
        return task
    goals = tuple(replace(g, tolerance=float(g.tolerance) - min(float(margin), 0.5 * float(g.tolerance)))
                  for g in task.goals)
    return replace(task, goals=goals)


def _best_prefix(steps, goals: Goals) -> list[PlanStep]:
    """The prefix of ``steps`` that ends at its first TERMINAL state, else at its lowest cost."""
    if not steps:
        return []
    terminal = [k for k, st in enumerate(steps) if st.state is not None and goals.is_terminal(st.state)]
    k = terminal[0] if terminal else int(np.argmin([st.cost for st in steps]))
    return list(steps[:k + 1])


__all__ = ["CLOCKS", "DECISIONS", "Decision", "LoopMemory", "ReplanSettings", "Replanner", "tightened"]
