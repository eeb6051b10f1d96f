"""Reordering a plan's pushes so that the robot reaches each one sooner, without changing what
the plan does.

Two pushes that move disjoint sets of blocks, neither in the other's way, commute: executed in
either order they leave the same state. A Sorting-32 plan is full of them (one push sorts a block
on the left, the next one on the right), and half of its pushes turn the fence a quarter turn
from the push before, the slowest move of the arm (``benchmarks/push_cycle.md``). So
:func:`reorder_for_transit` brings forward, at each position of the plan, the one of the next
pushes that is cheapest to reach (:func:`~.transit.transit_cost`: transit distance plus a cost
per radian of fence turn) if it commutes with the pushes it jumps over. That is checked, not
assumed: the moved pushes are rolled out again in the new order from the state before them,
and the move is kept only if every block then ends exactly where it did and every greedy push
still lowers the cost. The pushes keep their executed distances, so the reordered plan ends in
the same state and reaches TERMINAL if the plan did; a final re-simulation of the whole plan
checks that, else the plan is returned as it was.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..goals import Goals
from ..surrogate.base import PushEngine
from .policy import PlanStep
from .transit import end_pose, transit_cost


@dataclass(frozen=True)
class ReorderResult:
    """A reordered plan and what it saves: ``steps`` (the plan, states re-simulated), ``moves``
    (pushes brought forward), ``transit_before`` and ``transit_after`` (the plan's summed
    :func:`~.transit.transit_cost`, length units), ``checks`` (commutation checks rolled out)."""

    steps: list[PlanStep]
    moves: int
    transit_before: float
    transit_after: float
    checks: int


def plan_transit(steps: Sequence[PlanStep], turn_cost: float,
                 start: Sequence[float] | None = None) -> float:
    """The summed :func:`~.transit.transit_cost` (length units) of executing ``steps`` in order,
    from ``start`` (an :func:`~.transit.end_pose`; None: the first push's approach not counted)."""
    total, prev = 0.0, start
    for st in steps:
        if prev is not None:
            total += transit_cost(prev, st.push, turn_cost)
        prev = end_pose(st.push, st.distance)
    return total


def _replay(engine: PushEngine, goals: Goals, x: np.ndarray, steps: Sequence[PlanStep]) -> list[PlanStep] | None:
    """``steps`` rolled out from ``x`` over their executed distances (None if one is no longer
    valid, moves the pusher less, or, greedy, no longer lowers the cost). Unlike
    :func:`~.shorten.resimulate`, which re-steers greedy pushes and drops those that no longer
    execute, this replays the pushes exactly as executed, or not at all."""
    out, state, cost = [], x, goals.cost(x)
    for st in steps:
        p = st.push
        r = engine.push(state, (p.start[0], p.start[1]), p.direction, st.distance, greedy=False)
        if not r.valid or r.distance < st.distance - 1e-9 or (p.greedy and not r.cost < cost - 1e-12):
            return None
        out.append(PlanStep(p, r.distance, r.state, r.cost))
        state, cost = r.state, r.cost
    return out


def reorder_for_transit(engine: PushEngine, goals: Goals, x0: np.ndarray, steps: Sequence[PlanStep], *,
                        turn_cost: float, start: Sequence[float] | None = None, window: int = 8,
                        max_passes: int = 3, time_limit_s: float | None = None,
                        clock: Callable[[], float] = time.perf_counter) -> ReorderResult:
    """``steps`` (a plan from ``x0``) reordered to cut the robot's transit between pushes (see
    the module docstring): at each position, of the next ``window`` pushes, the one whose move
    there saves the most :func:`~.transit.transit_cost` (``turn_cost``: length units per radian
    of fence turn) and commutes with the pushes it jumps over is brought forward; up to
    ``max_passes`` passes, or until ``time_limit_s`` (seconds of ``clock``) is spent. ``start``:
    where the pusher is before the first push (an :func:`~.transit.end_pose`; None: the first
    push may be any). A move counts as commuting only if every block ends exactly where the plan
    had it: a difference, however small, can change what a later push does (with 1e-6 allowed,
    the final re-simulation refused 3 of 10 benchmark plans' reorderings)."""
    if not (math.isfinite(float(turn_cost)) and float(turn_cost) >= 0.0):
        raise ValueError(f"turn_cost must be a number >= 0, got {turn_cost!r}")
    if not (isinstance(window, int) and window >= 1):
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    x0 = np.asarray(x0, dtype=np.float64)
    before = plan_transit(steps, turn_cost, start)
    plan = _replay(engine, goals, x0, steps)
    if plan is None or len(plan) < 2:
        return ReorderResult(list(steps), 0, before, before, 0)
    reference = plan[-1].state
    reached = goals.is_terminal(reference)
    deadline = None if time_limit_s is None else clock() + max(0.0, float(time_limit_s))
    n, moves, checks = len(plan), 0, 0

    def cost(a, b) -> float:  # transit from the end of push a (index; -1: start) to the start of b
        if a < 0:
            return 0.0 if start is None else transit_cost(start, plan[b].push, turn_cost)
        return transit_cost(end_pose(plan[a].push, plan[a].distance), plan[b].push, turn_cost)

    for _ in range(max_passes):
        moved = False
        for i in range(n - 1):
            if deadline is not None and clock() >= deadline:
                break
            gains = []
            for j in range(i + 1, min(n, i + 1 + window)):
                old = cost(i - 1, i) + cost(j - 1, j) + (cost(j, j + 1) if j + 1 < n else 0.0)
                new = cost(i - 1, j) + cost(j, i) + (cost(j - 1, j + 1) if j + 1 < n else 0.0)
                if old - new > 1e-9:
                    gains.append((old - new, j))
            for _, j in sorted(gains, reverse=True):
                order = [plan[j]] + plan[i:j]
                checks += 1
                new_steps = _replay(engine, goals, x0 if i == 0 else plan[i - 1].state, order)
                if new_steps is None or not np.array_equal(new_steps[-1].state, plan[j].state):
                    continue
                plan[i:j + 1] = new_steps
                moves += 1
                moved = True
                break
        if not moved or (deadline is not None and clock() >= deadline):
            break
    final = _replay(engine, goals, x0, plan)
    if (final is None or not np.array_equal(final[-1].state, reference)
            or (reached and not goals.is_terminal(final[-1].state))):
        return ReorderResult(list(steps), 0, before, before, checks)
    return ReorderResult(final, moves, before, plan_transit(final, turn_cost, start), checks)


__all__ = ["ReorderResult", "plan_transit", "reorder_for_transit"]
