"""The fast quasi-static surrogate behind the :class:`~.base.PushEngine` interface (see
:mod:`.kernels` for the model)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from .base import BatchResult, PushEngine, PushResult, unit_vector

if TYPE_CHECKING:
    from ..problem import SurrogateParams, Task


def limit_surface_radius(size_x: float, size_y: float, samples: int = 64) -> float:
    """rho = mean distance from the centre over a uniformly supported rectangle
    (= m_max / f_max of its limit surface): 0.3826 times the side for a square."""
    u = (np.arange(samples) + 0.5) / samples - 0.5
    xx, yy = np.meshgrid(u * size_x, u * size_y)
    return float(np.mean(np.hypot(xx, yy)))


class QuasiStaticEngine(PushEngine):
    """The fast surrogate: compiled position-based quasi-static pushing (numba)."""

    name = "quasistatic"

    def __init__(self, task: Task, params: SurrogateParams | None = None, *, block_region: str = "inner"):
        super().__init__(task, params, block_region=block_region)
        self.half = np.ascontiguousarray(0.5 * self.sizes)
        self.rad = np.hypot(self.half[:, 0], self.half[:, 1])
        self.rho2 = np.array([limit_surface_radius(*s) ** 2 for s in self.sizes])
        self._stats = np.zeros(2, dtype=np.int64)

    def warmup(self) -> float:
        """Load (or on the first run ever, compile and cache) the kernels."""
        t0 = time.perf_counter()
        state = np.ascontiguousarray(self.task.initial_state, dtype=np.float64)
        self.push_batch(state, np.array([[self.bounds[0] + 1e-3, self.bounds[2] + 1e-3]]),
                        np.array([[1.0, 0.0]]), np.array([0.0]), np.array([True]))
        self.push(state, (self.bounds[0] + 1e-3, self.bounds[2] + 1e-3), (1.0, 0.0), 0.0, greedy=False)
        self.goals.status(state)
        self.goals.cost(state)
        self.goals.num_at_goal(state)
        self.goals.cost(state[None])
        self.goals.num_at_goal(state[None])
        self.rollouts -= 2
        return time.perf_counter() - t0

    def _sync_stats(self):
        self.substeps = int(self._stats[0])
        self.cost_evaluations = int(self._stats[1])

    def push(self, state, start, direction, max_distance, *, greedy):
        from .kernels import push_rollout

        state = np.ascontiguousarray(state, dtype=np.float64)
        out = np.empty_like(state)
        vx, vy = unit_vector(direction)
        cost, dist, status = push_rollout(
            state, self.half, self.rad, self.rho2, self.goals.arrays, float(start[0]), float(start[1]),
            vx, vy, float(max_distance), self.pusher_half[0], self.pusher_half[1], self.kernel_bounds,
            self.step, self.params.iterations, self.params.pusher_friction, self.params.block_friction,
            bool(greedy), True, out, self._stats)
        self.rollouts += 1
        self._sync_stats()
        return PushResult(out, float(dist), float(cost), int(status), bool(greedy))

    def push_batch(self, state, starts, directions, max_distances, greedy):
        from .kernels import push_batch

        state = np.ascontiguousarray(state, dtype=np.float64)
        starts = np.ascontiguousarray(starts, dtype=np.float64).reshape(-1, 2)
        dirs = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 2)
        norms = np.hypot(dirs[:, 0], dirs[:, 1])
        if np.any(norms < 1e-12):
            raise ValueError("push directions must be non-zero")
        dirs = dirs / norms[:, None]
        b = len(starts)
        dists = np.ascontiguousarray(np.broadcast_to(max_distances, (b,)), dtype=np.float64)
        greedy = np.ascontiguousarray(np.broadcast_to(greedy, (b,)), dtype=np.bool_)
        out = np.empty((b,) + state.shape)
        cost = np.empty(b)
        dist = np.empty(b)
        status = np.empty(b, dtype=np.int64)
        push_batch(state, self.half, self.rad, self.rho2, self.goals.arrays, starts, dirs, dists, greedy,
                   self.pusher_half[0], self.pusher_half[1], self.kernel_bounds, self.step, self.params.iterations,
                   self.params.pusher_friction, self.params.block_friction, out, cost, dist, status, self._stats)
        self.rollouts += b
        self._sync_stats()
        return BatchResult(out, dist, cost, status, greedy)
