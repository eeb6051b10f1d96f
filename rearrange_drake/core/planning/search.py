"""The two planners: plain epsilon-greedy policy rollout (the paper's baseline,
Table III) and Iterated Local Search over annealing epsilon-greedy local searches
(Algorithms 1 and 2, Table II).

Both run until TERMINAL, the wall-clock deadline, or an iteration cap (policy steps),
and are deterministic for a seed when the cap, not the clock, ends them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..problem import KICK_MOVES
from .policy import EpsilonGreedyPolicy, PlanStep, random_action_probability

ProgressFn = Callable[["SearchProgress"], None]


@dataclass
class SearchProgress:
    """What a running search reports: elapsed seconds, current best cost, objects at
    goal, pushes in the plan, policy steps taken."""

    elapsed_s: float
    cost: float
    at_goal: int
    pushes: int
    iterations: int


@dataclass
class SearchOutcome:
    steps: list[PlanStep]
    final_state: np.ndarray
    cost: float
    solved: bool
    iterations: int
    elapsed_s: float
    trace: list[tuple[float, float, int, int]] = field(default_factory=list)  # (t, cost, at_goal, pushes)


class _Clock:
    def __init__(self, time_limit_s: float | None, max_iterations: int | None, progress: ProgressFn | None,
                 progress_interval_s: float = 0.2, now: Callable[[], float] = time.perf_counter):
        self.now = now
        self.t0 = now()
        self.deadline = None if time_limit_s is None else self.t0 + time_limit_s
        self.max_iterations = max_iterations
        self.iterations = 0
        self.progress = progress
        self.progress_interval_s = progress_interval_s
        self._last_report = -1e9

    def elapsed(self) -> float:
        return self.now() - self.t0

    def out_of_budget(self) -> bool:
        if self.max_iterations is not None and self.iterations >= self.max_iterations:
            return True
        return self.deadline is not None and self.now() >= self.deadline

    def report(self, cost: float, at_goal: int, pushes: int, force: bool = False):
        if self.progress is None:
            return
        now = self.elapsed()
        if force or now - self._last_report >= self.progress_interval_s:
            self._last_report = now
            self.progress(SearchProgress(now, cost, at_goal, pushes, self.iterations))


@dataclass(frozen=True)
class _PlanMark:
    num_steps: int
    x: np.ndarray
    cost: float
    at_goal: int


class _Plan:
    """The plan being built: pushes so far, the state they reach, its cost and trace.

    ``keep_states=False`` drops each step's predicted state once the plan has moved
    past it (a long epsilon-greedy plan on Sorting-100 would otherwise hold hundreds
    of MB of states). The trace records a point whenever the number of objects at
    goal changes, and otherwise at most one every ``trace_interval_s``.
    """

    def __init__(self, goals, state: np.ndarray, *, keep_states: bool = True, trace_interval_s: float = 0.1):
        self.goals = goals
        self.x = np.array(state, dtype=np.float64)
        self.cost = goals.cost(self.x)
        self.at_goal = goals.num_at_goal(self.x)
        self.steps: list[PlanStep] = []
        self.keep_states = keep_states
        self.trace_interval_s = trace_interval_s
        self.trace = [(0.0, self.cost, self.at_goal, 0)]
        self.solved = self.at_goal == goals.num_constrained

    def extend(self, steps: list[PlanStep], clock: _Clock) -> None:
        self.x, self.cost = steps[-1].state, steps[-1].cost
        if self.keep_states:
            self.steps.extend(steps)
        else:
            self.steps.extend(replace(s, state=None) for s in steps)
        at_goal = self.goals.num_at_goal(self.x)
        t = clock.elapsed()
        if at_goal != self.at_goal or t - self.trace[-1][0] >= self.trace_interval_s:
            self.trace.append((t, self.cost, at_goal, len(self.steps)))
        self.at_goal = at_goal
        self.solved = at_goal == self.goals.num_constrained

    def snapshot(self) -> "_PlanMark":
        """Where the plan is now, to :meth:`restore` later (the steps are only appended to)."""
        return _PlanMark(len(self.steps), self.x, self.cost, self.at_goal)

    def restore(self, mark: "_PlanMark", clock: _Clock) -> None:
        """Cut the plan back to ``mark`` (taken earlier by :meth:`snapshot`)."""
        del self.steps[mark.num_steps:]
        self.x, self.cost, self.at_goal = mark.x, mark.cost, mark.at_goal
        self.solved = self.at_goal == self.goals.num_constrained
        self.trace.append((clock.elapsed(), self.cost, self.at_goal, len(self.steps)))

    def outcome(self, clock: _Clock) -> SearchOutcome:
        clock.report(self.cost, self.at_goal, len(self.steps), force=True)
        t = clock.elapsed()
        if self.trace[-1][1:] != (self.cost, self.at_goal, len(self.steps)) or self.trace[-1][0] < t:
            self.trace.append((t, self.cost, self.at_goal, len(self.steps)))
        return SearchOutcome(self.steps, self.x, self.cost, self.solved, clock.iterations, t, self.trace)


def epsilon_greedy(policy: EpsilonGreedyPolicy, state: np.ndarray, rng: np.random.Generator, *,
                   greedy_probability: float, time_limit_s: float | None, max_iterations: int | None = None,
                   progress: ProgressFn | None = None, keep_states: bool = True,
                   warm_start: list[PlanStep] | None = None, greedy_head_steps: int = 0,
                   head_random_candidates: int | None = None,
                   clock: Callable[[], float] = time.perf_counter) -> SearchOutcome:
    """Plain epsilon-greedy policy rollout: apply one policy step after another (after the
    pushes of ``warm_start``, which must start from ``state``, if given). ``clock``: the
    seconds ``time_limit_s`` is counted in (wall by default; ``time.process_time`` counts
    this process's CPU). ``greedy_head_steps`` k > 0 (not in the paper): while the plan is
    still empty, its first k policy steps are greedy, so that a plan starts with a random push
    only when no sampled greedy push lowers the cost (a closed loop executes plans' heads).
    ``head_random_candidates`` K (not in the paper): while the plan is still empty, a random
    step samples K random pushes and executes the one that disturbs the fewest placed blocks
    (the policy's ``random_candidates`` for that step; None: the policy's own)."""
    clock = _Clock(time_limit_s, max_iterations, progress, now=clock)
    plan = _Plan(policy.goals, state, keep_states=keep_states)
    if warm_start:
        plan.extend(list(warm_start), clock)
    while not plan.solved and not clock.out_of_budget():
        clock.iterations += 1
        p = 1.0 if not plan.steps and clock.iterations <= greedy_head_steps else greedy_probability
        step = policy.step(plan.x, plan.cost, p, rng,
                           random_candidates=None if plan.steps else head_random_candidates,
                           head=not plan.steps)
        if step is not None:
            plan.extend([step], clock)
        clock.report(plan.cost, plan.at_goal, len(plan.steps))
    return plan.outcome(clock)


def local_search(policy: EpsilonGreedyPolicy, state: np.ndarray, cost: float, rng: np.random.Generator, *,
                 steps: int, rho0: float, clock: _Clock, greedy_head_steps: int = 0,
                 head_random_candidates: int | None = None,
                 plan_head: bool = False) -> tuple[list[PlanStep], np.ndarray, float, bool]:
    """Algorithm 2: an annealing epsilon-greedy rollout of at most ``steps`` policy steps.
    ``greedy_head_steps`` k: the first k steps are greedy and the annealing starts after
    them (0: the paper's). ``head_random_candidates`` K: a random step before the rollout's
    first executed push samples K random pushes (the policy's ``random_candidates`` for that
    step; None: the policy's own). ``plan_head``: the rollout starts the plan, so its first
    step is the plan's head (the policy's ``head_transit`` applies to it). Returns (pushes,
    final state, final cost, terminal)."""
    goals = policy.goals
    x, c = state, cost
    out: list[PlanStep] = []
    for i in range(1, steps + 1):
        if clock.out_of_budget():
            break
        clock.iterations += 1
        eps = 0.0 if i <= greedy_head_steps else random_action_probability(i - greedy_head_steps, rho0)
        step = policy.step(x, c, 1.0 - eps, rng, random_candidates=None if out else head_random_candidates,
                           head=plan_head and not out)
        if step is not None:
            out.append(step)
            x, c = step.state, step.cost
            if goals.is_terminal(x):
                return out, x, c, True
    return out, x, c, False


KICK_RHO_FACTOR = 4.0
"""How much more random a kick is than a local search: its annealing starts from this times rho0
(with rho0 = 1.7, about three random pushes in its first 20 steps instead of one)."""
KICK_GAIN = 1e-3
"""What counts as progress for ``kick_after_steps``: one more object at goal, or the cost down
by this fraction since the last progress (the many tiny gains of a stuck search do not count)."""


def _progressed(now, ref) -> bool:
    """Progress (:data:`KICK_GAIN`) from the plan mark ``ref`` to ``now``: one more object at goal,
    or the cost down by that fraction."""
    return now.at_goal > ref.at_goal or now.cost < (1.0 - KICK_GAIN) * ref.cost


def iterated_local_search(policy: EpsilonGreedyPolicy, state: np.ndarray, rng: np.random.Generator, *,
                          rho0: float, local_search_steps: int, time_limit_s: float | None,
                          max_iterations: int | None = None,
                          progress: ProgressFn | None = None, keep_states: bool = True,
                          warm_start: list[PlanStep] | None = None, kick_after_steps: int = 0,
                          kick_move: str = "random", restart_after_steps: int = 0, greedy_head_steps: int = 0,
                          head_random_candidates: int | None = None,
                          clock: Callable[[], float] = time.perf_counter) -> SearchOutcome:
    """Algorithm 1: keep a local search's pushes only if they lower the cost to goal
    (or reach TERMINAL); repeat from the end of the kept sequence. ``warm_start``: pushes
    from ``state`` (e.g. the rest of an earlier plan, re-simulated) kept as the first sequence.

    ``kick_after_steps`` > 0 (not in the paper): after that many policy steps without progress
    (:data:`KICK_GAIN`), a *kick* (a local search :data:`KICK_RHO_FACTOR` times more random) is appended
    whatever it costs, and the search goes on from its end; a branch that stalls as long
    without beating the best plan is cut back to the best and kicked again. The plan returned
    is the best found (TERMINAL, else the lowest cost).

    ``kick_move`` (:data:`KICK_MOVES`): what a kick is: ``random``, the more random local
    search, ``extract``, one extraction push of a block not at goal
    (:meth:`~.policy.EpsilonGreedyPolicy.extraction`, one policy step), or ``mixed``, the two
    in turn (extraction first).

    ``restart_after_steps`` R > 0 (not in the paper): after R policy steps in which the best
    plan of the current start has not progressed (:data:`KICK_GAIN`), kicks included, the search
    starts again from ``state`` with an empty plan (the warm start is not reused), drawing on
    from the same generator; the plan returned is the best of all starts (TERMINAL, else the
    lowest cost), and its trace goes on from the earlier starts'. A start that walled a block
    in for good is left behind instead of kicked until the time runs out.

    ``greedy_head_steps`` k > 0 (not in the paper): a local search from the plan's start (the
    plan still empty) takes its first k policy steps greedy and anneals after them, so that
    the plan's first push is random only when no sampled greedy push lowered the cost. A
    closed loop executes the heads of its plans, and a random head diverges most from the
    prediction (with the paper's annealing the first push is random with probability 0.36).
    ``head_random_candidates`` K (not in the paper): such a local search's random steps before
    its first executed push sample K random pushes and execute the one that disturbs the fewest
    placed blocks (None: the policy's ``random_candidates``): the random push a closed loop
    sends is gentle, while the search's other random pushes stay the policy's."""
    clock = _Clock(time_limit_s, max_iterations, progress, now=clock)
    if kick_move not in KICK_MOVES:
        raise ValueError(f"kick_move must be one of {', '.join(KICK_MOVES)}, got {kick_move!r}")
    plan = _Plan(policy.goals, state, keep_states=keep_states)
    if warm_start:
        plan.extend(list(warm_start), clock)
    best = plan.snapshot()
    last_gain, gain_ref = clock.iterations, plan.snapshot()
    best_gain, best_ref = clock.iterations, best
    kicks = 0
    done: _Plan | None = None  # the best plan of the earlier starts, cut back to its best
    while not plan.solved and not clock.out_of_budget():
        seg, _, cs, terminal = local_search(policy, plan.x, plan.cost, rng, steps=local_search_steps, rho0=rho0,
                                            clock=clock, greedy_head_steps=0 if plan.steps else greedy_head_steps,
                                            head_random_candidates=None if plan.steps else head_random_candidates,
                                            plan_head=not plan.steps)
        if seg and (terminal or cs < plan.cost):
            plan.extend(seg, clock)
            if _progressed(plan, gain_ref):
                last_gain, gain_ref = clock.iterations, plan.snapshot()
            if plan.solved or plan.cost < best.cost:
                best = plan.snapshot()
        if (kick_after_steps and not plan.solved and clock.iterations - last_gain >= kick_after_steps
                and not clock.out_of_budget()):
            if plan.cost >= best.cost:
                plan.restore(best, clock)
            kicks += 1
            if kick_move == "extract" or (kick_move == "mixed" and kicks % 2):
                clock.iterations += 1
                step = policy.extraction(plan.x, rng)
                kick = [step] if step is not None else []
            else:
                kick, _, _, _ = local_search(policy, plan.x, plan.cost, rng, steps=local_search_steps,
                                             rho0=KICK_RHO_FACTOR * rho0, clock=clock,
                                             head_random_candidates=None if plan.steps else head_random_candidates,
                                             plan_head=not plan.steps)
            if kick:
                plan.extend(kick, clock)
                if plan.solved or plan.cost < best.cost:
                    best = plan.snapshot()
            last_gain, gain_ref = clock.iterations, plan.snapshot()
        if _progressed(best, best_ref):
            best_gain, best_ref = clock.iterations, best
        if (restart_after_steps and not plan.solved and clock.iterations - best_gain >= restart_after_steps
                and not clock.out_of_budget()):
            if best.cost < plan.cost:
                plan.restore(best, clock)
            if done is None or plan.cost < done.cost:
                done = plan
            trace = plan.trace + [(clock.elapsed(), *plan.trace[0][1:])]
            plan = _Plan(policy.goals, state, keep_states=keep_states)
            plan.trace = trace
            best = plan.snapshot()
            last_gain, gain_ref = clock.iterations, best
            best_gain, best_ref = clock.iterations, best
            kicks = 0
        clock.report(plan.cost, plan.at_goal, len(plan.steps))
    if not plan.solved and best.cost < plan.cost:
        plan.restore(best, clock)
    if done is not None and not plan.solved and done.cost < plan.cost:
        done.trace = plan.trace + [(clock.elapsed(), done.cost, done.at_goal, len(done.steps))]
        plan = done
    return plan.outcome(clock)
