"""Block pose estimation for the Drake layer: AprilTag (tag36h11) detection in camera images, planar
poses from corner rays intersected with the known tag plane, fusion across cameras; and a
ground-truth estimator.

Drake-free modules: ``estimates``, ``camera_model``, ``detection``, ``plane_pose``, ``fusion``,
``synthetic``. Drake modules: ``estimator`` (the LeafSystems), ``wiring`` (``AddPoseEstimator``),
``cameras`` (default camera configs). ``AddPoseEstimator``, ``AprilTagPoseEstimator`` and
``GroundTruthPoseEstimator`` are importable from this package (loaded on first use).
"""

from .estimates import REJECTION_REASONS, EstimatedPoses

_LAZY = {"AddPoseEstimator": "wiring", "AprilTagPoseEstimator": "estimator", "GroundTruthPoseEstimator": "estimator"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["EstimatedPoses", "REJECTION_REASONS", *_LAZY]
