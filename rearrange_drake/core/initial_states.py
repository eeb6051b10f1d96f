"""Initial states: drawn from a problem's ``initial`` spec, and checked.

``poses`` returns the file's poses; ``random`` places the blocks one by one at uniform
random poses without overlap (in a region, or in per-class regions); ``packed`` makes a
tight grid cluster with the block ids shuffled. States are (n, 3) arrays of x, y in length
units and theta in radians.

Whether a file is valid does not depend on a seed: :func:`check_feasible` (run when the
file is loaded) accepts at most :data:`MAX_BLOCKS` blocks and, for ``random``, every
block fits its region at :data:`MIN_FIT_FRACTION` of orientations or more and every
region's packing factor (total block area / region area, the region of ``packing_factor``
being the centred square of that packing) is at most :data:`MAX_RANDOM_PACKING`. Regions
that overlap are checked one by one. Placing a valid file can still fail for one seed
(the attempt budget ``initial.random.max_attempts`` spent, see :func:`_random_state`):
that raises :class:`PlacementError`, the failure of that run (``rearrange plan`` exits
1), not bad input.

This module reads the problem by attribute only, so that the problem model can call it
(:meth:`Problem.make_task <rearrange_drake.core.problem.Problem.make_task>`) without an
import circle.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import ProblemError
from .geometry import BlockHash, first_overlap, hash_insert, hash_overlaps, hash_remove, place_first_free
from .jit import njit

if TYPE_CHECKING:
    from .problem import Problem

MAX_BLOCKS = 100_000
"""Most blocks a problem may have (checked before any per-block work on the state)."""

MAX_RANDOM_PACKING = 0.45
"""Largest packing factor of a region that random non-overlapping placement fills reliably
(total block area / region area)."""

MIN_FIT_FRACTION = 0.01
"""Smallest share of orientations at which each block must fit its region (uniform random
angles are drawn)."""

EVICTION_TRIES = 64
"""Candidate poses the second placement pass draws for a block before it evicts blocks."""


class PlacementError(ProblemError):
    """A valid problem whose random initial state could not be placed with one seed within
    the attempt budget (``initial.random.max_attempts``).

    Seed-dependent: callers report it as the failure of that run or trial, not as bad
    input (``rearrange plan`` exits 1). It is a :class:`ProblemError`, so code that only
    knows ProblemError still reports it as one line.
    """


def make_initial_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """Draw the initial state described by ``problem.initial`` with ``rng``.

    Raises :class:`PlacementError` when a ``random`` state cannot be placed with this ``rng``."""
    spec = problem.initial
    if spec.mode == "poses":
        return spec.poses.copy()
    if spec.mode == "packed":
        return _packed_state(problem, rng)
    return _random_state(problem, rng)


def check_feasible(problem: Problem) -> None:
    """Raise ProblemError unless the problem's block count and initial spec are feasible
    (see the module docstring); cheap, and independent of any seed."""
    n = problem.num_blocks
    if n > MAX_BLOCKS:
        raise ProblemError(problem.source, "blocks", f"{n} blocks; a problem may have at most {MAX_BLOCKS}")
    if problem.initial.mode != "random":
        return
    sizes = problem.block_sizes
    angles = np.linspace(0.0, math.pi, 360, endpoint=False)
    c, s = np.abs(np.cos(angles)), np.abs(np.sin(angles))
    for key, region, members in placement_groups(problem):
        xmin, xmax, ymin, ymax = region
        kinds, first = np.unique(sizes[members], axis=0, return_index=True)
        for k in range(0, len(kinds), 1000):
            sx, sy = kinds[k:k + 1000, :1], kinds[k:k + 1000, 1:]
            share = np.mean((sx * c + sy * s <= xmax - xmin + 1e-9) & (sx * s + sy * c <= ymax - ymin + 1e-9), axis=1)
            bad = np.flatnonzero(share < MIN_FIT_FRACTION)
            if len(bad):
                j = int(members[first[k + bad[0]]])
                where = f"in region {[round(v, 4) for v in region]}"
                what = (f"does not fit {where}" if share[bad[0]] == 0 else
                        f"fits {where} at only {100 * share[bad[0]]:.1f}% of orientations (random placement "
                        f"needs {100 * MIN_FIT_FRACTION:g}%)")
                raise ProblemError(problem.source, key, f"block {j} ({sizes[j, 0]:g} x {sizes[j, 1]:g}) {what}")
        pf = float(np.sum(sizes[members, 0] * sizes[members, 1])) / ((xmax - xmin) * (ymax - ymin))
        if pf > MAX_RANDOM_PACKING + 1e-9:
            raise ProblemError(problem.source, key,
                               f"cannot place {len(members)} blocks without overlap in region "
                               f"{[round(v, 4) for v in region]} (packing factor {pf:.2f}): random placement "
                               f"fills at most {MAX_RANDOM_PACKING}")


def placement_groups(problem: Problem) -> list[tuple[str, tuple[float, float, float, float], np.ndarray]]:
    """(key path, region, block ids) of each region of a ``random`` spec: each class of
    ``class_regions``, then the common region (or packing-factor square) of the others."""
    spec = problem.initial
    class_regions = spec.class_regions or {}
    ids: dict[str | None, list[int]] = {}  # None: the blocks of the common region
    for b in problem.blocks:
        ids.setdefault(b.cls if b.cls in class_regions else None, []).append(b.id)
    groups = [(f"initial.random.class_regions.{cls}", tuple(region), np.array(ids[cls], dtype=np.int64))
              for cls, region in class_regions.items()]
    if None not in ids:
        return groups
    rest = np.array(ids[None], dtype=np.int64)
    if spec.packing_factor is not None:
        sizes = problem.block_sizes
        area = float(np.sum(sizes[:, 0] * sizes[:, 1])) / spec.packing_factor
        xmin, xmax, ymin, ymax = problem.workspace.inner_bounds
        side = math.sqrt(area)
        if side > min(xmax - xmin, ymax - ymin) + 1e-9:
            raise ProblemError(problem.source, "initial.random.packing_factor", f"{spec.packing_factor:g} needs a "
                                                                                f"{side:.3g} square region, larger "
                                                                                f"than the inner region")
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        region = (cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2)
        groups.append(("initial.random.packing_factor", region, rest))
    else:
        groups.append(("initial.random.region", tuple(spec.region), rest))
    return groups


def _random_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """Two passes: sequential placement that starts again when a block jams, at most
    ``max_attempts`` candidate poses (the original method: a seed it places gets the same
    state as ever); then, from where that stopped, placement that evicts the blocks in the
    way of a jammed block and places them again later, at most ``max_attempts`` candidate
    poses per 1000 blocks (at least ``max_attempts``)."""
    spec = problem.initial
    sizes = problem.block_sizes
    n = len(sizes)
    groups = placement_groups(problem)
    block_regions: list = [None] * n
    for _, region, members in groups:
        for j in members:
            block_regions[j] = region
    regions = np.array(block_regions, dtype=np.float64)
    near = BlockHash(sizes, (regions[:, 0].min(), regions[:, 1].max(), regions[:, 2].min(), regions[:, 3].max()))
    # pass 1: random sequential placement; when one block jams (no free spot in ``per_block``
    # tries), start the whole placement again, up to ``max_attempts`` tries in all
    per_block = 320
    attempts = 0
    while True:
        state = np.zeros((n, 3))
        near.clear()
        placed = 0
        for i in range(n):
            xmin, xmax, ymin, ymax = block_regions[i]
            for _ in range(per_block // 32):
                attempts += 32
                th = rng.uniform(-math.pi, math.pi, 32)
                c = np.abs(np.cos(th)); sn = np.abs(np.sin(th))
                ex = 0.5 * (sizes[i, 0] * c + sizes[i, 1] * sn)
                ey = 0.5 * (sizes[i, 0] * sn + sizes[i, 1] * c)
                ux, uy = rng.random(32), rng.random(32)
                fits = (xmax - xmin >= 2 * ex) & (ymax - ymin >= 2 * ey)
                cand = np.stack([xmin + ex + ux * (xmax - xmin - 2 * ex),
                                 ymin + ey + uy * (ymax - ymin - 2 * ey), th], axis=1)[fits]
                if place_first_free(cand, i, state, sizes, 0.0, *near.arrays) >= 0:
                    placed = i + 1
                    break
            else:
                break  # block i jammed
            if attempts > spec.max_attempts:
                break
        else:
            return state
        if attempts > spec.max_attempts:
            break
    # pass 2: the blocks not yet placed, in id order; evicted blocks queue up again
    queue = np.zeros(n, dtype=np.int64)
    queue[:n - placed] = np.arange(placed, n)
    qstart, qlen, attempts = 0, n - placed, 0
    budget = spec.max_attempts * -(-n // 1000)
    while qlen > 0 and attempts < budget:
        u = rng.random((max(EVICTION_TRIES, min(65536, budget - attempts)), 3))
        qstart, qlen, used = _evicting_fill(state, sizes, regions, queue, qstart, qlen, u, EVICTION_TRIES,
                                            *near.arrays)
        attempts += used
    if qlen == 0:
        return state
    first = int(queue[qstart])
    rkey, region, members = next(g for g in groups if first in g[2])
    xmin, xmax, ymin, ymax = region
    pf = float(np.sum(sizes[members, 0] * sizes[members, 1])) / ((xmax - xmin) * (ymax - ymin))
    raise PlacementError(problem.source, rkey,
                         f"cannot place {len(members)} blocks without overlap in region "
                         f"{[round(v, 4) for v in region]} (packing factor {pf:.2f}) "
                         f"with this seed in {spec.max_attempts} + {budget} attempts (initial.random.max_attempts: "
                         f"restarts, then evictions at {spec.max_attempts} per 1000 blocks)")


@njit(cache=True)
def _evicting_fill(state, sizes, regions, queue, qstart, qlen, u, tries, x0, y0, radii, level_of, cell_w, rmax,
                   members, level_start, head, nxt, cellx, celly, inserted, scratch):
    """Place the queued blocks (ring buffer ``queue[qstart:qstart + qlen]`` mod n) with the
    random numbers ``u`` (K x 3, uniform [0, 1): angle, x, y), ``tries`` candidates each: the
    first free candidate, else the fitting candidate that overlaps the fewest placed blocks,
    whose blocks are evicted (queued again). Returns (qstart, qlen, rows of ``u`` used)."""
    n = state.shape[0]
    used = 0
    hits = np.empty(n, dtype=np.int64)
    while qlen > 0 and used + tries <= u.shape[0]:
        i = queue[qstart]
        qstart = (qstart + 1) % n
        qlen -= 1
        hx, hy = 0.5 * sizes[i, 0], 0.5 * sizes[i, 1]
        xmin, xmax, ymin, ymax = regions[i, 0], regions[i, 1], regions[i, 2], regions[i, 3]
        best = n + 1  # blocks in the way at the best candidate so far (n + 1: no candidate fitted)
        bx = by = bth = 0.0
        for _ in range(tries):
            th = -math.pi + 2.0 * math.pi * u[used, 0]
            c, s = abs(math.cos(th)), abs(math.sin(th))
            ex, ey = hx * c + hy * s, hx * s + hy * c
            x = xmin + ex + u[used, 1] * (xmax - xmin - 2.0 * ex)
            y = ymin + ey + u[used, 2] * (ymax - ymin - 2.0 * ey)
            used += 1
            if xmax - xmin < 2.0 * ex or ymax - ymin < 2.0 * ey:
                continue
            k = hash_overlaps(x, y, th, hx, hy, state, sizes, 0.0, best, hits, x0, y0, radii, level_of, cell_w,
                              rmax, members, level_start, head, nxt, cellx, celly, inserted, scratch)
            if k < best:
                best, bx, by, bth = k, x, y, th
            if k == 0:
                break
        if best > n:  # no candidate fitted the region: queue it again
            queue[(qstart + qlen) % n] = i
            qlen += 1
            continue
        if best > 0:
            k = hash_overlaps(bx, by, bth, hx, hy, state, sizes, 0.0, n + 1, hits, x0, y0, radii, level_of, cell_w,
                              rmax, members, level_start, head, nxt, cellx, celly, inserted, scratch)
            for m in range(k):
                j = hits[m]
                hash_remove(j, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                            head, nxt, cellx, celly, inserted, scratch)
                queue[(qstart + qlen) % n] = j
                qlen += 1
        state[i, 0], state[i, 1], state[i, 2] = bx, by, bth
        hash_insert(i, bx, by, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                    head, nxt, cellx, celly, inserted, scratch)
    return qstart, qlen, used


def _packed_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """A tight axis-aligned grid cluster, near-square, centred in the region; ids shuffled."""
    spec = problem.initial
    sizes = problem.block_sizes
    n = len(sizes)
    pitch_x = float(sizes[:, 0].max()) + spec.gap
    pitch_y = float(sizes[:, 1].max()) + spec.gap
    xmin, xmax, ymin, ymax = spec.region
    cols = max(1, int(math.ceil(math.sqrt(n * pitch_y / pitch_x))))
    rows = int(math.ceil(n / cols))
    if cols * pitch_x - spec.gap > xmax - xmin + 1e-9 or rows * pitch_y - spec.gap > ymax - ymin + 1e-9:
        raise ProblemError(problem.source, "initial.packed", f"a {cols} x {rows} cluster does not fit the region")
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    cells = [(c, r) for r in range(rows) for c in range(cols)][:n]
    order = rng.permutation(n)
    state = np.zeros((n, 3))
    for block, cell in zip(order, cells):
        state[block, 0] = cx + (cell[0] - (cols - 1) / 2) * pitch_x
        state[block, 1] = cy + (cell[1] - (rows - 1) / 2) * pitch_y
    return state


def check_state(problem: Problem, state: np.ndarray, key: str = "state", tolerance: float = 1e-6) -> None:
    """Raise ProblemError if ``state`` has the wrong shape, a block outside the workspace,
    or two blocks overlapping by more than ``tolerance`` (length units). About linear in the
    number of blocks (spatial-hash broadphase, :func:`~.geometry.first_overlap`)."""
    state = np.asarray(state, dtype=np.float64)
    n = problem.num_blocks
    if state.shape != (n, 3) or not np.all(np.isfinite(state)):
        raise ProblemError(problem.source, key, f"must be {n} finite poses [x, y, theta], got shape {state.shape}")
    sizes = problem.block_sizes
    xmin, xmax, ymin, ymax = problem.workspace.bounds
    c, s = np.abs(np.cos(state[:, 2])), np.abs(np.sin(state[:, 2]))
    ex = 0.5 * (sizes[:, 0] * c + sizes[:, 1] * s)  # half extents of the axis-aligned bounding boxes
    ey = 0.5 * (sizes[:, 0] * s + sizes[:, 1] * c)
    outside = np.flatnonzero((state[:, 0] - ex < xmin - tolerance) | (state[:, 0] + ex > xmax + tolerance)
                             | (state[:, 1] - ey < ymin - tolerance) | (state[:, 1] + ey > ymax + tolerance))
    if len(outside):
        i = int(outside[0])
        raise ProblemError(problem.source, f"{key}[{i}]",
                           f"block {i} at ({state[i, 0]:g}, {state[i, 1]:g}) is outside the workspace")
    pair = first_overlap(state, sizes, tolerance)
    if pair is not None:
        i, j = pair
        raise ProblemError(problem.source, f"{key}[{j}]", f"block {j} overlaps block {i}")
