"""The push-engine interface: what the planner rolls pushes out with, whatever simulates them.

A push starts with the pusher centred at ``start`` (length units) and moves along the
unit ``direction``; the fence lies across the direction (the pusher's local x axis is
the direction). ``greedy`` pushes stop at the minimum of the cost to goal along their
path (up to ``max_distance``), other pushes run their full ``max_distance``. Every
engine reports how a push ended as a :class:`RolloutStatus`.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..goals import Goals
from ..problem import BLOCK_REGIONS

if TYPE_CHECKING:
    from ..problem import Problem, SurrogateParams, Task


class RolloutStatus(enum.IntEnum):
    """How a push rollout ended (the ``status`` of a :class:`PushResult`; not to be confused
    with the robot controller's ``PushStatus``).

    ``START_IN_COLLISION``: the pusher's start overlaps a block (state unchanged);
    ``BLOCK_OUT_OF_BOUNDS``: a block would leave its region (random pushes return the
    input state, greedy pushes the best state before); ``PUSHER_AT_BOUNDARY``: the pusher
    would leave the workspace, so its travel was capped.
    """

    OK = 0
    START_IN_COLLISION = 1
    BLOCK_OUT_OF_BOUNDS = 2
    PUSHER_AT_BOUNDARY = 3


STATUS_NAMES = {int(s): s.name.lower() for s in RolloutStatus}
"""Status code -> name (``ok``, ``start_in_collision``, ...)."""


@dataclass(frozen=True)
class PushResult:
    """Outcome of one push rollout.

    ``state`` is the state where the push ends (for greedy pushes: at the cost minimum),
    ``distance`` the pusher travel actually executed, ``cost`` the cost to goal of
    ``state``, ``status`` a :class:`RolloutStatus` code. A push is ``valid`` unless its
    start collides with a block or (random pushes) it would carry a block out of its
    region; then ``state`` is the input state.
    """

    state: np.ndarray
    distance: float
    cost: float
    status: int
    greedy: bool

    @property
    def valid(self) -> bool:
        if self.status == RolloutStatus.START_IN_COLLISION:
            return False
        return not (self.status == RolloutStatus.BLOCK_OUT_OF_BOUNDS and not self.greedy)


@dataclass(frozen=True)
class BatchResult:
    """Outcomes of B pushes from one state: states (B, n, 3), distance, cost, status (B,)."""

    states: np.ndarray
    distance: np.ndarray
    cost: np.ndarray
    status: np.ndarray
    greedy: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        collided = self.status == int(RolloutStatus.START_IN_COLLISION)
        out_of_bounds = self.status == int(RolloutStatus.BLOCK_OUT_OF_BOUNDS)
        return ~collided & ~(out_of_bounds & ~self.greedy)

    def __getitem__(self, i: int) -> PushResult:
        return PushResult(self.states[i], float(self.distance[i]), float(self.cost[i]),
                          int(self.status[i]), bool(self.greedy[i]))


def block_bounds(problem: Problem, region: str) -> tuple[float, float, float, float]:
    """Where pushed blocks must stay: ``workspace`` (the whole workspace, out-of-bounds
    band included; a push that carries a block past it is invalid) or ``inner`` (the
    region inside the band, which then only the pusher may enter: the paper's stated
    purpose of the band, "to give the robot enough space to push blocks out from
    edges and corners"). The pusher may always use the whole workspace."""
    if region == "workspace":
        return problem.workspace.bounds
    if region == "inner":
        return problem.workspace.inner_bounds
    raise ValueError(f"unknown block region {region!r} (choose from {', '.join(BLOCK_REGIONS)})")


def unit_vector(direction) -> tuple[float, float]:
    """``direction`` (x, y) scaled to length 1; ValueError if it is (nearly) zero."""
    vx, vy = float(direction[0]), float(direction[1])
    norm = math.hypot(vx, vy)
    if norm < 1e-12:
        raise ValueError("push direction must be non-zero")
    return vx / norm, vy / norm


class PushEngine(ABC):
    """Rolls out straight pushes for one task. Subclasses implement :meth:`push`;
    :meth:`push_batch` defaults to a loop.

    ``params`` overrides the problem's surrogate settings; ``block_region`` is where pushed
    blocks must stay (see :func:`block_bounds`).
    """

    name = "engine"

    def __init__(self, task: Task, params: SurrogateParams | None = None, *, block_region: str = "inner"):
        self.task = task
        self.problem = task.problem
        self.params = params or task.problem.surrogate
        self.goals = Goals(task)
        pusher = self.problem.pusher
        self.pusher_half = (0.5 * pusher.thickness, 0.5 * pusher.length)  # along, across the push
        self.bounds = np.array(self.problem.workspace.bounds, dtype=np.float64)  # the pusher's region
        self.block_region = block_region
        self.block_bounds = np.array(block_bounds(self.problem, block_region), dtype=np.float64)
        self.kernel_bounds = np.concatenate([self.bounds, self.block_bounds])
        self.sizes = self.problem.block_sizes
        min_side = float(self.sizes.min())
        # pusher travel per substep: 5% of the smallest block side, or finer where a goal
        # tolerance is tighter (the steering function finds the cost minimum to a step)
        tightest = min((g.tolerance for g in task.goals), default=min_side)
        self.step = self.params.step if self.params.step is not None else min(0.05 * min_side, tightest)
        self.rollouts = 0  # pushes simulated
        self.substeps = 0
        self.cost_evaluations = 0

    @abstractmethod
    def push(self, state: np.ndarray, start, direction, max_distance: float, *,
             greedy: bool) -> PushResult:
        """Roll out one push from ``state`` (not modified)."""

    def push_batch(self, state: np.ndarray, starts: np.ndarray, directions: np.ndarray,
                   max_distances: np.ndarray, greedy: np.ndarray) -> BatchResult:
        """Roll out B pushes from one state; arrays of shape (B, 2), (B, 2), (B,), (B,)."""
        results = [self.push(state, s, d, float(m), greedy=bool(g))
                   for s, d, m, g in zip(starts, directions, max_distances, greedy)]
        return BatchResult(np.array([r.state for r in results]).reshape(len(results), *state.shape),
                           np.array([r.distance for r in results]), np.array([r.cost for r in results]),
                           np.array([r.status for r in results], dtype=np.int64),
                           np.asarray(greedy, dtype=np.bool_))

    def warmup(self) -> float:
        """Compile or initialise whatever the engine needs; returns the seconds it took."""
        return 0.0
