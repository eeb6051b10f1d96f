"""Shapes that must not close around a block of another goal (letters with holes).

A word's letters are assignment goals whose slots fill most of their bounding box. When a
block of another goal lies inside a letter's box (in a hole, or where the letter will close),
pushing the letter's own blocks in first can wall it in: the paper's failure on Word-IcRa. The
sampler uses :func:`intrusions` to hold those letters' blocks back and push the intruders out
first (see :class:`~rearrange_drake.core.planning.actions.PushSampler`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problem import Task

MIN_SLOTS = 3
MIN_FILL = 0.35  # slot area over the box's area: letters fill 0.4-0.9 of their glyph box


@dataclass(frozen=True)
class Shape:
    """One shape goal: its member blocks (bool per block) and the box its blocks cover
    (xmin, xmax, ymin, ymax, length units: the slots' centres plus half a block)."""

    members: np.ndarray
    box: tuple[float, float, float, float]


def goal_shapes(task: Task) -> list[Shape]:
    """The assignment goals with at least :data:`MIN_SLOTS` slots (as many as blocks) that
    fill at least :data:`MIN_FILL` of their box, when some block is not among their members."""
    n = task.problem.num_blocks
    sizes = task.problem.block_sizes
    out = []
    for g in task.goals:
        if g.kind != "assignment" or g.unlimited or len(g.slots) < MIN_SLOTS or len(g.block_ids) >= n:
            continue
        ids = np.asarray(g.block_ids)
        half = 0.5 * float(np.max(sizes[ids]))
        x0, y0 = g.slots[:, :2].min(axis=0) - half
        x1, y1 = g.slots[:, :2].max(axis=0) + half
        area = float(np.sum(sizes[ids, 0] * sizes[ids, 1]))
        if area < MIN_FILL * (x1 - x0) * (y1 - y0):
            continue
        members = np.zeros(n, dtype=bool)
        members[ids] = True
        out.append(Shape(members, (float(x0), float(x1), float(y0), float(y1))))
    return out


def intrusions(state: np.ndarray, shapes: list[Shape]) -> tuple[np.ndarray, np.ndarray]:
    """(held, intruders), bool per block: the members of every shape whose box holds the
    centre of a block that is not its member, and those blocks."""
    n = len(state)
    held = np.zeros(n, dtype=bool)
    intruders = np.zeros(n, dtype=bool)
    x, y = state[:, 0], state[:, 1]
    for s in shapes:
        x0, x1, y0, y1 = s.box
        inside = (x > x0) & (x < x1) & (y > y0) & (y < y1) & ~s.members
        if inside.any():
            intruders |= inside
            held |= s.members
    return held, intruders
