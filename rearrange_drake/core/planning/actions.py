"""Push actions and object-centric sampling (paper section III-A and IV-A.2).

A push <h, v, distance, greedy>: pre-push pose h = (x, y, theta) of the pusher
centre (theta = the push direction's angle; the fence lies across it), unit velocity
direction v, the distance travelled, and whether it is greedy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..problem import PUSH_OFFSETS, Problem
from .shapes import intrusions

_NESW = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
_OCT = np.array([[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)])


@dataclass(frozen=True)
class Push:
    """A sampled push: pusher start pose (x, y, theta [rad]), unit direction, the
    maximum travel (d_g or d_r, length units), greedy flag and the targeted block."""

    start: tuple[float, float, float]
    direction: tuple[float, float]
    max_distance: float
    greedy: bool
    block: int


def velocity_set(name: str) -> np.ndarray | None:
    """Unit directions of V_NESW (``nesw``) or V_OCT (``oct``); None for V_com (``com``),
    whose directions are continuous (any unit vector, through the object centre)."""
    if name == "nesw":
        return _NESW
    if name == "oct":
        return _OCT
    if name == "com":
        return None
    raise ValueError(f"unknown velocity set {name!r} (nesw, oct, com)")


class PushSampler:
    """Object-centric push sampling for one problem.

    :meth:`sample` picks a block not at its goal, a direction from the velocity set
    (greedy pushes: only directions in the positive half-space towards the block's
    goal), a lateral offset at which the pusher's motion hits the block, and backs the
    pusher up from the block along -v until its pre-push pose is collision-free (with
    ``clearance``). Pushes whose pre-push pose would leave the workspace are resampled.

    ``obstacles`` says which other blocks random pushes may also pick when they are in the way
    of a block not at goal (:meth:`obstructing`), to push them out of its path: ``free``
    (blocks with no goal, marked by ``free``, bool per block), ``all`` (every block at goal,
    free ones included) or ``none`` (the paper's sampler).

    ``offsets``: ``full`` (any lateral offset at which the pusher's motion hits the block, the
    paper's sampler) or ``centre`` (only offsets at which the pusher's face spans the block's
    centre line, less the hit margin: fence pushes that meet a face on both sides of its middle).

    ``shapes`` (:func:`~rearrange_drake.core.planning.shapes.goal_shapes`): while a block of
    another goal is inside a shape's box, greedy pushes leave that shape's blocks alone and
    move the intruders (towards their own goals) first, so that a letter does not close around
    them (unless nothing else is left to push). With ``holes`` a shape's own block in one of its
    holes counts as an intruder too (:func:`~rearrange_drake.core.planning.shapes.intrusions`).

    ``heading`` (block, pose, target) -> point: where a greedy push of a block should head
    instead of straight at its target (None: the target), e.g.
    :meth:`~rearrange_drake.core.goals.Goals.heading` when the search's distances take detours.
    """

    def __init__(self, problem: Problem, *, velocity_set_name: str | None = None,
                 clearance: float | None = None, max_tries: int = 20, obstacles: str = "none",
                 free: np.ndarray | None = None, shapes: list | None = None, offsets: str = "full",
                 holes: bool = False, heading=None):
        self.problem = problem
        self.velocities = velocity_set(velocity_set_name or problem.planner.velocity_set)
        self.sizes = problem.block_sizes
        self.half = 0.5 * self.sizes
        self.pht = 0.5 * problem.pusher.thickness
        self.phl = 0.5 * problem.pusher.length
        min_side = float(self.sizes.min())
        c = problem.planner.prepush_clearance if clearance is None else clearance
        self.clearance = 0.05 * min_side if c is None else float(c)
        self.hit_margin = 0.05 * min(min_side, problem.pusher.length)
        self.bounds = problem.workspace.bounds
        self.max_tries = max_tries
        if obstacles not in ("none", "free", "all"):
            raise ValueError(f"obstacles must be none, free or all, got {obstacles!r}")
        self.obstacles = obstacles
        if offsets not in PUSH_OFFSETS:
            raise ValueError(f"offsets must be one of {', '.join(PUSH_OFFSETS)}, got {offsets!r}")
        self.centred = offsets == "centre"
        self.shapes = list(shapes or [])
        self.holes = bool(holes)
        self.free = np.zeros(len(self.sizes), dtype=bool) if free is None else np.asarray(free, dtype=bool)
        self.radius = 0.5 * np.hypot(self.sizes[:, 0], self.sizes[:, 1])  # half diagonal of each block
        self.heading = heading

    def sample(self, state: np.ndarray, at_goal: np.ndarray, target: np.ndarray,
               rng: np.random.Generator, *, greedy: bool, greedy_distance: float,
               random_distance: float) -> Push | None:
        """A push for ``state``, or None if none was found in ``max_tries`` tries
        (or every block is at goal)."""
        candidates = np.flatnonzero(~at_goal)
        if len(candidates) == 0:
            return None
        if greedy and self.shapes:
            held, intruders = intrusions(state, self.shapes, holes=self.holes)
            if held.any():
                first = np.flatnonzero(~at_goal & (intruders | ~held))
                if len(first):
                    candidates = first
        away = {}
        if not greedy and self.obstacles != "none":
            pool = np.flatnonzero(at_goal & self.free if self.obstacles == "free" else at_goal)
            if len(pool):
                obstacles, dirs = self.obstructing(state, candidates, target, pool)
                away = dict(zip(obstacles.tolist(), dirs))
                candidates = np.concatenate([candidates, obstacles])
        dist = greedy_distance if greedy else random_distance
        for _ in range(self.max_tries):
            i = int(candidates[rng.integers(len(candidates))])
            if i in away:  # a block in the way: pushed out of it, across the mover's path
                v = self._direction(state[i], state[i] + np.r_[away[i], 0.0], rng, True)
            else:
                goal = target[i] if not greedy or self.heading is None else self.heading(i, state[i], target[i])
                v = self._direction(state[i], goal, rng, greedy)
            start = self._prepush(state, i, v, rng)
            if start is not None:
                return Push((start[0], start[1], math.atan2(v[1], v[0])), (float(v[0]), float(v[1])),
                            float(dist), greedy, i)
        return None

    def sample_clearing(self, state: np.ndarray, at_goal: np.ndarray, target: np.ndarray,
                        rng: np.random.Generator, *, distance: float) -> Push | None:
        """A push of a free block (no goal) that is in the way of a block not at goal
        (:meth:`obstructing`), out of that block's path, for ``distance``; None if no free block
        is in the way or no pre-push pose was found. Marked random (executed in full)."""
        movers = np.flatnonzero(~at_goal & ~self.free)
        pool = np.flatnonzero(self.free)
        if len(movers) == 0 or len(pool) == 0:
            return None
        obstacles, dirs = self.obstructing(state, movers, target, pool)
        if len(obstacles) == 0:
            return None
        for _ in range(self.max_tries):
            k = int(rng.integers(len(obstacles)))
            i = int(obstacles[k])
            if self.velocities is None:
                v = np.asarray(dirs[k], dtype=float)
            else:  # a direction of the set that takes it out of the path, not along it
                out = self.velocities[self.velocities @ dirs[k] > 1e-9]
                v = out[rng.integers(len(out))] if len(out) else self.velocities[rng.integers(len(self.velocities))]
            start = self._prepush(state, i, v, rng)
            if start is not None:
                return Push((start[0], start[1], math.atan2(v[1], v[0])), (float(v[0]), float(v[1])),
                            float(distance), False, i)
        return None

    def sample_extractions(self, state: np.ndarray, at_goal: np.ndarray, rng: np.random.Generator, *,
                           sides: float) -> list[Push]:
        """Pushes that take one block not at goal (picked at random) out of where it sits: one
        per direction of the velocity set (eight random ones for V_com) that has a pre-push
        pose, the pusher's face centred on the block, over ``sides`` times its longer side,
        marked random (executed in full, carrying whatever is ahead). A flat face that meets a
        turned block also turns it flush. Empty if every block is at goal, or the block picked
        has no pre-push pose in any direction."""
        candidates = np.flatnonzero(~at_goal)
        if len(candidates) == 0:
            return []
        i = int(candidates[rng.integers(len(candidates))])
        dirs = (self.velocities if self.velocities is not None
                else np.array([[math.cos(a), math.sin(a)] for a in rng.uniform(-math.pi, math.pi, 8)]))
        out = []
        for v in dirs:
            start = self._prepush(state, i, v, rng, centred=True)
            if start is not None:
                out.append(Push((start[0], start[1], math.atan2(v[1], v[0])), (float(v[0]), float(v[1])),
                                float(sides * self.sizes[i].max()), False, i))
        return out

    def obstructing(self, state: np.ndarray, movers: np.ndarray, target: np.ndarray, pool: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The blocks of ``pool`` in the way of ``movers`` (those a mover would touch moving
        straight to its target, or standing behind it where a pusher would go: one block
        diagonal plus the pusher's thickness back from it), and for each the unit direction out
        of the way (away from the nearest mover's path, across it)."""
        f = np.asarray(pool)
        p = state[movers, :2]
        d = target[movers, :2] - p
        length = np.hypot(d[:, 0], d[:, 1])
        u = d / np.maximum(length, 1e-12)[:, None]
        back = 2.0 * self.radius[movers] + 2.0 * self.pht + self.clearance
        q = state[f, :2][None, :, :] - p[:, None, :]  # (movers, pool, 2)
        s = np.clip(np.einsum("mfk,mk->mf", q, u), -back[:, None], length[:, None])
        off = q - s[..., None] * u[:, None, :]  # from the nearest point of each mover's path
        gap = np.hypot(off[..., 0], off[..., 1])
        slack = gap - (self.radius[movers][:, None] + self.radius[f][None, :] + self.clearance)
        hit = (slack < 0).any(axis=0)
        if not hit.any():
            return f[:0], np.zeros((0, 2))
        m = np.argmin(slack[:, hit], axis=0)  # the mover each obstacle is most in the way of
        cols = np.flatnonzero(hit)
        away = off[m, cols]
        norm = np.hypot(away[:, 0], away[:, 1])
        across = np.stack([-u[m, 1], u[m, 0]], axis=1)  # on the path's axis: either side will do
        away = np.where(norm[:, None] > 1e-9, away / np.maximum(norm, 1e-12)[:, None], across)
        return f[hit], away

    def _direction(self, pose, goal, rng, greedy) -> np.ndarray:
        if self.velocities is None:
            if greedy:
                to_goal = goal[:2] - pose[:2]
                base = math.atan2(to_goal[1], to_goal[0]) if np.hypot(*to_goal) > 1e-12 else 0.0
                a = base + rng.uniform(-math.pi / 2, math.pi / 2)
            else:
                a = rng.uniform(-math.pi, math.pi)
            return np.array([math.cos(a), math.sin(a)])
        vs = self.velocities
        if greedy:
            plus = vs[vs @ (goal[:2] - pose[:2]) >= 0.0]
            if len(plus):
                vs = plus
        return vs[rng.integers(len(vs))]

    def _prepush(self, state, i, v, rng, *, centred: bool = False):
        """Pusher centre behind block i for direction v (``centred``: on the block's centre
        line), or None."""
        lx, ly = -v[1], v[0]
        along, lat, ea, el = self._project(state, v)
        if self.velocities is None or centred:
            u = lat[i]  # V_com: the push line passes through the object centre
        else:
            reach = max(self.phl - self.hit_margin, 0.0) if self.centred else el[i] + self.phl - self.hit_margin
            u = lat[i] + rng.uniform(-reach, reach)
        s = along[i] - ea[i] - self.pht - self.clearance
        # back up along -v past every block in the pusher's lateral band
        in_band = np.abs(lat - u) < el + self.phl + self.clearance
        for _ in range(len(state) + 1):
            front = s + self.pht + self.clearance
            back = s - self.pht - self.clearance
            hit = in_band & (along - ea < front) & (along + ea > back)
            if not hit.any():
                break
            s = float(np.min((along - ea)[hit])) - self.pht - self.clearance
        else:
            return None
        x = s * v[0] + u * lx
        y = s * v[1] + u * ly
        ex = self.pht * abs(v[0]) + self.phl * abs(v[1])
        ey = self.pht * abs(v[1]) + self.phl * abs(v[0])
        xmin, xmax, ymin, ymax = self.bounds
        if x - ex < xmin or x + ex > xmax or y - ey < ymin or y + ey > ymax:
            return None
        return x, y

    def _project(self, state, v):
        """Centres and half extents of all blocks along v and across it (lateral)."""
        lx, ly = -v[1], v[0]
        c = np.cos(state[:, 2])
        s = np.sin(state[:, 2])
        along = state[:, 0] * v[0] + state[:, 1] * v[1]
        lat = state[:, 0] * lx + state[:, 1] * ly
        hx, hy = self.half[:, 0], self.half[:, 1]
        ea = hx * np.abs(c * v[0] + s * v[1]) + hy * np.abs(-s * v[0] + c * v[1])
        el = hx * np.abs(c * lx + s * ly) + hy * np.abs(-s * lx + c * ly)
        return along, lat, ea, el
