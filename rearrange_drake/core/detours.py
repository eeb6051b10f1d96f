"""Detours around other letters: a goal distance that goes around obstacles (not in the paper).

The paper's cost is the straight-line distance of each block to its goal. In a word, a block
whose letter lies beyond another letter is pulled straight through it: greedy pushes carry it
into the other letter's box, where that letter then closes around it (the paper's failure on
Word-IcRa; ``benchmarks/generality.md``). With detours, the distance of a block to a slot of a
shape goal (a letter, :func:`~rearrange_drake.core.planning.shapes.goal_shapes`) is the length
of the shortest path that keeps the block's centre out of every *other* letter's footprint
grown by half a block: passing through one is allowed but costs :data:`DETOUR_PENALTY` times
its length, so a block already inside a letter is pulled out by the nearest side.

The path length is the straight distance plus an *excess* that is zero wherever the straight
segment to the slot is clear, so which blocks are at goal, and the cost near the goals, do not
change. The excess is computed once per task on a grid (cell :data:`CELLS_PER_BLOCK` per block
side), by Dijkstra's algorithm on a 16-connected lattice from the nodes that see the slot
(seeded with their straight distance), and read bilinearly by the cost kernels
(:func:`rearrange_drake.core.goals.slot_distance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .errors import ProblemError

DETOUR_PENALTY = 3.0
"""Cost per unit length of a path inside another letter's grown footprint, relative to outside."""
CELLS_PER_BLOCK = 4
"""Grid cells per side of the smallest goal block."""
MAX_NODES = 40_000
"""The grid is coarsened until it has at most this many nodes (bounds the set-up time)."""
MAX_FIELD_BYTES = 256 * 2**20
"""... and until the fields take at most this much memory."""
MAX_DETOUR_SLOTS = 2000
"""Letter slots beyond which a problem with detours is refused (set-up time and memory)."""
DETOUR_COARSE = 4
"""Grid nodes per side of a cell of the fields' coarse masks (``DetourFields.zero``)."""
_STEPS = np.array([(1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)], dtype=np.int64)


@dataclass(frozen=True)
class DetourFields:
    """Excess path lengths (length units) on a grid, one field per slot that has one.

    ``slot_field`` (S,): per slot of the goal arrays (goal by goal, slot by slot), the index f of
    its field, or -1 (no detour: the straight distance). ``fields`` (ny, nx, F): the excess of
    field f at grid node (j, i), at x = x0 + i * cell, y = y0 + j * cell (the fields of a node
    side by side, so that a block's distances to its goal's slots read adjacent memory);
    ``grid``: (x0, y0, cell); ``zero`` (cy, cx, F): whether nodes [c * j, c * j + c] x
    [c * i, c * i + c] of field f are all 0 (c = :data:`DETOUR_COARSE`), so that the kernels
    skip reading it there."""

    slot_field: np.ndarray
    fields: np.ndarray
    grid: np.ndarray
    zero: np.ndarray

    @property
    def active(self) -> bool:
        return bool(self.fields.shape[2])


def no_detours(num_slots: int) -> DetourFields:
    """Fields for a task without detours: every slot's distance is the straight one."""
    return DetourFields(-np.ones(num_slots, dtype=np.int64), np.zeros((1, 1, 0)), np.array([0.0, 0.0, 1.0]),
                        np.ones((1, 1, 0), dtype=np.bool_))


def _zero_mask(fields: np.ndarray) -> np.ndarray:
    """(F, cy, cx): True where every node of a coarse cell, its far edges included, is 0."""
    c = DETOUR_COARSE
    nf, ny, nx = fields.shape
    cy, cx = -(-ny // c), -(-nx // c)
    zero = np.ones((nf, cy, cx), dtype=np.bool_)
    nonzero = fields > 0.0
    for j in range(cy):
        for i in range(cx):
            zero[:, j, i] = ~nonzero[:, c * j:c * j + c + 1, c * i:c * i + c + 1].any(axis=(1, 2))
    return zero


def _segment_hits(px, py, qx, qy, box) -> np.ndarray:
    """Whether each segment p -> (qx, qy) meets the open rectangle ``box`` (slab test)."""
    x0, x1, y0, y1 = box
    dx, dy = qx - px, qy - py
    t0 = np.zeros_like(px)
    t1 = np.ones_like(px)
    for p, d, lo, hi in ((px, dx, x0, x1), (py, dy, y0, y1)):
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (lo - p) / d
            b = (hi - p) / d
        par = np.abs(d) < 1e-12
        near = np.where(par, np.where((p > lo) & (p < hi), -np.inf, np.inf), np.minimum(a, b))
        far = np.where(par, np.where((p > lo) & (p < hi), np.inf, -np.inf), np.maximum(a, b))
        t0 = np.maximum(t0, near)
        t1 = np.minimum(t1, far)
    return t0 < t1


def detour_fields(task, shapes, *, penalty: float = DETOUR_PENALTY) -> DetourFields:
    """The detour fields of ``task``'s shape goals (``shapes``, from ``goal_shapes``), for its
    goal arrays (slots goal by goal). Slots of other goals, and every slot when there are fewer
    than two shapes, keep the straight distance. Raises ProblemError (``planner.detours``) for
    more than :data:`MAX_DETOUR_SLOTS` slots of shape goals."""
    counts = [len(np.asarray(g.slots).reshape(-1, 3)) for g in task.goals]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    if len(shapes) < 2:
        return no_detours(int(offsets[-1]))
    num_fields = sum(counts[s.goal] for s in shapes)
    if num_fields > MAX_DETOUR_SLOTS:
        raise ProblemError(task.problem.source, "planner.detours",
                           f"{num_fields} slots of letter-like goals, detours take at most {MAX_DETOUR_SLOTS} "
                           f"(set detours: false)")
    sizes = task.problem.block_sizes
    xmin, xmax, ymin, ymax = task.problem.workspace.bounds

    def nodes(c):
        return int(np.ceil((xmax - xmin) / c)) + 1, int(np.ceil((ymax - ymin) / c)) + 1

    cell = float(np.min(sizes)) / CELLS_PER_BLOCK
    max_nodes = min(MAX_NODES, MAX_FIELD_BYTES // (8 * num_fields))
    while nodes(cell)[0] * nodes(cell)[1] > max_nodes:
        cell *= 1.25
    nx, ny = nodes(cell)
    X, Y = np.meshgrid(xmin + cell * np.arange(nx), ymin + cell * np.arange(ny))  # (ny, nx)
    px, py = X.ravel(), Y.ravel()
    n = px.size
    # lattice edges (both directions are added below)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny))
    src, dst, length = [], [], []
    for sx, sy in _STEPS:
        ok = (ii + sx >= 0) & (ii + sx < nx) & (jj + sy >= 0) & (jj + sy < ny)
        a = (jj * nx + ii)[ok]
        b = ((jj + sy) * nx + (ii + sx))[ok]
        src.append(a)
        dst.append(b)
        length.append(np.full(a.size, cell * float(np.hypot(sx, sy))))
    src, dst, length = np.concatenate(src), np.concatenate(dst), np.concatenate(length)
    slot_field = -np.ones(int(offsets[-1]), dtype=np.int64)
    fields = []
    for own in shapes:
        g = task.goals[own.goal]
        grow = 0.5 * float(np.max(sizes[list(g.block_ids)]))
        boxes = [(s.box[0] - grow, s.box[1] + grow, s.box[2] - grow, s.box[3] + grow)
                 for s in shapes if s is not own]
        inside = np.zeros(n, dtype=bool)
        for x0, x1, y0, y1 in boxes:
            inside |= (px > x0) & (px < x1) & (py > y0) & (py < y1)
        factor = np.where(inside, penalty, 1.0)
        w = length * 0.5 * (factor[src] + factor[dst])
        lattice = (np.concatenate([src, dst]), np.concatenate([dst, src]), np.concatenate([w, w]))
        for k, (sx, sy, _) in enumerate(np.asarray(g.slots, dtype=np.float64).reshape(-1, 3)):
            straight = np.hypot(px - sx, py - sy)
            blocked = inside.copy()
            for box in boxes:
                blocked |= _segment_hits(px, py, np.full(n, sx), np.full(n, sy), box)
            seen = np.flatnonzero(~blocked)
            if len(seen) == len(px):
                continue  # nothing in the way anywhere: the straight distance
            rows = np.concatenate([lattice[0], np.full(len(seen), n)])
            cols = np.concatenate([lattice[1], seen])
            vals = np.concatenate([lattice[2], np.maximum(straight[seen], 1e-9)])
            graph = csr_matrix((vals, (rows, cols)), shape=(n + 1, n + 1))
            d = dijkstra(graph, directed=True, indices=n)[:n]
            excess = np.where(np.isfinite(d), np.maximum(d - straight, 0.0), 0.0)
            excess[seen] = 0.0
            slot_field[offsets[own.goal] + k] = len(fields)
            fields.append(excess.reshape(ny, nx))
    if not fields:
        return no_detours(len(slot_field))
    stacked = np.stack(fields)
    return DetourFields(slot_field, np.ascontiguousarray(stacked.transpose(1, 2, 0)), np.array([xmin, ymin, cell]),
                        np.ascontiguousarray(_zero_mask(stacked).transpose(1, 2, 0)))
