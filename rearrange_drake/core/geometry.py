"""Planar geometry in plain NumPy (validation, sampling checks, tests), and angle wrapping.

Poses are (x, y, theta [rad]); sizes are full side lengths (sx, sy).
The surrogate has its own compiled versions of the rectangle tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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
    worst = 0.0
    n = len(state)
    for i in range(n):
        for j in range(i + 1, n):
            if boxes_overlap(state[i], sizes[i], state[j], sizes[j]):
                worst = max(worst, penetration_depth(state[i], sizes[i], state[j], sizes[j]))
    return worst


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
            if _sat_depth(x, y, th, hx, hy, placed[j, 0], placed[j, 1], placed[j, 2], qx, qy) > tolerance:
                ok = False
                break
        if ok:
            return k
    return -1


@njit(cache=True)
def _sat_depth(ax, ay, ath, ahx, ahy, bx, by, bth, bhx, bhy):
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
        ov = ra + rb - abs(dx * nx + dy * ny)
        if ov < depth:
            depth = ov
    return depth
