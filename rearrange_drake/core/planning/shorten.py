"""Re-simulating a plan, and shortening a solved one by dropping the pushes it does not need.

Both roll the plan's pushes out again on the engine from a given state: greedy pushes
re-steered to the cost minimum along their path (up to their d_g), random pushes over the
distance they were executed; a push that became invalid (start in collision, a block
carried out) or, greedy, no longer lowers the cost is dropped. The engine is
deterministic, so a plan re-simulated from its own start reproduces itself.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Callable

import numpy as np

from ..goals import Goals
from ..surrogate.base import PushEngine
from .policy import PlanStep


def resimulate(engine: PushEngine, goals: Goals, x: np.ndarray, steps, *,
               stop_at_terminal: bool = True) -> list[PlanStep]:
    """The pushes of ``steps`` rolled out again from ``x`` (see the module docstring),
    stopping after the first one that reaches TERMINAL when ``stop_at_terminal``."""
    out: list[PlanStep] = []
    state, cost = x, goals.cost(x)
    for st in steps:
        p = st.push
        dist = p.max_distance if p.greedy else st.distance
        r = engine.push(state, (p.start[0], p.start[1]), p.direction, dist, greedy=p.greedy)
        if not r.valid or r.distance <= 0.0 or (p.greedy and not r.cost < cost - 1e-12):
            continue
        out.append(PlanStep(p, r.distance, r.state, r.cost))
        state, cost = r.state, r.cost
        if stop_at_terminal and goals.is_terminal(state):
            break
    return out


def prune(engine: PushEngine, goals: Goals, x0: np.ndarray, steps, *, time_limit_s: float,
          max_tries: int | None = None, keep_states: bool = True, greedy_head: bool = False,
          clock: Callable[[], float] = time.perf_counter) -> tuple[list[PlanStep], int]:
    """Drop, last push first, each push of a TERMINAL plan whose removal (the rest of the
    plan re-simulated without it) still reaches TERMINAL, until every push has been tried,
    ``time_limit_s`` (seconds of ``clock``, wall by default) is spent or ``max_tries``
    removals were tried. A plan that is not TERMINAL is returned as it is. Returns (the plan,
    the number of removals tried). ``greedy_head``: the first push is dropped only where the
    push that then starts the plan is greedy (a closed loop sends a plan's first push, and
    plans it to start greedy).

    Each try re-simulates the pushes after the one dropped, so a full pass costs about
    N^2 / 2 rollouts for N pushes; going backwards tries the cheap ones first.
    """
    deadline = clock() + max(0.0, time_limit_s)
    plan = resimulate(engine, goals, x0, steps)
    if not plan or not goals.is_terminal(plan[-1].state) or len(plan) > len(steps):
        return list(steps), 0
    tries = 0
    i = len(plan) - 1
    while i >= 0 and clock() < deadline and (max_tries is None or tries < max_tries):
        xi = x0 if i == 0 else plan[i - 1].state
        rest = resimulate(engine, goals, xi, plan[i + 1:])
        tries += 1
        head_ok = not (greedy_head and i == 0 and rest and not rest[0].push.greedy)
        if (goals.is_terminal(rest[-1].state) if rest else goals.is_terminal(xi)) and len(rest) < len(plan) - i \
                and head_ok:
            plan = plan[:i] + rest
        i = min(i, len(plan)) - 1
    if not keep_states:
        plan = [replace(st, state=None) for st in plan[:-1]] + plan[-1:]
    return plan, tries


__all__ = ["prune", "resimulate"]
