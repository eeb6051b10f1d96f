"""Goal groups: a problem's goals resolved against an initial state.

A problem file's goals (:class:`~rearrange_drake.core.problem.GoalSpec`) select blocks by
id, by class, as the block nearest to a point, or as all / the rest; :func:`resolve_goals`
turns them into :class:`GoalGroup` objects with concrete block ids for one initial state.
The distance functions over goal groups are in :mod:`.goals`.

This module reads the problem by attribute only, so that the problem model can call it
(:meth:`Problem.make_task <rearrange_drake.core.problem.Problem.make_task>`) without an
import circle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import ProblemError

if TYPE_CHECKING:
    from .problem import GoalSpec, Problem


@dataclass(frozen=True)
class GoalGroup:
    """A resolved goal over a set of blocks.

    ``slots`` (k x 3: x, y, theta rad) are goal poses. With ``unlimited`` each block
    takes its nearest slot (weighted Euclidean to a shared point); otherwise the
    blocks are matched one-to-one to slots by linear assignment (k >= blocks).
    A block is at goal when its weighted distance to its slot is <= ``tolerance``.
    """

    block_ids: tuple[int, ...]
    slots: np.ndarray
    weights: tuple[float, float, float]
    tolerance: float
    unlimited: bool
    kind: str  # "euclidean" or "assignment", as written in the file


def resolve_goals(problem: Problem, state: np.ndarray) -> tuple[GoalGroup, ...]:
    """Turn the goal specs into goal groups with concrete block ids for this initial state."""
    n = problem.num_blocks
    taken: dict[int, str] = {}
    groups: list[tuple[GoalSpec, tuple[int, ...]]] = []
    deferred_rest = []
    for spec in problem.goal_specs:
        if spec.selector == "rest":
            deferred_rest.append(spec)
            continue
        if spec.selector == "all":
            ids = tuple(range(n))
        elif spec.selector == "class":
            ids = tuple(b.id for b in problem.blocks if b.cls == spec.selector_value)
        elif spec.selector == "ids":
            ids = tuple(spec.selector_value)
        else:  # nearest_to
            p = np.asarray(spec.selector_value)
            free = [i for i in range(n) if i not in taken]
            ids = (min(free, key=lambda i: float(np.hypot(*(state[i, :2] - p)))),)
        for i in ids:
            if i in taken:
                raise ProblemError(problem.source, spec.key, f"block {i} already has a goal in {taken[i]}")
            taken[i] = spec.key
        groups.append((spec, ids))
    if len(deferred_rest) > 1:
        raise ProblemError(problem.source, deferred_rest[1].key, "only one goal may select 'rest'")
    for spec in deferred_rest:
        ids = tuple(i for i in range(n) if i not in taken)
        if not ids:
            raise ProblemError(problem.source, spec.key, "'rest' selects no blocks")
        for i in ids:
            taken[i] = spec.key
        groups.append((spec, ids))

    out = []
    for spec, ids in groups:
        if spec.kind == "euclidean":
            if spec.unlimited:
                out.append(GoalGroup(ids, spec.points.copy(), spec.weights, spec.tolerance, True, "euclidean"))
            else:
                if len(spec.points) != len(ids):
                    raise ProblemError(problem.source, f"{spec.key}.points",
                                       f"type euclidean needs one point per block or one shared point: "
                                       f"{len(ids)} blocks, {len(spec.points)} points")
                for i, p in zip(ids, spec.points):  # one group per block: fixed goal
                    out.append(GoalGroup((i,), p[None, :].copy(), spec.weights, spec.tolerance, True, "euclidean"))
        else:
            if not spec.unlimited and len(spec.points) < len(ids):
                raise ProblemError(problem.source, f"{spec.key}.points",
                                   f"assignment has {len(spec.points)} goal slots for {len(ids)} blocks")
            out.append(GoalGroup(ids, spec.points.copy(), spec.weights, spec.tolerance, spec.unlimited, "assignment"))
    return tuple(out)


def blocks_without_goal(problem: Problem, goals: tuple[GoalGroup, ...]) -> list[int]:
    """Ids of blocks that no goal constrains (free to end anywhere)."""
    has = {i for g in goals for i in g.block_ids}
    return [i for i in range(problem.num_blocks) if i not in has]
