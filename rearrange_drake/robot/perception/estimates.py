"""``EstimatedPoses``: what a pose estimator publishes (planar block poses with freshness)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...core.geometry import wrap_angle as _wrap_angle

REJECTION_REASONS = ("unknown_id", "duplicate", "implausible", "inconsistent")
"""Why a detection was not used: an id not in the scene, an id seen twice in one image, corners
that are not a square of the tag's size on the tag plane, or cameras that disagree on a block."""


def _zero_counts() -> dict[str, int]:
    return {reason: 0 for reason in REJECTION_REASONS}


@dataclass(frozen=True)
class EstimatedPoses:
    """Planar block poses, one row per block id (in ``ids`` order).

    ``poses`` (n, 3): x_m, y_m, yaw_rad in the world frame (yaw wrapped to (-pi, pi], as atan2 gives); NaN for a
    block never seen. A block not seen now keeps its last estimate. ``last_seen_s`` (n,): time of
    the frame that last saw each block, NaN if never seen. ``seen_now`` (n,): seen in the latest
    frame. ``time_s``: time of the latest frame (NaN before the first one). ``rejected``:
    cumulative count of rejected detections by reason (see ``REJECTION_REASONS``);
    ``rejected_now``: the same for the latest frame only.
    """

    ids: np.ndarray
    poses: np.ndarray
    last_seen_s: np.ndarray
    seen_now: np.ndarray
    time_s: float = math.nan
    rejected: dict = field(default_factory=_zero_counts)
    rejected_now: dict = field(default_factory=_zero_counts)

    def __post_init__(self):
        # Read-only arrays: a consumer cannot corrupt the estimator's state through its output.
        for name, dtype in (("ids", int), ("poses", float), ("last_seen_s", float), ("seen_now", bool)):
            arr = np.array(getattr(self, name), dtype=dtype)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.poses.shape != (len(self.ids), 3) or self.last_seen_s.shape != self.ids.shape or \
                self.seen_now.shape != self.ids.shape:
            raise ValueError(f"EstimatedPoses: shapes do not match {len(self.ids)} ids: poses {self.poses.shape}, "
                             f"last_seen_s {self.last_seen_s.shape}, seen_now {self.seen_now.shape}")

    @staticmethod
    def never_seen(ids) -> "EstimatedPoses":
        """The estimate before any frame: every block never seen."""
        ids = np.asarray(list(ids), dtype=int)
        n = len(ids)
        return EstimatedPoses(ids=ids, poses=np.full((n, 3), np.nan), last_seen_s=np.full(n, np.nan),
                              seen_now=np.zeros(n, dtype=bool))

    @property
    def ever_seen(self) -> np.ndarray:
        """(n,) bool: the block has an estimate."""
        return np.isfinite(self.last_seen_s)

    def age_s(self, now_s: float | None = None) -> np.ndarray:
        """(n,) seconds since each block was last seen (at ``now_s``, default ``time_s``);
        inf for blocks never seen."""
        now = self.time_s if now_s is None else now_s
        age = now - self.last_seen_s
        return np.where(np.isfinite(self.last_seen_s), age, np.inf)

    def index(self, block_id: int) -> int:
        """Row of ``block_id`` (KeyError if not a block of this estimate)."""
        hits = np.flatnonzero(self.ids == block_id)
        if len(hits) == 0:
            raise KeyError(f"block id {block_id} is not estimated (ids {self.ids.tolist()})")
        return int(hits[0])

    def pose(self, block_id: int) -> np.ndarray:
        """(3,) x_m, y_m, yaw_rad of ``block_id`` (NaN if never seen)."""
        return self.poses[self.index(block_id)].copy()

    def to_vector(self) -> np.ndarray:
        """Poses flattened to 3n (x_m, y_m, yaw_rad per block in ``ids`` order), like ``block_poses``."""
        return self.poses.reshape(-1).copy()

    def to_dict(self) -> dict:
        """JSON-ready form (NaN becomes None)."""

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        blocks = []
        for k, block_id in enumerate(self.ids):
            blocks.append({"id": int(block_id), "x_m": num(self.poses[k, 0]), "y_m": num(self.poses[k, 1]),
                           "yaw_rad": num(self.poses[k, 2]), "seen_now": bool(self.seen_now[k]),
                           "last_seen_s": num(self.last_seen_s[k])})
        return {"time_s": num(self.time_s), "blocks": blocks, "rejected": dict(self.rejected),
                "rejected_now": dict(self.rejected_now)}


def wrap_angle(theta_rad):
    """Angle(s) wrapped to (-pi, pi] (the range of atan2): the core's
    :func:`~rearrange_drake.core.geometry.wrap_angle` with the closed end at +pi."""
    return -_wrap_angle(-np.asarray(theta_rad, dtype=float))
