"""Synthetic tag images without a renderer (for tests and examples): each block face's tag
texture warped into a pinhole camera's image by the homography of the face's plane, with optional
blur and noise."""

from __future__ import annotations

import math

import numpy as np

from .camera_model import CameraModel
from .plane_pose import tag_corners_in_block


def face_texture(tag_id: int, pixels: int, tag_fraction: float = 0.8) -> np.ndarray:
    """(pixels, pixels) uint8 face image: the tag36h11 marker, ``tag_fraction`` of the side,
    centred on a white face (the ``rearrange_drake.robot.tags`` layout)."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = int(round(pixels * tag_fraction))
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), side)
    face = np.full((pixels, pixels), 255, dtype=np.uint8)
    o = (pixels - side) // 2
    face[o:o + side, o:o + side] = marker
    return face


def render_tags(camera: CameraModel, blocks, *, face: str, plane_z_m: float, block_size_m: float,
                tag_fraction: float = 0.8, texture_px: int = 400, supersample: int = 4,
                blur_sigma_px: float = 0.0, noise_std: float = 0.0, rng: np.random.Generator | None = None,
                background: int = 200, textures: dict | None = None) -> np.ndarray:
    """Gray uint8 image of square faces seen by ``camera``.

    ``blocks``: iterable of (tag_id, x_m, y_m, yaw_rad). ``textures`` may map a tag id to its own
    face image (e.g. a corrupted marker). Rendering is supersampled ``supersample`` times, then
    area-averaged; ``noise_std`` (grey levels) needs ``rng``.
    """
    import cv2

    s = int(supersample)
    W, H = camera.width * s, camera.height * s
    big = CameraModel(camera.name, W, H, camera.fx * s, camera.fy * s, (camera.cx + 0.5) * s - 0.5,
                      (camera.cy + 0.5) * s - 0.5, camera.X_WC)
    img = np.full((H, W), background, dtype=np.uint8)
    n = texture_px
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], dtype=np.float32)
    corners_b = tag_corners_in_block(face, block_size_m)  # the face texture's corners (same layout as the tag's)
    for tag_id, x, y, yaw in blocks:
        c, sn = math.cos(yaw), math.sin(yaw)
        pw = corners_b @ np.array([[c, sn], [-sn, c]]) + np.array([x, y])
        px = big.project(np.column_stack((pw, np.full(4, plane_z_m))))
        if not np.all(np.isfinite(px)):
            continue
        tex = textures.get(tag_id) if textures else None
        if tex is None:
            tex = face_texture(tag_id, n, tag_fraction)
        Hm = cv2.getPerspectiveTransform(src, px.astype(np.float32))
        warped = cv2.warpPerspective(tex, Hm, (W, H), flags=cv2.INTER_LINEAR, borderValue=0)
        mask = cv2.warpPerspective(np.full_like(tex, 255), Hm, (W, H), flags=cv2.INTER_NEAREST, borderValue=0)
        img[mask > 0] = warped[mask > 0]
    if s > 1:
        img = cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    out = img.astype(np.float64)
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px)
    if noise_std > 0:
        if rng is None:
            raise ValueError("noise_std > 0 needs rng (a seeded numpy Generator)")
        out = out + rng.normal(0.0, noise_std, out.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
