"""``AddPoseEstimator``: put the scenario's pose estimator into a station diagram."""

from __future__ import annotations

import dataclasses
from typing import Sequence

from ..scenario import ESTIMATORS
from .camera_model import CameraModel, camera_model_from_config
from .estimator import DEFAULT_PERIOD_S, TIPPED_TILT_DEG, AprilTagPoseEstimator, GroundTruthPoseEstimator


def AddPoseEstimator(builder, *, scenario, block_ids: Sequence[int], block_size_m, block_poses_port=None,
                     block_tilts_port=None, cameras: Sequence = (), period_s: float = DEFAULT_PERIOD_S,
                     name: str = "pose_estimator"):
    """Add the estimator named by ``scenario.estimator`` (one of
    :data:`rearrange_drake.robot.scenario.ESTIMATORS`; ``scenario`` may also be that name) to
    ``builder``; returns its ``estimated_poses`` OutputPort.

    ``"ground_truth"``: a ``GroundTruthPoseEstimator`` fed by ``block_poses_port`` (3n vector)
    and, if given, ``block_tilts_port`` (n, deg): then a block tipped past
    :data:`~.estimator.TIPPED_TILT_DEG` is not seen, as with cameras.
    ``"apriltag"``: an ``AprilTagPoseEstimator`` over ``cameras``, a list of
    ``(name, CameraConfig or CameraModel, rgb OutputPort)``; a CameraConfig's model comes from the
    config (world-fixed cameras, rendered by Drake), a CameraModel (a real camera's file, e.g. from
    ``rearrange_drake.robot.hardware.cameras.AddHardwareCameras``) is used as it is, renamed to
    ``name``; bottom tags for cameras looking up, top tags otherwise. ``block_size_m``: the
    cube side or (x, y, z). The system is named ``name``.
    """
    kind = getattr(scenario, "estimator", scenario)
    if kind == "ground_truth":
        if block_poses_port is None:
            raise ValueError("estimator 'ground_truth' needs block_poses_port")
        tilts = block_tilts_port is not None
        system = builder.AddNamedSystem(name, GroundTruthPoseEstimator(
            block_ids, max_tilt_deg=TIPPED_TILT_DEG if tilts else None, period_s=period_s))
        builder.Connect(block_poses_port, system.GetInputPort("block_poses"))
        if tilts:
            builder.Connect(block_tilts_port, system.GetInputPort("block_tilts"))
        return system.GetOutputPort("estimated_poses")
    if kind == "apriltag":
        if not cameras:
            raise ValueError("estimator 'apriltag' needs at least one camera (scenario.cameras is empty)")
        models = [dataclasses.replace(config, name=cam_name) if isinstance(config, CameraModel)
                  else camera_model_from_config(config, cam_name) for cam_name, config, _ in cameras]
        system = builder.AddNamedSystem(name, AprilTagPoseEstimator(models, block_ids, block_size_m,
                                                                    period_s=period_s))
        for (cam_name, _, port) in cameras:
            builder.Connect(port, system.get_image_input_port(cam_name))
        return system.GetOutputPort("estimated_poses")
    raise ValueError(f"scenario.estimator must be one of {', '.join(ESTIMATORS)}, got {kind!r}")
