"""Push engines: the interface the planner rolls pushes out with, and the fast
quasi-static surrogate that implements it (see :mod:`.kernels` for the model).

A push starts with the pusher centred at ``start`` (length units) and moves along the
unit ``direction``; the fence lies across the direction (the pusher's local x axis is
the direction). ``greedy`` pushes stop at the minimum of the cost to goal along their
path (up to ``max_distance``), other pushes run their full ``max_distance``.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..goals import Goals
from ..problem import BLOCK_REGIONS, SurrogateParams, Task

STATUS_NAMES = {0: "ok", 1: "start_in_collision", 2: "block_out_of_bounds", 3: "pusher_at_boundary"}


@dataclass(frozen=True)
class PushResult:
    """Outcome of one push rollout.

    ``state`` is the state where the push ends (for greedy pushes: at the cost minimum),
    ``distance`` the pusher travel actually executed, ``cost`` the cost to goal of
    ``state``, ``status`` one of :data:`STATUS_NAMES`. A push is ``valid`` unless its
    start collides with a block or (random pushes) it would carry a block out of the
    workspace; then ``state`` is the input state.
    """

    state: np.ndarray
    distance: float
    cost: float
    status: int
    greedy: bool

    @property
    def valid(self) -> bool:
        if self.status == 1:
            return False
        return not (self.status == 2 and not self.greedy)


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
        return (self.status != 1) & ~((self.status == 2) & ~self.greedy)

    def __getitem__(self, i: int) -> PushResult:
        return PushResult(self.states[i], float(self.distance[i]), float(self.cost[i]),
                          int(self.status[i]), bool(self.greedy[i]))


def limit_surface_radius(size_x: float, size_y: float, samples: int = 64) -> float:
    """rho = mean distance from the centre over a uniformly supported rectangle
    (= m_max / f_max of its limit surface): 0.3826 times the side for a square."""
    u = (np.arange(samples) + 0.5) / samples - 0.5
    xx, yy = np.meshgrid(u * size_x, u * size_y)
    return float(np.mean(np.hypot(xx, yy)))


class PushEngine(ABC):
    """Rolls out straight pushes for one task. Subclasses implement :meth:`push`;
    :meth:`push_batch` defaults to a loop."""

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
        vx, vy = _unit(direction)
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


def _unit(direction) -> tuple[float, float]:
    vx, vy = float(direction[0]), float(direction[1])
    norm = math.hypot(vx, vy)
    if norm < 1e-12:
        raise ValueError("push direction must be non-zero")
    return vx / norm, vy / norm


ENGINES = {"quasistatic": QuasiStaticEngine}


def block_bounds(problem, region: str) -> tuple[float, float, float, float]:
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


def make_engine(name: str, task: Task, params: SurrogateParams | None = None, *,
                block_region: str = "inner") -> PushEngine:
    """An engine by name: ``quasistatic`` (default) or ``box2d`` (needs the box2d package).
    ``block_region`` is where pushed blocks must stay (see :func:`block_bounds`)."""
    if name == "box2d":
        from .box2d_engine import Box2DEngine

        return Box2DEngine(task, params, block_region=block_region)
    try:
        return ENGINES[name](task, params, block_region=block_region)
    except KeyError:
        raise ValueError(f"unknown engine {name!r} (choose from quasistatic, box2d)") from None
