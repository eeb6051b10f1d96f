"""Pushes a robot could not execute, and the rule that keeps plans from sending them again."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import wrap_angle
from ..problem import Task
from .actions import Push

SAME_DIRECTION_RAD = math.radians(10.0)
"""Two pushes are the same when their directions differ by less than this (and their starts by
less than half the smallest block side)."""


def pose_errors(task: Task, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-block position error (length units) and yaw error (rad, modulo each block's
    rotational symmetry) between two (n, 3) states."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    pos = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
    period = np.array([2 * math.pi / max(1, int(blk.symmetry)) for blk in task.problem.blocks])
    yaw = np.abs(wrap_angle(a[:, 2] - b[:, 2], period))
    return pos, yaw


@dataclass(frozen=True)
class Forbidden:
    """A push aborted from ``state``: not to be executed again from any state within
    ``deviation`` (length units) and ``deviation_rad`` of it."""

    state: np.ndarray
    start: tuple[float, float]
    direction: tuple[float, float]
    deviation: float
    deviation_rad: float

    def near(self, task: Task, state: np.ndarray) -> bool:
        """``state`` is within the tolerance of the state the push was aborted from."""
        pos, yaw = pose_errors(task, self.state, state)
        return bool(pos.max() <= max(self.deviation, 1e-9) and yaw.max() <= max(self.deviation_rad, 1e-9))

    def matches(self, task: Task, state: np.ndarray, push: Push) -> bool:
        """``push`` from ``state`` is this forbidden push."""
        if not self.near(task, state):
            return False
        half_side = 0.5 * float(np.min(task.problem.block_sizes))
        if math.hypot(push.start[0] - self.start[0], push.start[1] - self.start[1]) > half_side:
            return False
        cos = push.direction[0] * self.direction[0] + push.direction[1] * self.direction[1]
        return cos > math.cos(SAME_DIRECTION_RAD)


def rejecter(task: Task, forbidden):
    """A (state, push) -> bool predicate that is True for any of the ``forbidden`` pushes."""
    forbidden = tuple(forbidden)
    return lambda state, push: any(f.matches(task, state, push) for f in forbidden)


__all__ = ["Forbidden", "SAME_DIRECTION_RAD", "pose_errors", "rejecter"]
