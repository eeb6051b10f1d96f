"""The paper's planar simulator: Box2D (pybox2d) behind the :class:`PushEngine` interface.

Huang, Jia and Mason roll their pushes out in Box2D. This engine does the same with the
semantics of :class:`~rearrange_drake.core.surrogate.engine.QuasiStaticEngine`, so the two
can be swapped in the planner and compared push by push:

- blocks are dynamic boxes (density 1, restitution 0, no gravity); the pusher is a
  kinematic box (half thickness along the push, half length across it) rotated to the
  push direction, moving at constant velocity along it and never rotating;
- quasi-static: after every ``world.Step`` the linear and angular velocity of every
  block is zeroed (the table is implicit: nothing moves unless pushed);
- friction: Box2D mixes two fixtures' frictions as ``sqrt(f1 * f2)``. Blocks carry
  ``params.block_friction`` (so block/block contacts get exactly it) and the pusher
  ``pusher_friction**2 / block_friction`` (so pusher/block contacts get exactly
  ``pusher_friction``). With ``block_friction == 0`` and a non-zero pusher friction a
  contact listener sets the pusher contacts' friction when they begin;
- time step ``dt`` (1/60 s), ``velocity_iterations`` 8, ``position_iterations`` 3
  (Box2D's recommended values); the pusher advances ``advance`` per step (default
  ``4 * self.step``, i.e. 0.4 length units for 4 x 4 blocks, a pusher speed of 24 units/s;
  the last step of a push is shortened by lowering the pusher's speed for that step).
  At that advance Box2D's solver does not fully propagate the pusher's velocity through
  chains of blocks within one step: a straight chain compresses (5 touching blocks pushed
  6 units: the last lags 0.34, overlaps up to 0.12); ``advance=0.1`` (the surrogate's step)
  brings that under 0.03 at 4 times the cost;
- statuses (:class:`~.base.RolloutStatus`) as in :mod:`.kernels`: the pusher starts in
  collision (state unchanged), a block's rotated extent would leave its region (random
  push: the input state is returned; greedy push: the best state before), the pusher
  would leave the workspace (its travel is capped);
- greedy pushes evaluate the cost to goal after every step in which a block moved and
  return the state of minimum cost and the pusher travel where it occurred (0 and the
  input state if nothing lowered the cost); random pushes return the state after the
  full distance. Angles are returned as Box2D's (not wrapped).

One ``b2World`` is made per engine and reused (world creation is slow): every push
restores all block transforms from the input state (setting transforms is exact) and
deactivates/reactivates the bodies, which destroys every contact, so that no push is
warm-started with impulses left over from the previous one (results do not depend on
the order of pushes). Blocks start each push asleep (zero velocity); Box2D wakes those
the pusher or a moving block touches.

Box2D is an optional dependency: ``pip install 'rearrange-drake[box2d]'``.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from ..geometry import penetration_depth
from .base import PushEngine, PushResult, RolloutStatus, unit_vector

if TYPE_CHECKING:
    from ..problem import SurrogateParams, Task

try:  # pragma: no cover - exercised by environments without box2d
    from Box2D import b2 as _b2
except ImportError as exc:  # pragma: no cover
    _b2 = None
    _IMPORT_ERROR = exc
else:
    _IMPORT_ERROR = None

def _b2_polygon_radius() -> float:
    import Box2D

    return float(Box2D.b2_polygonRadius)


def _b2_linear_slop() -> float:
    import Box2D

    return float(Box2D.b2_linearSlop)


def _require_box2d():
    if _b2 is None:
        raise ImportError(
            "the box2d engine needs the Box2D package (pybox2d): "
            "pip install 'rearrange-drake[box2d]'") from _IMPORT_ERROR


class Box2DEngine(PushEngine):
    """Straight quasi-static pushes simulated in Box2D (the paper's engine).

    Keyword arguments: ``dt`` (s), ``velocity_iterations``, ``position_iterations``,
    ``advance`` (pusher travel per step, length units; default 10% of the smallest block side),
    ``allow_sleeping`` (Box2D sleeping; only an optimisation here, since every block's
    velocity is zeroed after each step anyway) and ``compensate_skin``: Box2D keeps
    polygons apart by a skin (each polygon has radius ``b2_polygonRadius`` = 0.01 and the
    position solver settles a contact at ``2 * b2_polygonRadius - b2_linearSlop`` = 0.015
    between the cores), so by default every fixture is made ``skin`` = 0.0075 smaller per
    side than the true box; then boxes touching in the true geometry are at rest in Box2D
    (without it, a state with touching blocks, as the surrogate makes them, is pushed apart
    by 0.015 per contact in the first step, and pushed blocks end 0.015 further along).
    """

    name = "box2d"

    def __init__(self, task: Task, params: SurrogateParams | None = None, *, dt: float = 1.0 / 60.0,
                 velocity_iterations: int = 8, position_iterations: int = 3,
                 advance: float | None = None, allow_sleeping: bool = True,
                 compensate_skin: bool = True, block_region: str = "inner"):
        _require_box2d()
        super().__init__(task, params, block_region=block_region)
        self.dt = float(dt)
        self.velocity_iterations = int(velocity_iterations)
        self.position_iterations = int(position_iterations)
        self.advance = float(advance) if advance is not None else 0.1 * float(self.sizes.min())
        if not (self.advance > 0 and self.dt > 0):
            raise ValueError("advance and dt must be positive")
        self.speed = self.advance / self.dt
        self.skin = 0.5 * (2.0 * _b2_polygon_radius() - _b2_linear_slop()) if compensate_skin else 0.0
        self.half = np.ascontiguousarray(0.5 * self.sizes)
        self.rad = np.hypot(self.half[:, 0], self.half[:, 1])
        self._build_world(bool(allow_sleeping))

    # ------------------------------------------------------------------ world
    def _build_world(self, allow_sleeping: bool) -> None:
        mu_b = float(self.params.block_friction)
        mu_p = float(self.params.pusher_friction)
        self._listener = None
        if mu_b > 0.0:
            pusher_fixture_friction = mu_p * mu_p / mu_b  # sqrt(f_p * mu_b) == mu_p
        else:
            pusher_fixture_friction = 0.0
            if mu_p > 0.0:
                self._listener = _PusherFrictionListener(mu_p)
        world = _b2.world(gravity=(0.0, 0.0), doSleep=allow_sleeping)
        if self._listener is not None:
            world.contactListener = self._listener
        state = np.asarray(self.task.initial_state, dtype=np.float64)
        bodies = []
        for j, (hx, hy) in enumerate(self.half):
            body = world.CreateDynamicBody(position=(float(state[j, 0]), float(state[j, 1])),
                                           angle=float(state[j, 2]), linearDamping=0.0, angularDamping=0.0)
            body.CreatePolygonFixture(box=(float(hx) - self.skin, float(hy) - self.skin), density=1.0,
                                      friction=mu_b, restitution=0.0)
            bodies.append(body)
        pusher = world.CreateKinematicBody(position=(float(self.bounds[0]) - 10.0, float(self.bounds[2]) - 10.0))
        fixture = pusher.CreatePolygonFixture(box=(float(self.pusher_half[0]) - self.skin,
                                                   float(self.pusher_half[1]) - self.skin),
                                              density=1.0, friction=pusher_fixture_friction, restitution=0.0)
        if self._listener is not None:
            self._listener.pusher_fixture = fixture
        self.world = world
        self._bodies = bodies
        self._pusher = pusher

    def _restore(self, state: np.ndarray, sx: float, sy: float, pth: float) -> None:
        """Put every body at its input pose, with no velocity and no contacts."""
        for j, body in enumerate(self._bodies):
            body.active = False  # destroys the body's contacts (no stale warm starting)
            body.transform = ((state[j, 0], state[j, 1]), state[j, 2])
            body.linearVelocity = (0.0, 0.0)
            body.angularVelocity = 0.0
            body.active = True
            body.awake = False
        p = self._pusher
        p.active = False
        p.transform = ((sx, sy), pth)
        p.angularVelocity = 0.0
        p.active = True

    # ------------------------------------------------------------------ interface
    def warmup(self) -> float:
        """Load the compiled helpers and run one push (excluded from timings)."""
        t0 = time.perf_counter()
        state = np.ascontiguousarray(self.task.initial_state, dtype=np.float64)
        self.goals.cost(state)
        self.goals.status(state)
        j = int(np.argmin(state[:, 0]))
        start = (state[j, 0] - self.half[j].max() * 1.5 - self.pusher_half[0] - 0.5, state[j, 1])
        before = (self.rollouts, self.substeps, self.cost_evaluations)
        self.push(state, start, (1.0, 0.0), 1.0, greedy=True)
        self.push(state, start, (1.0, 0.0), 1.0, greedy=False)
        self.rollouts, self.substeps, self.cost_evaluations = before
        return time.perf_counter() - t0

    def push(self, state, start, direction, max_distance, *, greedy):
        state_in = np.ascontiguousarray(state, dtype=np.float64)
        n = state_in.shape[0]
        greedy = bool(greedy)
        vx, vy = unit_vector(direction)
        sx, sy = float(start[0]), float(start[1])
        max_distance = float(max_distance)
        pht, phl = self.pusher_half
        pth = math.atan2(vy, vx)
        goals_cost = self.goals.cost
        self.rollouts += 1
        cost0 = goals_cost(state_in)
        evaluations = 1

        # the start must be collision-free (same test as the surrogate)
        prad = math.hypot(pht, phl)
        d2 = (state_in[:, 0] - sx) ** 2 + (state_in[:, 1] - sy) ** 2
        pusher_pose = (sx, sy, pth)
        pusher_size = (2.0 * pht, 2.0 * phl)
        for j in np.flatnonzero(d2 < (prad + self.rad) ** 2):
            if penetration_depth(pusher_pose, pusher_size, state_in[j], self.sizes[j]) > 1e-9:
                self.cost_evaluations += evaluations
                return PushResult(state_in.copy(), 0.0, cost0, RolloutStatus.START_IN_COLLISION, greedy)

        # the pusher may not leave the workspace: cap the travel
        xmin, xmax, ymin, ymax = (float(b) for b in self.bounds)
        bxmin, bxmax, bymin, bymax = (float(b) for b in self.block_bounds)
        ext_x = pht * abs(vx) + phl * abs(vy)
        ext_y = pht * abs(vy) + phl * abs(vx)
        cap = max_distance
        if vx > 1e-12:
            cap = min(cap, (xmax - ext_x - sx) / vx)
        elif vx < -1e-12:
            cap = min(cap, (xmin + ext_x - sx) / vx)
        if vy > 1e-12:
            cap = min(cap, (ymax - ext_y - sy) / vy)
        elif vy < -1e-12:
            cap = min(cap, (ymin + ext_y - sy) / vy)
        status = RolloutStatus.OK
        if cap < max_distance - 1e-9:
            status = RolloutStatus.PUSHER_AT_BOUNDARY
        cap = max(cap, 0.0)

        self._restore(state_in, sx, sy, pth)
        world = self.world
        bodies = self._bodies
        pusher = self._pusher
        dt, vi, pi = self.dt, self.velocity_iterations, self.position_iterations
        advance = self.advance
        half = self.half
        pose = state_in.copy()
        # Box2D keeps poses in single precision: compare what it reports with the input
        # rounded the same way, so that blocks that did not move keep their exact input pose
        seen = state_in.astype(np.float32).astype(np.float64).tolist()
        hx = half[:, 0].tolist()
        hy = half[:, 1].tolist()

        def excursion(x, y, th, j):  # how far block j reaches past the blocks' region
            ca, sa = abs(math.cos(th)), abs(math.sin(th))
            ex, ey = hx[j] * ca + hy[j] * sa, hx[j] * sa + hy[j] * ca
            return max(0.0, bxmin - (x - ex), x + ex - bxmax, bymin - (y - ey), y + ey - bymax)

        # a block already past the region may move, but not further out. Box2D resolves
        # the small overlaps its own states contain at the first step, nudging blocks the
        # push never touches by a few thousandths of a unit: allow each block 1% of the
        # smallest block side beyond its excursion before the push
        tol = 0.01 * float(self.sizes.min())
        exc0 = [excursion(*state_in[j], j) + tol for j in range(n)]
        zero = (0.0, 0.0)
        best_state = state_in
        best_cost = cost0
        best_dist = 0.0
        travelled = 0.0
        steps = 0
        speed_now = -1.0
        while travelled < cap - 1e-12:
            ds = advance
            if travelled + ds > cap:
                ds = cap - travelled
            speed = ds / dt
            if speed != speed_now:
                pusher.linearVelocity = (vx * speed, vy * speed)
                speed_now = speed
            world.Step(dt, vi, pi)
            steps += 1
            travelled += ds
            # quasi-static: no velocity survives a step; note what moved
            quiet = True
            out = False
            for j in range(n):
                body = bodies[j]
                if not body.awake:
                    continue
                body.linearVelocity = zero
                body.angularVelocity = 0.0
                p = body.position
                x = p.x
                y = p.y
                th = body.angle
                last = seen[j]
                if x != last[0] or y != last[1] or th != last[2]:
                    quiet = False
                    seen[j] = (x, y, th)
                    pose[j] = (x, y, th)
                    if excursion(x, y, th, j) > exc0[j]:
                        out = True
            if out:
                status = RolloutStatus.BLOCK_OUT_OF_BOUNDS
                travelled -= ds
                break
            if greedy and not quiet:
                cost = goals_cost(pose)
                evaluations += 1
                if cost < best_cost - 1e-12:
                    best_cost = cost
                    best_dist = travelled
                    best_state = pose.copy()
        self.substeps += steps
        if greedy:
            self.cost_evaluations += evaluations
            return PushResult(best_state.copy() if best_state is state_in else best_state,
                              best_dist, float(best_cost), status, True)
        if status == RolloutStatus.BLOCK_OUT_OF_BOUNDS:
            self.cost_evaluations += evaluations
            return PushResult(state_in.copy(), travelled, cost0, status, False)
        self.cost_evaluations += evaluations + 1
        return PushResult(pose, travelled, goals_cost(pose), status, False)

    def pusher_pose(self) -> tuple[float, float, float]:
        """Where the pusher is now (after the last push), for tests and debugging."""
        p = self._pusher.position
        return float(p[0]), float(p[1]), float(self._pusher.angle)


if _b2 is not None:
    class _PusherFrictionListener(_b2.contactListener):
        """Sets the friction of contacts with the pusher when they begin (needed only when
        the blocks are frictionless, where Box2D's sqrt mixing cannot give the pusher any)."""

        def __init__(self, mu: float):
            super().__init__()
            self.mu = float(mu)
            self.pusher_fixture = None

        def BeginContact(self, contact):
            if contact.fixtureA == self.pusher_fixture or contact.fixtureB == self.pusher_fixture:
                contact.friction = self.mu
else:  # pragma: no cover
    _PusherFrictionListener = None
