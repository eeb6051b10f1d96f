"""The scenario's ``hardware`` section: the real cameras and the safety limits of
``rearrange run --hardware`` (SI units; every field optional).

Example::

    hardware:
      cameras:                         # none: the scenario's cameras, images over LCM
        under_table: {file: cameras/under_table.yaml, source: video, video: "0"}
      status_timeout_s: 3.0

Each camera's intrinsics, distortion and world pose come from its camera file (relative to the
scenario file); ``source`` ``lcm`` reads ``lcmt_image_array`` on ``channel`` (default Drake's
``DRAKE_RGBD_CAMERA_IMAGES_<name>``) on the bus ``lcm_bus`` of ``lcm_buses``; ``video`` reads
OpenCV ``VideoCapture`` of ``video`` (a device index, URL, video file or image pattern). With no
``cameras`` the scenario's own ``cameras`` (Drake CameraConfigs) are used, their images read over
LCM as the hardware simulator (``rearrange hardware-sim``) publishes them.
"""

# No ``from __future__ import annotations``: Drake's yaml_load_typed reads field types at run time.
import dataclasses as dc
import math

CAMERA_SOURCES = ("lcm", "video")


@dc.dataclass
class HardwareCamera:
    """One real camera: its camera file and where its images come from (see the module docstring)."""

    file: str = ""
    source: str = "lcm"
    channel: str = ""
    lcm_bus: str = "default"
    video: str = ""


@dc.dataclass
class HardwareConfig:
    """Cameras and safety settings of the closed loop on hardware.

    - ``cameras``: name -> :class:`HardwareCamera` (empty: the scenario's ``cameras`` over LCM).
    - ``status_timeout_s``: wall seconds to wait for the first ``IIWA_STATUS`` before refusing
      to start, and the longest loss of ``IIWA_STATUS`` during a run before it stops.
    - ``status_stale_s``: wall seconds without a new ``IIWA_STATUS`` after which the arm holds.
    - ``estimate_stale_s``: seconds without any block seen after which the arm holds.
    - ``image_max_age_s``: an image stream whose messages stop for this long gives no image
      (so the estimate goes stale instead of re-reading the last frame).
    - ``max_joint_speed_fraction``: the most a command may move a joint per control period, as a
      fraction of the iiwa's joint velocity limits.
    - ``joint_limit_margin_rad``: commands stay this far inside the joint position limits.
    - ``workspace_margin_m``: the pusher tip stays within the table's x-y rectangle grown by this
      much; ``workspace_min_z_m`` / ``workspace_max_z_m``: its height range over the table top.
    - ``max_delay_s``: the most the commands may fall behind the controller after holds.
    - ``hold_on_exit_s``: after an interruption or a stop, the hold command is sent this long.
    """

    cameras: dict[str, HardwareCamera] = dc.field(default_factory=dict)
    status_timeout_s: float = 3.0
    status_stale_s: float = 0.1
    estimate_stale_s: float = 1.0
    image_max_age_s: float = 0.5
    max_joint_speed_fraction: float = 1.0
    joint_limit_margin_rad: float = 0.0
    workspace_margin_m: float = 0.1
    workspace_min_z_m: float = -0.002
    workspace_max_z_m: float = 0.6
    max_delay_s: float = 30.0
    hold_on_exit_s: float = 0.5


HARDWARE_CONTROLLER_DEFAULTS = {"descent_speed_m_per_s": 0.1, "landing_threshold_m": 0.008}
"""PushController settings on hardware, over the simulated ones (overridable with
``MakeRearrangementDiagram(controller=)``). The controller detects a landing on a block by the
measured fence height lagging its command; over LCM the measurement arrives 10-30 ms late (and
the loop's simulator may lag real time by up to ``RealTimePacer.max_lag_s`` before it gives the
lag up), and at the simulated 0.4 m/s descent and 5 mm threshold the arm's resulting tracking
lag reads as a landing. A 0.1 m/s descent (32 mm in 0.3 s) and an 8 mm threshold (a block is
25 mm tall) tolerate 80 ms. The CommandGuard also removes the LCM round trip from the
measurement (``position_measured_compensated``)."""


def hardware_errors(config: HardwareConfig) -> list:
    """(key under ``hardware``, message) for each invalid value of ``config`` (empty when valid)."""
    out = []

    def check(name, *, nonneg=False, upper=None):
        v = getattr(config, name)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (
            v >= 0 if nonneg else v > 0) and (upper is None or v <= upper)
        if not ok:
            bound = f" and <= {upper}" if upper is not None else ""
            out.append((name, f"must be {'>= 0' if nonneg else '> 0'}{bound}, got {v!r}"))

    for name in ("status_timeout_s", "status_stale_s", "estimate_stale_s", "image_max_age_s", "max_delay_s"):
        check(name)
    check("max_joint_speed_fraction", upper=1.0)
    for name in ("joint_limit_margin_rad", "workspace_margin_m", "hold_on_exit_s"):
        check(name, nonneg=True)
    for name in ("workspace_min_z_m", "workspace_max_z_m"):
        v = getattr(config, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            out.append((name, f"must be a finite number, got {v!r}"))
    if not out and config.workspace_max_z_m <= config.workspace_min_z_m:
        out.append(("workspace_max_z_m", f"must be above workspace_min_z_m ({config.workspace_min_z_m})"))
    for cam_name, cam in config.cameras.items():
        if not cam_name or any(c in cam_name for c in "./ "):
            out.append((f"cameras.{cam_name}", "camera names must be non-empty without '.', '/' or spaces"))
        if not cam.file:
            out.append((f"cameras.{cam_name}.file", "missing: the camera file (intrinsics, distortion, pose)"))
        if cam.source not in CAMERA_SOURCES:
            out.append((f"cameras.{cam_name}.source", f"must be one of {', '.join(CAMERA_SOURCES)}, "
                                                      f"got {cam.source!r}"))
        elif cam.source == "video" and not cam.video:
            out.append((f"cameras.{cam_name}.video", "missing: a device index, URL, video file or image pattern"))
    return out


__all__ = ["CAMERA_SOURCES", "HARDWARE_CONTROLLER_DEFAULTS", "HardwareCamera", "HardwareConfig",
           "hardware_errors"]
