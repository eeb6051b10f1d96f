"""Shapes that must not close around a block of another goal (letters with holes).

A word's letters are assignment goals whose slots fill most of their bounding box. When a
block of another goal lies inside a letter's box (in a hole, or where the letter will close),
pushing the letter's own blocks in first can wall it in: the paper's failure on Word-IcRa. The
sampler uses :func:`intrusions` to hold those letters' blocks back and push the intruders out
first (see :class:`~rearrange_drake.core.planning.actions.PushSampler`).

A letter's own block can be walled in too: one that sits in a hole (a cell of the letter's grid
that is no slot, e.g. the counter of R) when the letter closes cannot get out, since the
pusher does not fit between it and the placed blocks around it (Word-IcRa's long plan tails,
``benchmarks/plan_length.md``). With ``holes`` :func:`intrusions` counts such blocks as
intruders too, for letters whose slots lie on a grid of one block.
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
    holes: np.ndarray  # (k, 2) centres of the grid cells in the box that are no slot; (0, 2) off the grid
    half_cell: float  # half the grid's pitch (length units)
    goal: int  # index of the goal in the task's goals


def _holes(slots: np.ndarray, pitch: float) -> np.ndarray:
    """Centres of the cells of the slots' bounding grid (pitch ``pitch``) that hold no slot;
    none unless every slot lies on that grid (to 1% of the pitch)."""
    index = (slots - slots.min(axis=0)) / pitch
    cells = np.round(index)
    if np.abs(index - cells).max() > 0.01:
        return np.zeros((0, 2))
    taken = {tuple(c) for c in cells.astype(int).tolist()}
    nx, ny = (cells.max(axis=0).astype(int) + 1).tolist()
    free = [(i, j) for i in range(nx) for j in range(ny) if (i, j) not in taken]
    return slots.min(axis=0) + pitch * np.array(free, dtype=np.float64).reshape(-1, 2)


def goal_shapes(task: Task) -> list[Shape]:
    """The assignment goals with at least :data:`MIN_SLOTS` slots (as many as blocks) that
    fill at least :data:`MIN_FILL` of their box, when some block is not among their members."""
    n = task.problem.num_blocks
    sizes = task.problem.block_sizes
    out = []
    for gi, g in enumerate(task.goals):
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
        holes = _holes(g.slots[:, :2], 2.0 * half)
        out.append(Shape(members, (float(x0), float(x1), float(y0), float(y1)), holes, half, gi))
    return out


def intrusions(state: np.ndarray, shapes: list[Shape], *, holes: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(held, intruders), bool per block: the members of every shape whose box holds the
    centre of a block that is not its member (with ``holes``: or the centre of one of its own
    blocks in one of its holes), and those blocks."""
    n = len(state)
    held = np.zeros(n, dtype=bool)
    intruders = np.zeros(n, dtype=bool)
    x, y = state[:, 0], state[:, 1]
    for s in shapes:
        x0, x1, y0, y1 = s.box
        inside = (x > x0) & (x < x1) & (y > y0) & (y < y1) & ~s.members
        if holes and len(s.holes):
            m = np.flatnonzero(s.members)
            d = np.abs(state[m, None, :2] - s.holes[None, :, :])  # (members, holes, 2)
            inside[m[((d[..., 0] < s.half_cell) & (d[..., 1] < s.half_cell)).any(axis=1)]] = True
        if inside.any():
            intruders |= inside
            held |= s.members
    return held, intruders
