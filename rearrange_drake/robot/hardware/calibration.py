"""Camera calibration (OpenCV, no Drake): intrinsics and distortion from images of a ChArUco
board, and the camera's world pose from AprilTags at known places on the table.

Tag file (YAML, for ``rearrange calibrate pose``)::

    family: tag36h11
    tag_size_m: 0.0508          # side of the marker's black square, metres
    tags:                       # tag id -> X_WT, the tag frame in the world frame
      0: {translation_m: [-0.15, -0.10, 0.0], rotation_rpy_deg: [180, 0, 0]}
      1: {translation_m: [0.15, 0.10, 0.0], rotation_rpy_deg: [180, 0, 90]}

Tag frame T: origin at the marker's centre, x = the marker image's right, y = the marker image's
up, z out of the printed face (towards whoever reads it). A tag lying face up on the table and
read from above has rotation_rpy_deg [0, 0, yaw]; one face down on a transparent table, read
from below, has [180, 0, yaw]. Poses may also give ``rotation_matrix`` instead of
``rotation_rpy_deg``, as in camera files.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ...core.errors import InputError
from ...core.files import read_yaml
from ...core.yaml_nodes import excerpt
from ..perception.camera_model import CameraModel, _number, _numbers, rpy_to_matrix

TAG_FAMILIES = ("tag36h11",)
"""Families ``calibrate pose`` reads (the project's detector: ``perception.detection``)."""

MIN_BOARD_CORNERS = 6
"""Fewest ChArUco corners an image must show to be used for intrinsics."""

MIN_BOARD_IMAGES = 3
"""Fewest usable board images for intrinsics."""

MIN_VIEW_SPREAD_DEG = 10.0
"""Least angle between the board's normals in two of the images used for intrinsics (degrees)."""

MAX_FOCAL_STD = 0.02
"""Largest standard deviation of fx or fy accepted, as a fraction of it."""

MAX_BOARD_SQUARES = 100
"""Most chessboard squares along one side of a ChArUco board."""


# --------------------------------------------------------------------------- intrinsics
def parse_board_size(text: str) -> tuple[int, int]:
    """``"7x5"`` -> (7, 5): squares along x and y, each 2 to :data:`MAX_BOARD_SQUARES`; ValueError
    otherwise."""
    m = re.fullmatch(r"\s*(\d{1,9})\s*[xX]\s*(\d{1,9})\s*", text or "")
    if not m or not all(2 <= int(v) <= MAX_BOARD_SQUARES for v in m.groups()):
        raise ValueError(f"must be SQUARES_XxSQUARES_Y, each from 2 to {MAX_BOARD_SQUARES}, e.g. 7x5, "
                         f"got {excerpt(text)}")
    return int(m.group(1)), int(m.group(2))


def aruco_dictionary(name: str):
    """The predefined ``cv2.aruco`` dictionary called ``name`` (e.g. ``DICT_5X5_100``); ValueError
    naming the choices otherwise."""
    import cv2

    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
    if name not in names:
        raise ValueError(f"unknown ArUco dictionary {name!r} (one of {', '.join(names)})")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def make_charuco_board(squares: tuple[int, int], square_m: float, marker_m: float, dictionary: str = "DICT_5X5_100",
                       *, legacy_pattern: bool = False):
    """A ``cv2.aruco.CharucoBoard`` (squares along x, y; square and marker sides in metres).
    ``legacy_pattern``: the layout of boards made by OpenCV before 4.6 (differs for an even number
    of rows). ValueError for a marker not smaller than the square or a dictionary too small."""
    import cv2

    if not (0 < marker_m < square_m):
        raise ValueError(f"the marker side ({marker_m} m) must be smaller than the square side ({square_m} m)")
    d = aruco_dictionary(dictionary)
    needed = squares[0] * squares[1] // 2
    if needed > d.bytesList.shape[0]:
        raise ValueError(f"a {squares[0]}x{squares[1]} board needs {needed} markers, {dictionary} has "
                         f"{d.bytesList.shape[0]}")
    board = cv2.aruco.CharucoBoard(tuple(int(v) for v in squares), float(square_m), float(marker_m), d)
    board.setLegacyPattern(bool(legacy_pattern))
    return board


@dataclass(frozen=True)
class IntrinsicsResult:
    """Calibrated intrinsics: K (3x3, pixels), OpenCV distortion, image size (pixels), the RMS
    reprojection error (pixels), per image its source and the board corners used (0: skipped), and
    the estimated standard deviations of fx, fy, cx, cy (pixels)."""

    K: np.ndarray
    distortion: tuple
    width: int
    height: int
    rms_px: float
    corners_per_image: tuple
    std_px: tuple = ()  # standard deviations of fx, fy, cx, cy (pixels)


def calibrate_intrinsics(images, board, *, fix_distortion: bool = False, fit_k3: bool = False) -> IntrinsicsResult:
    """Intrinsics from ``images``, an iterable of (source name, uint8 gray or colour array) of
    ``board`` (read one at a time: only the corners are kept).
    InputError when the views are nearly parallel (:data:`MIN_VIEW_SPREAD_DEG`) or the focal
    length is poorly determined (:data:`MAX_FOCAL_STD`).

    Images with fewer than :data:`MIN_BOARD_CORNERS` board corners are skipped; InputError (naming
    the image) for images of different sizes, and when fewer than :data:`MIN_BOARD_IMAGES` remain.
    Distortion: OpenCV's k1, k2, p1, p2 and k3, with k3 held at 0 unless ``fit_k3`` (a wide-angle
    lens; k3 overfits for ordinary lenses); ``fix_distortion``: all coefficients 0.
    """
    import cv2

    from ..perception.detection import to_gray

    detector = cv2.aruco.CharucoDetector(board)
    obj, img, counts, size, first = [], [], [], None, ""
    for source, image in images:
        first = first or source
        gray = to_gray(image)
        h, w = gray.shape
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise InputError(source, "", f"image is {w}x{h} pixels, the first image is {size[0]}x{size[1]}")
        corners, ids, _, _ = detector.detectBoard(gray)
        n = 0 if ids is None else len(ids)
        if n >= MIN_BOARD_CORNERS:
            o, p = board.matchImagePoints(corners, ids)
            obj.append(o.reshape(-1, 3).astype(np.float32))
            img.append(p.reshape(-1, 2).astype(np.float32))
        counts.append((source, n if n >= MIN_BOARD_CORNERS else 0))
    if len(obj) < MIN_BOARD_IMAGES:
        raise InputError(first, "", f"the board ({MIN_BOARD_CORNERS} or more corners) "
                         f"is seen in {len(obj)} of {len(counts)} images; calibration needs at least "
                         f"{MIN_BOARD_IMAGES} (check --board, --dictionary and --legacy-pattern)")
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    if fix_distortion:
        flags = (cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
    rms, K, dist, rvecs, _, std, _, _ = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=flags)
    std = np.ravel(std)[:4]
    if not (math.isfinite(rms) and np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(first, "", "calibration did not converge (try more images from more angles)")
    # Zhang's method needs views of the board tilted differently: parallel views (or copies of
    # one image) leave the focal length and principal point undetermined.
    normals = np.array([cv2.Rodrigues(r)[0][:, 2] for r in rvecs])
    spread = math.degrees(math.acos(float(np.clip(np.min(normals @ normals.T), -1.0, 1.0))))
    if spread < MIN_VIEW_SPREAD_DEG:
        raise InputError(first, "", f"the board is tilted the same way in every image (views at most "
                         f"{spread:.1f} deg apart, need {MIN_VIEW_SPREAD_DEG:g}): take images with the board "
                         f"tilted in different directions")
    if not np.all(np.isfinite(std)) or max(std[0] / K[0, 0], std[1] / K[1, 1]) > MAX_FOCAL_STD:
        raise InputError(first, "", f"the focal length is poorly determined (fx {K[0, 0]:.1f} +- {std[0]:.1f} px): "
                         f"take more images, the board tilted in different directions and near the image corners")
    return IntrinsicsResult(K=K, distortion=tuple(float(v) for v in np.ravel(dist)), width=size[0], height=size[1],
                            rms_px=float(rms), corners_per_image=tuple(counts),
                            std_px=tuple(float(v) for v in std))


# --------------------------------------------------------------------------- pose from tags
@dataclass(frozen=True)
class TagMap:
    """Tags at known places: family, marker side (metres), and id -> X_WT (4x4)."""

    family: str
    tag_size_m: float
    poses: dict

    def corners_world(self, tag_id: int) -> np.ndarray:
        """(4, 3) world corners of tag ``tag_id`` in ArUco order (the marker image's top-left,
        top-right, bottom-right, bottom-left)."""
        a = 0.5 * self.tag_size_m
        c_T = np.array([[-a, a, 0.0], [a, a, 0.0], [a, -a, 0.0], [-a, -a, 0.0]])
        X = self.poses[tag_id]
        return c_T @ X[:3, :3].T + X[:3, 3]


def _pose(source: str, key: str, data) -> np.ndarray:
    if not isinstance(data, dict):
        raise InputError(source, key, f"must be a mapping with translation_m and rotation_rpy_deg, got {excerpt(data)}")
    for k in data:
        if k not in ("translation_m", "rotation_rpy_deg", "rotation_matrix"):
            raise InputError(source, f"{key}.{k}", "unknown field (expected translation_m, rotation_rpy_deg "
                                                   "or rotation_matrix)")
    if "translation_m" not in data:
        raise InputError(source, f"{key}.translation_m", "missing")
    p = _numbers(source, f"{key}.translation_m", data["translation_m"], 3)
    if ("rotation_rpy_deg" in data) == ("rotation_matrix" in data):
        raise InputError(source, key, "give exactly one of rotation_rpy_deg and rotation_matrix")
    if "rotation_rpy_deg" in data:
        R = rpy_to_matrix(np.radians(_numbers(source, f"{key}.rotation_rpy_deg", data["rotation_rpy_deg"], 3)))
    else:
        rows = data["rotation_matrix"]
        if not isinstance(rows, (list, tuple)) or len(rows) != 3:
            raise InputError(source, f"{key}.rotation_matrix", f"must be 3 rows of 3 numbers, got {excerpt(rows)}")
        R = np.array([_numbers(source, f"{key}.rotation_matrix[{i}]", r, 3) for i, r in enumerate(rows)])
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError(source, f"{key}.rotation_matrix", "must be a rotation (orthonormal, determinant +1)")
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def parse_tag_map(data, source: str = "<tags>") -> TagMap:
    """A :class:`TagMap` from tag-file data (see the module docstring); InputError naming the key."""
    if not isinstance(data, dict):
        raise InputError(source, "", f"must be a mapping with family, tag_size_m and tags, got {type(data).__name__}")
    for key in data:
        if key not in ("family", "tag_size_m", "tags"):
            raise InputError(source, key if isinstance(key, str) and len(key) <= 60 else excerpt(key),
                             "unknown field (expected family, tag_size_m, tags)")
    for key in ("tag_size_m", "tags"):
        if key not in data:
            raise InputError(source, key, "missing")
    family = data.get("family", "tag36h11")
    if family not in TAG_FAMILIES:
        raise InputError(source, "family", f"must be one of {', '.join(TAG_FAMILIES)}, got {excerpt(family)}")
    size = _number(source, "tag_size_m", data["tag_size_m"], positive=True)
    tags = data["tags"]
    if not isinstance(tags, dict) or not tags:
        raise InputError(source, "tags", f"must be a non-empty mapping of tag id -> pose, got {excerpt(tags)}")
    poses = {}
    for tag_id, pose in tags.items():
        if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id < 587:
            raise InputError(source, f"tags.{excerpt(tag_id)}", "tag id must be an integer 0..586 (tag36h11)")
        poses[tag_id] = _pose(source, f"tags.{tag_id}", pose)
    return TagMap(family=family, tag_size_m=size, poses=poses)


def load_tag_file(path) -> TagMap:
    """Read a tag file (YAML, see the module docstring); InputError on any fault."""
    return parse_tag_map(read_yaml(path, what="tag file"), str(path))


@dataclass(frozen=True)
class PoseResult:
    """The camera's world pose X_WC (4x4, metres), RMS reprojection error (pixels), the tag ids
    used, those in the tag file not seen, and those seen but not in the tag file."""

    X_WC: np.ndarray
    rms_px: float
    used: tuple
    not_seen: tuple
    unknown: tuple


def calibrate_pose(image, camera: CameraModel, tags: TagMap, *, source: str = "<image>", detector=None) -> PoseResult:
    """X_WC of ``camera`` (its intrinsics and distortion) from the tags of ``tags`` seen in
    ``image`` (uint8 gray or colour): all their corners at once by ``cv2.solvePnP`` (SQPnP, then
    Levenberg-Marquardt refinement). InputError naming ``source`` when no known tag is seen or the
    image size differs from the camera's."""
    import cv2

    from ..perception.detection import detect_tags, make_detector

    img = np.asarray(image)
    h, w = img.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise InputError(source, "", f"image is {w}x{h} pixels, the camera file says {camera.width}x{camera.height}")
    detections = detect_tags(img, detector if detector is not None else make_detector("subpix"))
    ids = [d.tag_id for d in detections]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputError(source, "", f"tag id {dup[0]} is seen twice in the image (each tag must be unique)")
    used = [d for d in detections if d.tag_id in tags.poses]
    if not used:
        seen = ", ".join(str(i) for i in sorted(ids)) or "none"
        raise InputError(source, "", f"none of the tag file's tags is seen (tags seen: {seen})")
    obj = np.concatenate([tags.corners_world(d.tag_id) for d in used]).astype(np.float64)
    px = np.concatenate([d.corners_px for d in used]).astype(np.float64)
    dist = np.asarray(camera.distortion, dtype=np.float64) if camera.distortion else np.zeros(5)
    ok, rvec, tvec = cv2.solvePnP(obj, px, camera.K, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise InputError(source, "", "no camera pose fits the tags' corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, px, camera.K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - px) ** 2, axis=1))))
    R_CW, _ = cv2.Rodrigues(rvec)
    X_WC = np.eye(4)
    X_WC[:3, :3] = R_CW.T
    X_WC[:3, 3] = -R_CW.T @ tvec.ravel()
    if not (np.all(np.isfinite(X_WC)) and math.isfinite(rms)):
        raise InputError(source, "", "no camera pose fits the tags' corners (check the camera file's distortion)")
    return PoseResult(X_WC=X_WC, rms_px=rms, used=tuple(sorted(d.tag_id for d in used)),
                      not_seen=tuple(sorted(set(tags.poses) - set(ids))),
                      unknown=tuple(sorted(set(ids) - set(tags.poses))))
