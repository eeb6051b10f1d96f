"""AprilTag (tag36h11) detection with OpenCV's ArUco detector and sub-pixel corner refinement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CORNER_REFINEMENTS = ("subpix", "contour", "apriltag", "none")


@dataclass(frozen=True)
class TagDetection:
    """One detected marker: its id and (4, 2) corner pixels in ArUco order (the marker image's
    top-left, top-right, bottom-right, bottom-left)."""

    tag_id: int
    corners_px: np.ndarray


def make_detector(corner_refinement: str = "contour"):
    """A ``cv2.aruco.ArucoDetector`` for tag36h11 with the given corner refinement."""
    import cv2

    aruco = cv2.aruco
    methods = {"subpix": aruco.CORNER_REFINE_SUBPIX, "contour": aruco.CORNER_REFINE_CONTOUR,
               "apriltag": aruco.CORNER_REFINE_APRILTAG, "none": aruco.CORNER_REFINE_NONE}
    if corner_refinement not in methods:
        raise ValueError(f"corner_refinement must be one of {CORNER_REFINEMENTS}, got {corner_refinement!r}")
    params = aruco.DetectorParameters()
    params.cornerRefinementMethod = methods[corner_refinement]
    params.cornerRefinementWinSize = 3
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    # Sample 8 x 8 pixels per marker cell when reading the bits (OpenCV's default is 4): small,
    # noisy, oblique tags decode more often (synthetic check: 357 -> 360 of 360 tags).
    params.perspectiveRemovePixelPerCell = 8
    # Correct at most 2 bit errors (OpenCV's default 0.6 allows 3 for tag36h11): seen from below, a
    # block's dark side faces frame its white margin, and with 3 corrections that outer quad once
    # decoded as a wrong id (31 read as 51, 1 of 960 rendered tags) instead of the real marker.
    params.errorCorrectionRate = 0.4
    dictionary = aruco.getPredefinedDictionary(aruco.DICT_APRILTAG_36h11)
    return aruco.ArucoDetector(dictionary, params)


def to_gray(image) -> np.ndarray:
    """uint8 gray image from gray (h, w), RGB (h, w, 3) or RGBA (h, w, 4) data."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    raise ValueError(f"image must be (h, w), (h, w, 3) or (h, w, 4), got shape {img.shape}")


def detect_tags(image, detector=None) -> list[TagDetection]:
    """All tag36h11 markers in ``image`` (gray, RGB or RGBA uint8)."""
    detector = detector if detector is not None else make_detector()
    corners, ids, _ = detector.detectMarkers(to_gray(image))
    if ids is None:
        return []
    return [TagDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2)) for i, c in zip(ids.ravel(), corners)]
