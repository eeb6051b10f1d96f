"""One frame of tag-based block pose estimation over several cameras, and the tracker that keeps
each block's last estimate. Pure Python/OpenCV (no Drake): the LeafSystem and the
``rearrange estimate`` command share it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np

from .camera_model import CameraModel
from .detection import detect_tags, make_detector
from .estimates import REJECTION_REASONS, EstimatedPoses, wrap_angle
from .plane_pose import FACES, PlanarTagPose, planar_tag_poses

TAG_FRACTION_DEFAULT = 0.8
"""Marker side / block face side, used when ``rearrange_drake.robot.tags`` is not importable."""


def tag_fraction() -> float:
    """The marker's black-square side as a fraction of the face side (``tags.TAG_FRACTION``)."""
    try:
        from ..tags import TAG_FRACTION  # written by the station helper
    except ImportError:
        return TAG_FRACTION_DEFAULT
    return float(TAG_FRACTION)


@dataclass(frozen=True)
class CameraView:
    """A camera read by the estimator and the tag plane it sees: ``face`` "bottom" (a camera under
    the table, plane z = 0) or "top" (an overhead camera, plane z = block height)."""

    camera: CameraModel
    face: str
    plane_z_m: float

    def __post_init__(self):
        if self.face not in FACES:
            raise ValueError(f"camera {self.camera.name!r}: face must be one of {FACES}, got {self.face!r}")


def default_view(camera: CameraModel, block_height_m: float, *, table_z_m: float = 0.0) -> CameraView:
    """Bottom faces (plane at the table top) for a camera looking up, top faces otherwise."""
    if camera.looks_up:
        return CameraView(camera, "bottom", table_z_m)
    return CameraView(camera, "top", table_z_m + block_height_m)


@dataclass
class Observation:
    """One detection in one camera and what became of it (``status`` "used" or a rejection reason)."""

    camera: str
    tag_id: int
    corners_px: np.ndarray
    pose: PlanarTagPose | None
    status: str


@dataclass
class FrameEstimate:
    """Result of one frame: fused poses by block id (x_m, y_m, yaw_rad), rejection counts by reason,
    and every observation (for diagnostics)."""

    poses: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=lambda: {r: 0 for r in REJECTION_REASONS})
    observations: list = field(default_factory=list)


def _circular_mean(angles) -> float:
    a = np.asarray(angles)
    return float(math.atan2(np.mean(np.sin(a)), np.mean(np.cos(a))))


def estimate_frame(images: Mapping[str, np.ndarray], views: Mapping[str, CameraView], *, tag_side_m: float,
                   block_ids: Iterable[int] | None = None, detector=None, side_tolerance: float = 0.15,
                   fusion_tolerance_m: float = 0.005, fusion_tolerance_rad: float = math.radians(5.0)
                   ) -> FrameEstimate:
    """Detect tags in each camera's image, fit planar poses on the known tag plane and fuse
    across cameras.

    Rejected (counted, never used): ids not in ``block_ids`` (when given) ``unknown_id``; corners
    that are not a square of side ``tag_side_m`` within ``side_tolerance`` on the plane
    ``implausible``; an id with more than one plausible square in one image ``duplicate`` (every
    copy; an implausible copy, such as a side tag seen obliquely, does not count); cameras whose
    estimates of one block differ by more than the fusion tolerances ``inconsistent`` (all of them).
    Images missing from ``images`` (or None) are skipped. An image in which some of
    ``block_ids`` are not found gets a second detection pass for those
    (:func:`~rearrange_drake.robot.perception.detection.detect_tags`).
    """
    detector = detector if detector is not None else make_detector()
    known = None if block_ids is None else {int(i) for i in block_ids}
    out = FrameEstimate()
    per_id: dict[int, list[Observation]] = {}
    for name, view in views.items():
        image = images.get(name)
        if image is None:
            continue
        fit = []
        for d in detect_tags(image, detector, expected_ids=known):
            obs = Observation(name, d.tag_id, d.corners_px, None, "used")
            out.observations.append(obs)
            if known is not None and d.tag_id not in known:
                obs.status = "unknown_id"
            else:
                fit.append(obs)
        poses = planar_tag_poses(view.camera, [o.corners_px for o in fit], plane_z_m=view.plane_z_m,
                                 face=view.face, tag_side_m=tag_side_m)
        plausible: dict[int, list[Observation]] = {}
        for obs, pose in zip(fit, poses):
            obs.pose = pose
            if pose is None or not pose.plausible(tag_side_m, side_tolerance=side_tolerance):
                obs.status = "implausible"  # e.g. a cube's side tag, seen edge-on next to its face-down tag
            else:
                plausible.setdefault(obs.tag_id, []).append(obs)
        for tag_id, group in plausible.items():
            if len(group) > 1:
                for obs in group:
                    obs.status = "duplicate"
            else:
                per_id.setdefault(tag_id, []).append(group[0])
        for obs in out.observations:
            if obs.camera == name and obs.status != "used":
                out.rejected[obs.status] += 1
    for tag_id, group in per_id.items():
        if len(group) == 1:
            p = group[0].pose
            out.poses[tag_id] = (p.x_m, p.y_m, float(wrap_angle(p.yaw_rad)))
            continue
        xy = np.array([[o.pose.x_m, o.pose.y_m] for o in group])
        yaw = np.array([o.pose.yaw_rad for o in group])
        mean_yaw = _circular_mean(yaw)
        spread_m = float(np.max(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))
        spread_rad = float(np.max(np.abs(wrap_angle(yaw - mean_yaw))))
        if spread_m > fusion_tolerance_m or spread_rad > fusion_tolerance_rad:
            for o in group:
                o.status = "inconsistent"
            out.rejected["inconsistent"] += len(group)
            continue
        out.poses[tag_id] = (float(xy[:, 0].mean()), float(xy[:, 1].mean()), float(wrap_angle(_circular_mean(yaw))))
    return out


def fold_frame(previous: EstimatedPoses, time_s: float, frame: FrameEstimate) -> EstimatedPoses:
    """The estimate after one more frame: blocks seen in ``frame`` take the new pose and
    ``last_seen_s = time_s``; the others keep their last pose and time (their age grows);
    rejection counts accumulate. Ids in ``frame`` that are not blocks of ``previous`` are ignored."""
    row = {int(b): k for k, b in enumerate(previous.ids)}
    poses = previous.poses.copy()
    last = previous.last_seen_s.copy()
    seen = np.zeros(len(previous.ids), dtype=bool)
    for tag_id, pose in frame.poses.items():
        k = row.get(int(tag_id))
        if k is None:
            continue
        poses[k] = pose
        last[k] = time_s
        seen[k] = True
    total = {r: previous.rejected.get(r, 0) + frame.rejected.get(r, 0) for r in REJECTION_REASONS}
    return EstimatedPoses(ids=previous.ids, poses=poses, last_seen_s=last, seen_now=seen, time_s=float(time_s),
                          rejected=total, rejected_now=dict(frame.rejected))


class PoseTracker:
    """Keeps each block's last estimate across frames (``fold_frame`` with its own state)."""

    def __init__(self, block_ids: Iterable[int]):
        self.estimate = EstimatedPoses.never_seen(block_ids)

    def update(self, time_s: float, frame: FrameEstimate) -> EstimatedPoses:
        """Fold one frame in; returns the new (immutable) estimate."""
        self.estimate = fold_frame(self.estimate, time_s, frame)
        return self.estimate
