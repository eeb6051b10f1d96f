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


RETRY_THRESHOLD_WINDOW_MAX_PX = 53
"""The largest adaptive-threshold window (pixels; OpenCV's default 23) of the second pass of
:func:`detect_tags`. Seen from under the table, a tag in a packed row between the dark side
faces of its neighbours was once found as a candidate square but not decoded by the default
windows for 30 s of a Word-IcRa run, at rest and flat (the run failed on it as unseen); with
windows up to 53 pixels it decoded, 0.06 mm and 2.7 degrees from its true pose
(``benchmarks/perception.md``)."""


def _detect(detector, gray) -> list[TagDetection]:
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    return [TagDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2)) for i, c in zip(ids.ravel(), corners)]


def retry_detector(detector):
    """``detector`` with adaptive-threshold windows up to :data:`RETRY_THRESHOLD_WINDOW_MAX_PX`
    (the same dictionary and corner refinement)."""
    import cv2

    params = detector.getDetectorParameters()
    params.adaptiveThreshWinSizeMax = max(params.adaptiveThreshWinSizeMax, RETRY_THRESHOLD_WINDOW_MAX_PX)
    return cv2.aruco.ArucoDetector(detector.getDictionary(), params)


def detect_tags(image, detector=None, *, expected_ids=None) -> list[TagDetection]:
    """All tag36h11 markers in ``image`` (gray, RGB or RGBA uint8).

    ``expected_ids``: ids that should be in the image. If some are not found, a second pass
    with wider adaptive-threshold windows (:func:`retry_detector`) adds those of them it finds
    (and nothing else); it costs one more detection only in frames that miss a block."""
    detector = detector if detector is not None else make_detector()
    gray = to_gray(image)
    found = _detect(detector, gray)
    if expected_ids is not None:
        missing = {int(i) for i in expected_ids} - {d.tag_id for d in found}
        if missing:
            found += [d for d in _detect(retry_detector(detector), gray) if d.tag_id in missing]
    return found
