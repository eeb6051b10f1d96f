"""Planar geometry in plain NumPy (validation, sampling checks, tests), and angle wrapping.

Poses are (x, y, theta [rad]); sizes are full side lengths (sx, sy).
The surrogate has its own compiled versions of the rectangle tests.

Whole-state tests (:func:`max_overlap`, :func:`first_overlap`) and the random placement
(:mod:`.initial_states`) find candidate pairs with a spatial hash (:class:`BlockHash`) and
run the exact separating axis test only on pairs whose circumscribed circles meet: about
linear in the number of blocks for states without overlaps, whatever their sizes and spread.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit


def wrap_angle(d, period=2 * math.pi):
    """Angle(s) ``d`` [rad] wrapped into [-period/2, period/2) (a block of rotational symmetry
    order k compares angles modulo ``period`` = 2 pi / k). Takes floats or NumPy arrays;
    :data:`wrap_angle_kernel` is the same function compiled for numba kernels."""
    return d - period * np.floor(d / period + 0.5)


wrap_angle_kernel = njit(cache=True, inline="always")(wrap_angle)
""":func:`wrap_angle` for compiled (numba) code: the one formula, compiled."""


def box_corners(pose, size) -> np.ndarray:
    """The 4 corners (4 x 2) of a rectangle of ``size`` at ``pose``, counter-clockwise."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
    c, s = math.cos(th), math.sin(th)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([x, y])


def penetration_depth(pose_a, size_a, pose_b, size_b) -> float:
    """Depth of overlap of two rectangles by the separating axis test (<= 0: apart)."""
    ca = box_corners(pose_a, size_a)
    cb = box_corners(pose_b, size_b)
    depth = math.inf
    for th in (float(pose_a[2]), float(pose_b[2])):
        for axis in ((math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))):
            pa = ca @ axis
            pb = cb @ axis
            overlap = min(pa.max(), pb.max()) - max(pa.min(), pb.min())
            depth = min(depth, overlap)
    return depth


def boxes_overlap(pose_a, size_a, pose_b, size_b, tolerance: float = 0.0) -> bool:
    """True if the rectangles overlap by more than ``tolerance`` (length units)."""
    ra = 0.5 * math.hypot(size_a[0], size_a[1])
    rb = 0.5 * math.hypot(size_b[0], size_b[1])
    if math.hypot(pose_a[0] - pose_b[0], pose_a[1] - pose_b[1]) >= ra + rb:
        return False
    return penetration_depth(pose_a, size_a, pose_b, size_b) > tolerance


def max_overlap(state: np.ndarray, sizes: np.ndarray) -> float:
    """The largest pairwise penetration depth in a state (0 if nothing overlaps)."""
    state, sizes = _as_state(state, sizes)
    if len(state) < 2:
        return 0.0
    return float(_max_depth(state, sizes, *BlockHash(sizes, _bounds(state)).arrays))


def first_overlap(state: np.ndarray, sizes: np.ndarray, tolerance: float = 0.0) -> tuple[int, int] | None:
    """The first pair (i, j), i < j in lexicographic order, of rectangles that overlap by more
    than ``tolerance`` (length units); None if there is none."""
    state, sizes = _as_state(state, sizes)
    if len(state) < 2:
        return None
    i, j = _first_pair(state, sizes, float(tolerance), *BlockHash(sizes, _bounds(state)).arrays)
    return None if i < 0 else (int(i), int(j))


def _as_state(state, sizes) -> tuple[np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(state, dtype=np.float64).reshape(-1, 3),
            np.ascontiguousarray(sizes, dtype=np.float64).reshape(-1, 2))


def _bounds(state: np.ndarray) -> tuple[float, float, float, float]:
    xy = state[np.isfinite(state[:, :2]).all(axis=1), :2]
    if len(xy) == 0:
        return (0.0, 1.0, 0.0, 1.0)
    return (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max()))


class BlockHash:
    """A spatial hash of rectangles (``sizes``, n x 2) for finding those near a point.

    Blocks are grouped in levels by circumscribed radius (within a factor 2 in a level).
    A level hashes its blocks by square cells a little over twice its largest radius wide
    (at most 1e6 cells across ``bounds``, xmin, xmax, ymin, ymax), so a query scans the
    3 x 3 cells around a point, more cells for a larger query block, or all blocks of the
    level when that is fewer. ``arrays`` is what the compiled kernels take; blocks enter
    with :func:`hash_insert` and leave with :func:`hash_remove`.
    """

    def __init__(self, sizes: np.ndarray, bounds) -> None:
        sizes = np.ascontiguousarray(sizes, dtype=np.float64).reshape(-1, 2)
        n = len(sizes)
        hx, hy = 0.5 * sizes[:, 0], 0.5 * sizes[:, 1]
        radii = np.sqrt(hx * hx + hy * hy)
        with np.errstate(all="ignore"):
            ratio = radii / max(float(radii.min()) if n else 1.0, 1e-300)
            raw = np.floor(np.log2(np.where(np.isfinite(ratio) & (ratio >= 1.0), ratio, 1.0)))
        levels, level_of = np.unique(raw.astype(np.int64), return_inverse=True)
        level_of = level_of.astype(np.int64).reshape(-1)
        rmax = np.zeros(len(levels))
        np.maximum.at(rmax, level_of, np.nan_to_num(radii, nan=0.0, posinf=1e300))
        x0, x1, y0, y1 = (float(v) for v in bounds)
        extent = max(x1 - x0, y1 - y0)
        if not all(math.isfinite(v) for v in (x0, y0, extent)):
            x0, y0, extent = 0.0, 0.0, 1.0
        cell_w = np.maximum(np.maximum(2.0 * rmax * (1.0 + 1e-6), extent * 1e-6), 1e-300)
        members = np.argsort(level_of, kind="stable").astype(np.int64)
        level_start = np.searchsorted(level_of[members], np.arange(len(levels) + 1)).astype(np.int64)
        table = 1 << max(6, (2 * n).bit_length())
        self.arrays = (x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                       np.full(table, -1, dtype=np.int64), np.full(n, -1, dtype=np.int64),  # head, nxt
                       np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64),  # cell of each block
                       np.zeros(n, dtype=np.bool_), np.empty(n, dtype=np.int64))  # inserted, scratch

    def clear(self) -> None:
        """Take every block out."""
        head, nxt, _, _, inserted, _ = self.arrays[8:]
        head.fill(-1)
        nxt.fill(-1)
        inserted.fill(False)


@njit(cache=True, inline="always")
def _cell(v, v0, w):
    t = (v - v0) / w
    if not t > -1.0:  # also NaN
        t = -1.0
    elif t > 2.0e6:
        t = 2.0e6
    return int(math.floor(t))


@njit(cache=True, inline="always")
def _bucket(cx, cy, level, mask):
    return ((cx * 73856093) ^ (cy * 19349663) ^ (level * 83492791)) & mask


@njit(cache=True)
def hash_insert(i, x, y, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                head, nxt, cellx, celly, inserted, scratch):
    """Put block ``i``, centred at (x, y), into the hash."""
    lv = level_of[i]
    cx, cy = _cell(x, x0, cell_w[lv]), _cell(y, y0, cell_w[lv])
    b = _bucket(cx, cy, lv, head.shape[0] - 1)
    cellx[i], celly[i] = cx, cy
    nxt[i] = head[b]
    head[b] = i
    inserted[i] = True


@njit(cache=True)
def hash_remove(i, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                head, nxt, cellx, celly, inserted, scratch):
    """Take block ``i`` out of the hash."""
    b = _bucket(cellx[i], celly[i], level_of[i], head.shape[0] - 1)
    if head[b] == i:
        head[b] = nxt[i]
    else:
        j = head[b]
        while j >= 0 and nxt[j] != i:
            j = nxt[j]
        if j >= 0:
            nxt[j] = nxt[i]
    nxt[i] = -1
    inserted[i] = False


@njit(cache=True, inline="always")
def _near(x, y, r, lo, state, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
          head, nxt, cellx, celly, inserted, scratch):
    """Blocks in the hash, ids above ``lo``, whose circumscribed circle meets the circle
    (x, y, r), positions ``state``: their ids go to ``scratch[:count]``; returns the count."""
    count = 0
    mask = head.shape[0] - 1
    for lv in range(cell_w.shape[0]):
        first, last = level_start[lv], level_start[lv + 1]
        w = cell_w[lv]
        k = int(math.floor((r + rmax[lv]) / w + 1e-7)) + 1
        if 8 * (2 * k + 1) * (2 * k + 1) > last - first:  # few blocks for the cells to scan: test them all
            for m in range(first, last):
                j = members[m]
                if j > lo and inserted[j]:
                    rr = r + radii[j]
                    dx, dy = state[j, 0] - x, state[j, 1] - y
                    if dx * dx + dy * dy < rr * rr:
                        scratch[count] = j
                        count += 1
            continue
        cx, cy = _cell(x, x0, w), _cell(y, y0, w)
        for gy in range(cy - k, cy + k + 1):
            for gx in range(cx - k, cx + k + 1):
                j = head[_bucket(gx, gy, lv, mask)]
                while j >= 0:
                    if j > lo and cellx[j] == gx and celly[j] == gy and level_of[j] == lv:
                        rr = r + radii[j]
                        dx, dy = state[j, 0] - x, state[j, 1] - y
                        if dx * dx + dy * dy < rr * rr:
                            scratch[count] = j
                            count += 1
                    j = nxt[j]
    return count


@njit(cache=True, inline="always")
def hash_overlaps(x, y, th, hx, hy, state, sizes, tolerance, limit, out, x0, y0, radii, level_of, cell_w, rmax,
                  members, level_start, head, nxt, cellx, celly, inserted, scratch):
    """Blocks in the hash that a rectangle (centre, angle [rad], half sizes) overlaps by more
    than ``tolerance`` (length units): their ids go to ``out`` (as many as fit); counting
    stops at ``limit``. Returns the count."""
    c = _near(x, y, math.sqrt(hx * hx + hy * hy), -1, state, x0, y0, radii, level_of, cell_w, rmax, members,
              level_start, head, nxt, cellx, celly, inserted, scratch)
    count = 0
    for m in range(c):
        j = scratch[m]
        if _sat_overlap(x, y, th, hx, hy, state[j, 0], state[j, 1], state[j, 2], 0.5 * sizes[j, 0],
                        0.5 * sizes[j, 1]) > tolerance:
            if count < out.shape[0]:
                out[count] = j
            count += 1
            if count >= limit:
                break
    return count


@njit(cache=True)
def place_first_free(candidates, i, state, sizes, tolerance, x0, y0, radii, level_of, cell_w, rmax, members,
                     level_start, head, nxt, cellx, celly, inserted, scratch):
    """:func:`first_free_pose` against the blocks in a :class:`BlockHash`: the index of the
    first candidate pose (K x 3) of block ``i`` that overlaps none of them by more than
    ``tolerance``, or -1. A free candidate is stored in ``state[i]`` and ``i`` enters the hash."""
    hx, hy = 0.5 * sizes[i, 0], 0.5 * sizes[i, 1]
    none = np.empty(0, dtype=np.int64)
    for k in range(candidates.shape[0]):
        x, y, th = candidates[k, 0], candidates[k, 1], candidates[k, 2]
        if hash_overlaps(x, y, th, hx, hy, state, sizes, tolerance, 1, none, x0, y0, radii, level_of, cell_w, rmax,
                         members, level_start, head, nxt, cellx, celly, inserted, scratch) == 0:
            state[i, 0], state[i, 1], state[i, 2] = x, y, th
            hash_insert(i, x, y, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                        head, nxt, cellx, celly, inserted, scratch)
            return k
    return -1


@njit(cache=True)
def _first_pair(state, sizes, tolerance, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                head, nxt, cellx, celly, inserted, scratch):
    n = state.shape[0]
    for i in range(n):
        hash_insert(i, state[i, 0], state[i, 1], x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                    head, nxt, cellx, celly, inserted, scratch)
    for i in range(n):
        hx, hy = 0.5 * sizes[i, 0], 0.5 * sizes[i, 1]
        c = _near(state[i, 0], state[i, 1], radii[i], i, state, x0, y0, radii, level_of, cell_w, rmax, members,
                  level_start, head, nxt, cellx, celly, inserted, scratch)
        jmin = n
        for m in range(c):
            j = scratch[m]
            if j < jmin and _sat_overlap(state[i, 0], state[i, 1], state[i, 2], hx, hy, state[j, 0], state[j, 1],
                                         state[j, 2], 0.5 * sizes[j, 0], 0.5 * sizes[j, 1]) > tolerance:
                jmin = j
        if jmin < n:
            return i, jmin
    return -1, -1


@njit(cache=True)
def _max_depth(state, sizes, x0, y0, radii, level_of, cell_w, rmax, members, level_start,
               head, nxt, cellx, celly, inserted, scratch):
    n = state.shape[0]
    for i in range(n):
        hash_insert(i, state[i, 0], state[i, 1], x0, y0, radii, level_of, cell_w, rmax, members, level_start,
                    head, nxt, cellx, celly, inserted, scratch)
    worst = 0.0
    for i in range(n):
        hx, hy = 0.5 * sizes[i, 0], 0.5 * sizes[i, 1]
        c = _near(state[i, 0], state[i, 1], radii[i], i, state, x0, y0, radii, level_of, cell_w, rmax, members,
                  level_start, head, nxt, cellx, celly, inserted, scratch)
        for m in range(c):
            j = scratch[m]
            d = _sat_overlap(state[i, 0], state[i, 1], state[i, 2], hx, hy, state[j, 0], state[j, 1], state[j, 2],
                             0.5 * sizes[j, 0], 0.5 * sizes[j, 1])
            if d > worst:
                worst = d
    return worst


@njit(cache=True)
def _sat_overlap(ax, ay, ath, ahx, ahy, bx, by, bth, bhx, bhy):
    """:func:`penetration_depth` of two rectangles given by centre, angle and half sizes:
    the smallest overlap of their projections on the four edge normals."""
    ca, sa = math.cos(ath), math.sin(ath)
    cb, sb = math.cos(bth), math.sin(bth)
    dx, dy = bx - ax, by - ay
    depth = 1e300
    for k in range(4):
        if k == 0:
            nx, ny = ca, sa
        elif k == 1:
            nx, ny = -sa, ca
        elif k == 2:
            nx, ny = cb, sb
        else:
            nx, ny = -sb, cb
        ra = ahx * abs(ca * nx + sa * ny) + ahy * abs(-sa * nx + ca * ny)
        rb = bhx * abs(cb * nx + sb * ny) + bhy * abs(-sb * nx + cb * ny)
        ov = min(ra + rb - abs(dx * nx + dy * ny), 2.0 * ra, 2.0 * rb)  # one interval may contain the other
        if ov < depth:
            depth = ov
    return depth


@njit(cache=True)
def first_free_pose(candidates, size, placed, placed_sizes, tolerance):
    """Index of the first candidate pose (K x 3) of a rectangle of ``size`` that overlaps
    none of the ``placed`` rectangles by more than ``tolerance``; -1 if none."""
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    r = math.sqrt(hx * hx + hy * hy)
    for k in range(candidates.shape[0]):
        x, y, th = candidates[k, 0], candidates[k, 1], candidates[k, 2]
        ok = True
        for j in range(placed.shape[0]):
            qx, qy = 0.5 * placed_sizes[j, 0], 0.5 * placed_sizes[j, 1]
            dx = placed[j, 0] - x
            dy = placed[j, 1] - y
            rr = r + math.sqrt(qx * qx + qy * qy)
            if dx * dx + dy * dy >= rr * rr:
                continue
            if _sat_overlap(x, y, th, hx, hy, placed[j, 0], placed[j, 1], placed[j, 2], qx, qy) > tolerance:
                ok = False
                break
        if ok:
            return k
    return -1
