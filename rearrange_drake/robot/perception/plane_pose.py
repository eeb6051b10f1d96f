"""Planar tag pose from corner rays intersected with the known tag plane.

A full 6-DoF PnP pose of a small tag seen square-on is ill-conditioned: its depth and tilt
rest on sub-pixel differences between the corners, so corner noise becomes centimetres of depth
error. The tag's plane is known (z = 0 for a bottom face on the table, z = block height for a
top face), so each corner's ray is intersected with that plane and a 2-D rigid transform
(x, y, yaw) is fitted to the four points.

Corner order is OpenCV ArUco's: the marker image's top-left, top-right, bottom-right,
bottom-left. Tag convention (:mod:`rearrange_drake.robot.tags`): top face image right = block +x,
image up = block +y; bottom face (readable from below) image right = block +x, image up = block -y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera_model import CameraModel

FACES = ("bottom", "top")


def tag_corners_in_block(face: str, tag_side_m: float) -> np.ndarray:
    """(4, 2) x, y of the marker's corners (ArUco order) in the block frame, metres."""
    a = 0.5 * tag_side_m
    if face == "bottom":  # image up = block -y
        return np.array([[-a, -a], [a, -a], [a, a], [-a, a]])
    if face == "top":  # image up = block +y
        return np.array([[-a, a], [a, a], [a, -a], [-a, -a]])
    raise ValueError(f"face must be one of {FACES}, got {face!r}")


def intersect_plane(camera: CameraModel, pixels, plane_z_m: float) -> np.ndarray:
    """(m, 3) world points where the pixels' rays meet the plane z = plane_z_m; NaN rows where the
    ray is parallel to the plane or meets it behind the camera."""
    d = camera.rays_world(pixels)
    o = camera.p_WC
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_z_m - o[2]) / d[:, 2]
    t = np.where(np.isfinite(t) & (t > 0), t, np.nan)
    return o[None, :] + t[:, None] * d


@dataclass(frozen=True)
class PlanarTagPose:
    """A tag's planar pose fitted to its corners on the tag plane, with fit diagnostics."""

    x_m: float
    y_m: float
    yaw_rad: float
    sides_m: tuple  # the four measured side lengths
    rms_m: float  # RMS distance of the measured corners from the fitted ideal square
    range_m: float  # distance from the camera to the tag centre

    def plausible(self, tag_side_m: float, *, side_tolerance: float = 0.15) -> bool:
        """Corners form a square of the expected side: every side within ``side_tolerance``
        (a fraction) of ``tag_side_m`` and the fit residual under half that."""
        if not math.isfinite(self.rms_m) or not all(math.isfinite(v) for v in self.sides_m):
            return False
        if any(abs(v - tag_side_m) > side_tolerance * tag_side_m for v in self.sides_m):
            return False
        return self.rms_m <= 0.5 * side_tolerance * tag_side_m


def planar_tag_poses(camera: CameraModel, corners_px, *, plane_z_m: float, face: str,
                     tag_side_m: float) -> list[PlanarTagPose | None]:
    """Fit x, y, yaw of m tags at once from their corner pixels, (m, 4, 2) in ArUco order.

    One entry per tag; None where a corner ray misses the plane. ``yaw_rad`` is the block's yaw
    (the tag's axes are the block's), in (-pi, pi].
    """
    C = np.asarray(corners_px, dtype=np.float64).reshape(-1, 4, 2)
    n = len(C)
    if n == 0:
        return []
    P = intersect_plane(camera, C.reshape(-1, 2), plane_z_m).reshape(n, 4, 3)
    w = P[:, :, :2]
    m = tag_corners_in_block(face, tag_side_m)
    c = w.mean(axis=1)
    wc = w - c[:, None, :]
    s = np.sum(m[None, :, 0] * wc[:, :, 1] - m[None, :, 1] * wc[:, :, 0], axis=1)
    k = np.sum(m[None, :, 0] * wc[:, :, 0] + m[None, :, 1] * wc[:, :, 1], axis=1)
    yaw = np.arctan2(s, k)
    cs, sn = np.cos(yaw), np.sin(yaw)
    fitted = np.stack((m[None, :, 0] * cs[:, None] - m[None, :, 1] * sn[:, None],
                       m[None, :, 0] * sn[:, None] + m[None, :, 1] * cs[:, None]), axis=2)
    rms = np.sqrt(np.mean(np.sum((wc - fitted) ** 2, axis=2), axis=1))
    sides = np.linalg.norm(np.roll(w, -1, axis=1) - w, axis=2)
    rng = np.linalg.norm(np.column_stack((c, np.full(n, plane_z_m))) - camera.p_WC, axis=1)
    ok = np.all(np.isfinite(P.reshape(n, -1)), axis=1)
    return [PlanarTagPose(x_m=float(c[i, 0]), y_m=float(c[i, 1]), yaw_rad=float(yaw[i]),
                          sides_m=tuple(float(v) for v in sides[i]), rms_m=float(rms[i]), range_m=float(rng[i]))
            if ok[i] else None for i in range(n)]


def planar_tag_pose(camera: CameraModel, corners_px, *, plane_z_m: float, face: str,
                    tag_side_m: float) -> PlanarTagPose | None:
    """``planar_tag_poses`` for one tag's (4, 2) corner pixels; None when a ray misses the plane."""
    return planar_tag_poses(camera, np.asarray(corners_px).reshape(1, 4, 2), plane_z_m=plane_z_m, face=face,
                            tag_side_m=tag_side_m)[0]
