"""The ``Planner`` facade: plan from any state, get the push sequence with predicted states.

Example::

    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.core.planning import Planner

    task = load_problem("sorting-24").make_task(0)   # seed 0
    planner = Planner(task, algorithm="ils")
    result = planner.plan(seed=0)            # from task.initial_state
    result.steps[0].push.start, result.steps[0].state
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import ProblemError
from ..goals import SearchGoals
from ..problem import PlannerParams, Task, check_planner_value
from ..surrogate.base import PushEngine
from ..surrogate.registry import make_engine
from .actions import PushSampler
from .forbidden import rejecter
from .policy import EpsilonGreedyPolicy, PlanStep
from .reorder import ReorderResult, reorder_for_transit
from .search import ProgressFn, epsilon_greedy, iterated_local_search
from .shapes import goal_shapes
from .shorten import prune, resimulate
from .transit import HeadTransit

ALGORITHMS = ("ils", "egreedy")
"""The planning algorithms by name (what ``Planner(algorithm=...)`` and the command line accept):
iterated local search (the paper's Algorithm 1) and the plain epsilon-greedy policy."""

MAX_SUBSTEPS_PER_PUSH = 20000
"""The most engine substeps the longest push may take (push distance over the engine's
``step``). One rollout cannot be interrupted, so this bounds how far a search can run
past its time limit (about 10 ms of surrogate time per 20,000 substeps and moving block)."""
REORDER_TIME_LIMIT_S = 10.0
"""The most wall seconds (of the planner's clock) reordering a plan for transit may take
(``reorder_turn_cost_m_per_rad``); a Word-IcRa plan of 320 pushes takes about 0.6 s."""


@dataclass
class PlanResult:
    """A plan and how it was found. Lengths in the problem's units, times in seconds.

    ``cost`` and ``objects_at_goal`` are the task's own for ``final_state``; the steps' and the
    trace's costs are the search's (the same but with ``region_capacity: balanced`` or a
    ``region_dead_zone``)."""

    algorithm: str
    engine: str
    seed: int
    solved: bool
    initial_state: np.ndarray
    final_state: np.ndarray
    cost: float
    objects_at_goal: int
    num_objects: int
    steps: list[PlanStep]
    planning_time_s: float
    compile_time_s: float
    iterations: int
    rollouts: int
    trace: list[tuple[float, float, int, int]] = field(default_factory=list)
    shortening_time_s: float = 0.0  # spent after TERMINAL on a shorter plan (not in planning_time_s)
    pushes_before_shortening: int | None = None  # the plan's length at TERMINAL (None: not shortened)
    reorder: ReorderResult | None = None  # with reorder_turn_cost_m_per_rad: what reordering did (None: not run)
    reorder_time_s: float = 0.0  # spent reordering (not in planning_time_s)

    @property
    def num_pushes(self) -> int:
        return len(self.steps)


class Planner:
    """Plans pushes for one task with ILS (``ils``) or the plain epsilon-greedy policy
    (``egreedy``) on a push engine (``quasistatic`` surrogate, or ``box2d``).

    ``params`` overrides the problem's planner parameters; with ``region_capacity: balanced``,
    a ``region_dead_zone`` or ``detours`` the engine's goals become
    :class:`~rearrange_drake.core.goals.SearchGoals` (an engine passed in included), and with
    ``detours`` greedy pushes head along the detour (``PushSampler.heading``).
    ``pusher_bounds`` (xmin, xmax, ymin, ymax; default the workspace) is where the pusher may go, e.g. the part of a real
    table beyond the workspace that the arm reaches; ``block_margin`` (length units) shrinks
    the region pushed blocks must stay in (a margin against model error in a closed loop).
    ``clock``: what time limits count (default ``time.perf_counter``, wall seconds;
    ``time.process_time`` counts this process's CPU seconds, so that a budget buys the same
    search on a loaded machine); ``planning_time_s`` and ``shortening_time_s`` are in it.
    """

    def __init__(self, task: Task, *, algorithm: str = "ils", engine: str | PushEngine = "quasistatic",
                 params: PlannerParams | None = None,
                 pusher_bounds: tuple[float, float, float, float] | None = None, block_margin: float = 0.0,
                 clock: Callable[[], float] = time.perf_counter):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})")
        self.task = task
        self.algorithm = algorithm
        self.clock = clock
        self.params = params or task.problem.planner
        self.engine = (engine if isinstance(engine, PushEngine)
                       else make_engine(engine, task, block_region=self.params.block_region))
        shapes = goal_shapes(task) if (self.params.clear_shapes or self.params.detours) else None
        if self.params.region_capacity == "balanced" or self.params.region_dead_zone or self.params.detours:
            # the search steers by balanced regions, a cost with a dead zone, or around letters
            self.engine.goals = SearchGoals(task, balanced=self.params.region_capacity == "balanced",
                                            region_dead_zone=self.params.region_dead_zone,
                                            detour_shapes=shapes if self.params.detours else None)
        self.sampler = PushSampler(task.problem, velocity_set_name=self.params.velocity_set,
                                   clearance=self.params.prepush_clearance, obstacles=self.params.push_obstacles,
                                   offsets=self.params.push_offsets,
                                   free=self.engine.goals.arrays.block_group < 0,
                                   shapes=shapes if self.params.clear_shapes else None,
                                   holes=self.params.clear_holes,
                                   heading=self.engine.goals.heading if self.params.detours else None)
        if pusher_bounds is not None or block_margin:
            set_regions(self.engine, self.sampler, pusher_bounds=pusher_bounds, block_margin=block_margin)
        check_substeps(task, self.params, self.engine)
        self.policy = EpsilonGreedyPolicy(self.engine, self.sampler, greedy_distance=self.params.greedy_distance,
                                          random_distance=self.params.random_distance,
                                          greedy_candidates=self.params.greedy_candidates,
                                          clear_probability=self.params.clear_probability,
                                          greedy_min_gain=self.params.greedy_min_gain,
                                          disturb_penalty=self.params.disturb_penalty,
                                          random_candidates=self.params.random_candidates)
        self.compile_time_s: float | None = None
        self._shorten_policy: EpsilonGreedyPolicy | None = None

    def warmup(self) -> float:
        """Load or compile the engine's kernels (once); returns the seconds it took."""
        if self.compile_time_s is None:
            self.compile_time_s = self.engine.warmup()
        return self.compile_time_s

    def _search(self, policy: EpsilonGreedyPolicy, x0: np.ndarray, rng: np.random.Generator, *,
                time_limit_s, max_iterations, progress, keep_states, warm_start, greedy_head_steps=0,
                head_random_candidates=None):
        if self.algorithm == "ils":
            return iterated_local_search(policy, x0, rng, rho0=self.params.rho0,
                                         local_search_steps=self.params.local_search_steps, time_limit_s=time_limit_s,
                                         max_iterations=max_iterations, progress=progress,
                                         keep_states=keep_states, warm_start=warm_start,
                                         kick_after_steps=self.params.kick_after_steps,
                                         kick_move=self.params.kick_move,
                                         restart_after_steps=self.params.restart_after_steps,
                                         greedy_head_steps=greedy_head_steps,
                                         head_random_candidates=head_random_candidates, clock=self.clock)
        return epsilon_greedy(policy, x0, rng, greedy_probability=self.params.greedy_probability,
                              time_limit_s=time_limit_s, max_iterations=max_iterations, progress=progress,
                              keep_states=keep_states, warm_start=warm_start,
                              greedy_head_steps=greedy_head_steps,
                              head_random_candidates=head_random_candidates, clock=self.clock)

    def _shorten(self, x0: np.ndarray, steps: list[PlanStep], *, seed: int, time_limit_s: float,
                 max_iterations: int | None, keep_states: bool, greedy_head_steps: int = 0,
                 head_random_candidates: int | None = None, head_transit: HeadTransit | None = None) -> list[PlanStep]:
        """A shorter TERMINAL plan than ``steps`` if one is found in ``time_limit_s``.

        First, for three quarters of the budget, searches whose greedy steps take the best of
        ``shorten_candidates`` pushes re-plan the rest of the plan from ever later cuts (from
        the start, then from half-way, three quarters, ... of the best plan so far, each
        search given half of the time left); a search that reaches TERMINAL in fewer pushes
        than the part it replaces is kept. Then :func:`prune` drops what the best plan does
        not need. With ``max_iterations`` every search and the pruning are capped by it too,
        and each search may use all the time left, so that a run with a generous time limit
        stays deterministic. The search from the start takes ``greedy_head_steps``,
        ``head_random_candidates`` and ``head_transit`` as the plan's own search did, and with
        either of the first two set the pruning never leaves a random push at the head, so that
        a shorter plan does not start with a push the closed loop would not have sent.
        """
        t0 = self.clock()
        deadline = t0 + time_limit_s
        research_end = t0 + 0.75 * time_limit_s
        goals = self.engine.goals
        best = steps
        k = self.params.shorten_candidates
        if k > 1 and self._shorten_policy is None:
            self._shorten_policy = EpsilonGreedyPolicy(
                self.engine, self.sampler, greedy_distance=self.params.greedy_distance,
                random_distance=self.params.random_distance, greedy_candidates=k,
                greedy_min_gain=self.params.greedy_min_gain,
                disturb_penalty=self.params.disturb_penalty, random_candidates=self.params.random_candidates)
        attempt = 0
        while k > 1 and (max_iterations is None or attempt < 4):
            left = research_end - self.clock()
            if left < 0.01:
                break
            cut = int(round((1.0 - 0.5 ** attempt) * len(best))) if attempt else 0
            if cut >= len(best) - 1:
                break
            prefix = resimulate(self.engine, goals, x0, best[:cut], stop_at_terminal=False) if cut else []
            if len(prefix) != cut:  # (the engine is deterministic: a plan re-simulates to itself)
                break
            xc = prefix[-1].state if prefix else x0
            self._shorten_policy.head_transit = None if cut else head_transit
            try:
                alt = self._search(self._shorten_policy, xc, np.random.default_rng([seed, 2, attempt]),
                                   time_limit_s=left if max_iterations is not None else 0.5 * left,
                                   max_iterations=max_iterations, progress=None, keep_states=keep_states,
                                   warm_start=None, greedy_head_steps=0 if cut else greedy_head_steps,
                                   head_random_candidates=None if cut else head_random_candidates)
            finally:
                self._shorten_policy.head_transit = None
            if alt.solved and len(alt.steps) < len(best) - cut:
                best = prefix + list(alt.steps)
            attempt += 1
        best, _ = prune(self.engine, goals, x0, best, time_limit_s=deadline - self.clock(),
                        max_tries=max_iterations, keep_states=keep_states, clock=self.clock,
                        greedy_head=greedy_head_steps > 0 or head_random_candidates is not None)
        return best

    def plan(self, state: np.ndarray | None = None, *, seed: int = 0, time_limit_s: float | None = None,
             max_iterations: int | None = None, progress: ProgressFn | None = None,
             rng: np.random.Generator | None = None, keep_states: bool = True,
             warm_start: list[PlanStep] | None = None, forbidden=(), greedy_head_steps: int = 0,
             head_random_candidates: int | None = None, head_transit: HeadTransit | None = None) -> PlanResult:
        """Plan from ``state`` (default: the task's initial state).

        Stops at TERMINAL, after ``time_limit_s`` (default: the problem's limit) of
        planning, or after ``max_iterations`` policy steps. The planner's random
        choices come from ``rng`` or a generator seeded with ``seed``. With
        ``keep_states=False`` the steps carry no predicted states (``state`` is None),
        which keeps long plans small in memory. ``warm_start``: pushes from ``state`` to keep
        as the start of the plan (the search goes on from their end). ``forbidden``:
        :class:`~rearrange_drake.core.planning.forbidden.Forbidden` pushes the plan must not
        execute from (near) the states they were aborted from. ``greedy_head_steps`` k: the
        search's first k policy steps from ``state`` are greedy (see
        :func:`~rearrange_drake.core.planning.search.iterated_local_search`; 0: the paper's).
        ``head_random_candidates`` K: a random push before the plan's first executed one is the
        one of K sampled that disturbs the fewest placed blocks (None: the planner's
        ``random_candidates``, as every other random push). ``head_transit``: a
        :class:`~rearrange_drake.core.planning.transit.HeadTransit`: a greedy push at the plan's
        head is, of several sampled that lower the cost, the cheapest for the robot to reach
        from where its last push ended (None: as every greedy push).
        """
        if int(greedy_head_steps) < 0:
            raise ValueError(f"greedy_head_steps must be >= 0, got {greedy_head_steps!r}")
        if head_random_candidates is not None:
            try:
                check_planner_value("random_candidates", head_random_candidates)
            except ValueError as exc:
                raise ValueError(f"head_random_candidates {exc} (or None)") from None
        compile_s = self.warmup()
        x0 = np.array(self.task.initial_state if state is None else state, dtype=np.float64)
        if x0.shape != self.task.initial_state.shape:
            raise ValueError(f"state must have shape {self.task.initial_state.shape}, got {x0.shape}")
        rng = rng if rng is not None else np.random.default_rng([seed, 1])
        limit = self.params.time_limit_s if time_limit_s is None else time_limit_s
        rollouts0 = self.engine.rollouts
        t0 = self.clock()
        self.policy.reject = rejecter(self.task, forbidden) if forbidden else None
        self.policy.head_transit = head_transit
        try:
            out = self._search(self.policy, x0, rng, time_limit_s=limit, max_iterations=max_iterations,
                               progress=progress, keep_states=keep_states, warm_start=warm_start,
                               greedy_head_steps=int(greedy_head_steps),
                               head_random_candidates=head_random_candidates)
        finally:
            self.policy.reject = None
            self.policy.head_transit = None
        elapsed = self.clock() - t0
        goals = self.engine.goals
        steps, final, cost, before, shorten_s = out.steps, out.final_state, out.cost, None, 0.0
        budget = self.params.shorten_time_s if limit is None else min(self.params.shorten_time_s, limit - elapsed)
        if out.solved and budget > 0 and steps and not forbidden:
            t1 = self.clock()
            shorter = self._shorten(x0, steps, seed=seed, time_limit_s=budget, max_iterations=max_iterations,
                                    keep_states=keep_states, greedy_head_steps=int(greedy_head_steps),
                                    head_random_candidates=head_random_candidates, head_transit=head_transit)
            shorten_s = self.clock() - t1
            before = len(out.steps)
            if shorter and shorter[-1].state is not None:  # (None: a plan prune could not re-simulate)
                steps, final, cost = shorter, shorter[-1].state, shorter[-1].cost
        reorder, reorder_s = None, 0.0
        turn_m = self.params.reorder_turn_cost_m_per_rad
        if turn_m is not None and len(steps) > 1 and not forbidden:
            t2 = self.clock()
            reorder = reorder_for_transit(
                self.engine, goals, x0, steps, turn_cost=turn_m / self.task.problem.units.meters_per_unit,
                start=None if head_transit is None else head_transit.previous,
                time_limit_s=REORDER_TIME_LIMIT_S, clock=self.clock)
            reorder_s = self.clock() - t2
            if reorder.moves:
                steps, final, cost = reorder.steps, reorder.steps[-1].state, reorder.steps[-1].cost
                if not keep_states:
                    steps = [replace(st, state=None) for st in steps]
        own = getattr(goals, "own", goals)  # the task's own cost (a balanced search steers by another)
        return PlanResult(
            algorithm=self.algorithm, engine=self.engine.name, seed=seed, solved=out.solved,
            initial_state=x0, final_state=final, cost=float(cost if own is goals else own.cost(final)),
            objects_at_goal=int(goals.num_at_goal(final)), num_objects=goals.num_constrained,
            steps=steps, planning_time_s=elapsed, compile_time_s=compile_s, iterations=out.iterations,
            rollouts=self.engine.rollouts - rollouts0, trace=out.trace, shortening_time_s=shorten_s,
            pushes_before_shortening=before, reorder=reorder, reorder_time_s=reorder_s)


def check_substeps(task: Task, params: PlannerParams, engine: PushEngine) -> None:
    """Raise ProblemError if the longest push takes more than :data:`MAX_SUBSTEPS_PER_PUSH`
    engine substeps (blocks or tolerances too small for the push distances), naming the
    setting that made the step that fine."""
    step = float(getattr(engine, "step", 0.0) or 0.0)
    if step <= 0.0:
        return
    problem = task.problem
    longest = max(params.greedy_distance, params.random_distance)
    substeps = longest / step
    if substeps <= MAX_SUBSTEPS_PER_PUSH:
        return
    min_side = float(problem.block_sizes.min())
    if problem.surrogate.step is not None:
        key, why = "surrogate.step", f"surrogate.step {step:.3g}"
    elif step < 0.05 * min_side:
        key, why = "goals", f"the tightest goal tolerance, {step:.3g}"
    else:
        key, why = "blocks", f"5% of the smallest block side ({min_side:.3g})"
    raise ProblemError(problem.source, key,
                       f"a push of {longest:.3g} (planner greedy/random distance) takes {substeps:.3g} surrogate "
                       f"substeps of {why} (limit {MAX_SUBSTEPS_PER_PUSH}); use shorter pushes, larger blocks "
                       f"or looser tolerances, or a coarser surrogate.step")


def set_regions(engine: PushEngine, sampler: PushSampler | None = None, *,
                pusher_bounds: tuple[float, float, float, float] | None = None,
                block_bounds: tuple[float, float, float, float] | None = None, block_margin: float = 0.0) -> None:
    """Give ``engine`` (and ``sampler``) another pusher region and/or blocks' region (xmin, xmax,
    ymin, ymax, length units), the blocks' region shrunk by ``block_margin`` on every side
    (see :class:`Planner`)."""
    def check(name, b):
        b = np.asarray(b, dtype=np.float64)
        if b.shape != (4,) or not (b[0] < b[1] and b[2] < b[3]):
            raise ValueError(f"{name} must be (xmin, xmax, ymin, ymax) with min < max, got {b.tolist()}")
        return b

    if pusher_bounds is not None:
        engine.bounds = check("pusher_bounds", pusher_bounds)
        if sampler is not None:
            sampler.bounds = tuple(float(v) for v in engine.bounds)
    if block_bounds is not None:
        engine.block_bounds = check("block_bounds", block_bounds)
    if block_margin:
        m = float(block_margin)
        engine.block_bounds = check("the block region less block_margin",
                                    np.asarray(engine.block_bounds, dtype=np.float64) + np.array([m, -m, m, -m]))
    engine.kernel_bounds = np.concatenate([engine.bounds, engine.block_bounds])
