"""Default camera configurations: a camera under the (transparent) table looking up at the blocks'
bottom tags (the paper's setup: the arm never hides a tag), and an overhead camera as an option.

Both are ``pydrake.systems.sensors.CameraConfig`` (for ``Scenario.cameras``), placed on the world's
z axis, image right = world +x. Their distance is chosen so that the workspace plus a margin fits
the vertical field of view and, given the aspect ratio, the horizontal one.
"""

from __future__ import annotations

import math

UNDER_TABLE_NAME = "under_table"
OVERHEAD_NAME = "overhead"
DEFAULT_WIDTH_PX = 640
DEFAULT_HEIGHT_PX = 480
DEFAULT_FOV_Y_DEG = 40.0
DEFAULT_WORKSPACE_M = (0.42, 0.31)  # sorting-32 and word-icra (420 x 310 mm)
DEFAULT_MARGIN_M = 0.02  # beyond each workspace edge (half a block and more)


def camera_distance_m(workspace_size_m=DEFAULT_WORKSPACE_M, *, margin_m: float = DEFAULT_MARGIN_M,
                      fov_y_deg: float = DEFAULT_FOV_Y_DEG, width: int = DEFAULT_WIDTH_PX,
                      height: int = DEFAULT_HEIGHT_PX) -> float:
    """Distance from the tag plane at which a centred camera sees the whole workspace plus margin."""
    wx, wy = (float(v) + 2 * margin_m for v in workspace_size_m)
    t = math.tan(math.radians(fov_y_deg) / 2)
    return max(wy / 2 / t, wx / 2 / (t * width / height))


def _config(name, width, height, fov_y_deg, X_PB, fps):
    from pydrake.common.schema import Transform
    from pydrake.systems.sensors import CameraConfig

    cfg = CameraConfig()
    cfg.name = name
    cfg.width, cfg.height = int(width), int(height)
    cfg.focal = CameraConfig.FovDegrees(y=float(fov_y_deg))
    cfg.X_PB = Transform(X_PB)
    cfg.fps = float(fps)
    cfg.rgb = True
    cfg.depth = False
    cfg.renderer_name = "perception_vtk"
    cfg.renderer_class = "RenderEngineVtk"
    cfg.background.set(0.3, 0.3, 0.3, 1.0)
    return cfg


def under_table_camera(workspace_size_m=DEFAULT_WORKSPACE_M, *, name: str = UNDER_TABLE_NAME,
                       width: int = DEFAULT_WIDTH_PX, height: int = DEFAULT_HEIGHT_PX,
                       fov_y_deg: float = DEFAULT_FOV_Y_DEG, margin_m: float = DEFAULT_MARGIN_M,
                       distance_m: float | None = None, fps: float = 10.0):
    """CameraConfig of a camera below the table top (z = 0) looking straight up (+z), image right =
    world +x, image down = world +y; it reads the blocks' bottom tags. Default: 640 x 480, 40 deg
    vertical field of view, 0.50 m below the table for the 0.42 x 0.31 m workspace."""
    from pydrake.math import RigidTransform

    d = distance_m if distance_m is not None else camera_distance_m(
        workspace_size_m, margin_m=margin_m, fov_y_deg=fov_y_deg, width=width, height=height)
    return _config(name, width, height, fov_y_deg, RigidTransform([0.0, 0.0, -round(d, 3)]), fps)


def overhead_camera(workspace_size_m=DEFAULT_WORKSPACE_M, *, name: str = OVERHEAD_NAME,
                    block_height_m: float = 0.0254, width: int = DEFAULT_WIDTH_PX, height: int = DEFAULT_HEIGHT_PX,
                    fov_y_deg: float = DEFAULT_FOV_Y_DEG, margin_m: float = DEFAULT_MARGIN_M,
                    distance_m: float | None = None, fps: float = 10.0):
    """CameraConfig of a camera above the table looking straight down (-z), image right = world +x,
    image up = world +y; it reads the blocks' top tags (distance measured from the top faces). The
    arm may hide tags from it."""
    from pydrake.math import RigidTransform, RollPitchYaw

    d = distance_m if distance_m is not None else camera_distance_m(
        workspace_size_m, margin_m=margin_m, fov_y_deg=fov_y_deg, width=width, height=height)
    return _config(name, width, height, fov_y_deg,
                   RigidTransform(RollPitchYaw(math.pi, 0.0, 0.0), [0.0, 0.0, round(d + block_height_m, 3)]), fps)
