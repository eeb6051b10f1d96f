"""Pinhole camera models (intrinsics and world pose) from a Drake ``CameraConfig`` or a camera file.

The camera frame C is OpenCV's and Drake's: x right, y down, z forward (the optical axis).

A camera file (YAML, for hardware users; see ``models/cameras/under_table.yaml``)::

    name: under_table
    width: 640                  # pixels
    height: 480
    intrinsics: {fx: 579.4, fy: 579.4, cx: 319.5, cy: 239.5}   # pixels
    distortion: [0, 0, 0, 0, 0] # optional, OpenCV order k1 k2 p1 p2 [k3 ...]
    fps: 30                     # optional, frames per second (hardware image sources)
    pose:                       # X_WC, the camera frame in the world frame
      translation_m: [0.0, 0.0, -0.5]
      rotation_rpy_deg: [0, 0, 0]     # Drake RollPitchYaw (R = Rz(yaw) Ry(pitch) Rx(roll)),
                                      # or rotation_matrix: [[..], [..], [..]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ...core.errors import InputError
from ...core.files import read_yaml, write_text_atomic
from ...core.yaml_nodes import excerpt


def rpy_to_matrix(rpy_rad) -> np.ndarray:
    """Drake's RollPitchYaw rotation matrix: Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class CameraModel:
    """A calibrated pinhole camera: intrinsics in pixels, optional OpenCV distortion, and X_WC
    (4x4 homogeneous pose of the camera frame in the world frame, metres); ``fps`` (frames per
    second, optional) is the rate a hardware image source reads frames at."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    X_WC: np.ndarray
    distortion: tuple = field(default=())
    fps: float | None = None

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R_WC(self) -> np.ndarray:
        return self.X_WC[:3, :3]

    @property
    def p_WC(self) -> np.ndarray:
        return self.X_WC[:3, 3]

    @property
    def looks_up(self) -> bool:
        """True if the optical axis points up (+z world): the camera sees the blocks' bottom faces."""
        return float(self.R_WC[2, 2]) > 0.0

    def normalized(self, pixels) -> np.ndarray:
        """(m, 2) pixel coordinates -> (m, 2) undistorted normalized image coordinates (x/z, y/z)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.distortion and any(self.distortion):
            import cv2

            out = cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, np.asarray(self.distortion, dtype=np.float64))
            return out.reshape(-1, 2)
        return np.column_stack(((px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy))

    def rays_world(self, pixels) -> np.ndarray:
        """(m, 3) world-frame ray directions (not unit) through the given pixels; rays start at p_WC."""
        n = self.normalized(pixels)
        d_C = np.column_stack((n, np.ones(len(n))))
        return d_C @ self.R_WC.T

    def project(self, p_W) -> np.ndarray:
        """(m, 3) world points -> (m, 2) pixels (no distortion applied); NaN behind the camera."""
        p = np.asarray(p_W, dtype=np.float64).reshape(-1, 3)
        p_C = (p - self.p_WC) @ self.R_WC
        z = p_C[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(z > 0, self.fx * p_C[:, 0] / z + self.cx, np.nan)
            v = np.where(z > 0, self.fy * p_C[:, 1] / z + self.cy, np.nan)
        return np.column_stack((u, v))

    def to_dict(self) -> dict:
        """The camera-file form of this model (see the module docstring)."""
        R = self.R_WC
        # Drake RollPitchYaw from a rotation matrix.
        pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
        rpy = [math.degrees(a) for a in (roll, pitch, yaw)]
        if not np.allclose(rpy_to_matrix(np.radians(rpy)), R, atol=1e-9):
            rot = {"rotation_matrix": [[float(v) for v in row] for row in R]}
        else:
            rot = {"rotation_rpy_deg": [round(a, 9) + 0.0 for a in rpy]}
        out = {"name": self.name, "width": int(self.width), "height": int(self.height),
               "intrinsics": {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy)},
               "pose": {"translation_m": [float(v) for v in self.p_WC], **rot}}
        if self.distortion:
            out["distortion"] = [float(v) for v in self.distortion]
        if self.fps is not None:
            out["fps"] = float(self.fps)
        return out


DRAKE_RENDER_SHIFT_PX = -0.5
"""Where Drake 1.51's RenderEngineVtk puts the principal point, relative to ``CameraConfig``'s
(cx, cy), in OpenCV's convention (integer pixel coordinates = pixel centres): half a pixel up and
left. Measured here: tags rendered at 640x480 and 1280x960, under-table and overhead, sat
-0.50 px off in both image axes (see also RobotLocomotion/drake PR #10190, "camera_info: Fix a
half pixel misalignment")."""


def camera_model_from_config(config, name: str | None = None, *, rendered_by_drake: bool = True) -> CameraModel:
    """A ``CameraModel`` from a ``pydrake.systems.sensors.CameraConfig`` (colour camera).

    The camera must be fixed in the world: ``X_PB.base_frame`` empty or ``"world"``;
    X_WC = X_PB * X_BC. Raises ValueError otherwise or for a random pose. With
    ``rendered_by_drake`` (images come from Drake's VTK renderer) the principal point is shifted by
    ``DRAKE_RENDER_SHIFT_PX``; pass False for a real camera described by a CameraConfig.
    """
    cam_name = name or config.name
    for what, schema in (("X_PB", config.X_PB), ("X_BC", config.X_BC)):
        if not schema.IsDeterministic():
            raise ValueError(f"camera {cam_name!r}: {what} must be deterministic for pose estimation")
    base = config.X_PB.base_frame
    if base not in (None, "", "world", "WorldBody"):
        raise ValueError(f"camera {cam_name!r}: X_PB.base_frame {base!r}: the pose estimator needs a camera "
                         f"fixed in the world (base_frame empty or 'world')")
    X = config.X_PB.GetDeterministicValue().multiply(config.X_BC.GetDeterministicValue())
    cx, cy = config.principal_point()
    if rendered_by_drake:
        cx, cy = cx + DRAKE_RENDER_SHIFT_PX, cy + DRAKE_RENDER_SHIFT_PX
    return CameraModel(name=cam_name, width=int(config.width), height=int(config.height), fx=float(config.focal_x()),
                       fy=float(config.focal_y()), cx=float(cx), cy=float(cy), X_WC=np.array(X.GetAsMatrix4()))


def _number(source, key, value, *, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(source, key, f"must be a number, got {excerpt(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(source, key, f"must be finite, got {excerpt(value)}")
    if positive and v <= 0:
        raise InputError(source, key, f"must be > 0, got {excerpt(value)}")
    return v


def _numbers(source, key, value, n=None) -> list[float]:
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
        want = f"a list of {n} numbers" if n is not None else "a list of numbers"
        raise InputError(source, key, f"must be {want}, got {excerpt(value)}")
    return [_number(source, f"{key}[{i}]", v) for i, v in enumerate(value)]


def parse_camera_dict(data, source: str = "<camera>") -> CameraModel:
    """A ``CameraModel`` from camera-file data; raises ``InputError`` naming the field at fault."""
    if not isinstance(data, dict):
        raise InputError(source, "", "must be a mapping with width, height, intrinsics and pose, "
                                     f"got {type(data).__name__}")
    known = {"name", "width", "height", "intrinsics", "distortion", "pose", "fps"}
    for key in data:
        if key not in known:
            raise InputError(source, key if isinstance(key, str) and len(key) <= 60 else excerpt(key),
                             f"unknown field (expected one of {', '.join(sorted(known))})")
    for key in ("width", "height", "intrinsics", "pose"):
        if key not in data:
            raise InputError(source, key, "missing")
    size = {}
    for key in ("width", "height"):
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise InputError(source, key, f"must be a positive integer (pixels), got {excerpt(v)}")
        size[key] = v
    intr = data["intrinsics"]
    if not isinstance(intr, dict):
        raise InputError(source, "intrinsics", f"must be a mapping with fx, fy, cx, cy, got {excerpt(intr)}")
    vals = {}
    for key in ("fx", "fy", "cx", "cy"):
        if key not in intr:
            raise InputError(source, f"intrinsics.{key}", "missing")
        vals[key] = _number(source, f"intrinsics.{key}", intr[key], positive=key in ("fx", "fy"))
    for key in intr:
        if key not in vals:
            raise InputError(source, f"intrinsics.{key}", "unknown field (expected fx, fy, cx, cy)")
    dist = ()
    if data.get("distortion") is not None:
        d = _numbers(source, "distortion", data["distortion"])
        if len(d) not in (4, 5, 8, 12, 14):
            raise InputError(source, "distortion", f"must have 4, 5, 8, 12 or 14 OpenCV coefficients, got {len(d)}")
        dist = tuple(d)
    fps = None if data.get("fps") is None else _number(source, "fps", data["fps"], positive=True)
    pose = data["pose"]
    if not isinstance(pose, dict):
        raise InputError(source, "pose", f"must be a mapping with translation_m and rotation_rpy_deg, got {excerpt(pose)}")
    for key in pose:
        if key not in ("translation_m", "rotation_rpy_deg", "rotation_matrix"):
            raise InputError(source, f"pose.{key}", "unknown field (expected translation_m, rotation_rpy_deg "
                                                     "or rotation_matrix)")
    if "translation_m" not in pose:
        raise InputError(source, "pose.translation_m", "missing")
    p = _numbers(source, "pose.translation_m", pose["translation_m"], 3)
    if ("rotation_rpy_deg" in pose) == ("rotation_matrix" in pose):
        raise InputError(source, "pose", "give exactly one of rotation_rpy_deg and rotation_matrix")
    if "rotation_rpy_deg" in pose:
        R = rpy_to_matrix(np.radians(_numbers(source, "pose.rotation_rpy_deg", pose["rotation_rpy_deg"], 3)))
    else:
        rows = pose["rotation_matrix"]
        if not isinstance(rows, (list, tuple)) or len(rows) != 3:
            raise InputError(source, "pose.rotation_matrix", f"must be 3 rows of 3 numbers, got {excerpt(rows)}")
        R = np.array([_numbers(source, f"pose.rotation_matrix[{i}]", r, 3) for i, r in enumerate(rows)])
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError(source, "pose.rotation_matrix", "must be a rotation (orthonormal, determinant +1)")
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    name = data.get("name", Path(source).stem if source and not source.startswith("<") else "camera")
    if not isinstance(name, str) or not name:
        raise InputError(source, "name", f"must be a non-empty string, got {excerpt(name)}")
    return CameraModel(name=name, width=size["width"], height=size["height"], X_WC=X, distortion=dist, fps=fps, **vals)


def load_camera_file(path) -> CameraModel:
    """Read a camera file (YAML, see the module docstring); ``InputError`` on any fault."""
    return parse_camera_dict(read_yaml(path, what="camera file"), str(path))


def camera_file_text(model: CameraModel, *, header: str = "") -> str:
    """The camera file (YAML text) of ``model``, each line of ``header`` as a comment on top."""
    text = yaml.safe_dump(model.to_dict(), sort_keys=False, default_flow_style=None)
    return "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text


def write_camera_file(model: CameraModel, path, *, header: str = "") -> None:
    """Write ``model`` as a camera file (YAML), atomically."""
    write_text_atomic(camera_file_text(model, header=header), path)
