"""Goal distance functions (paper section V): weighted Euclidean and linear assignment.

A task's goals are goal groups (see :class:`rearrange_drake.core.goal_groups.GoalGroup`):

- an *unlimited* group lets every block take its nearest goal slot. A group with a
  single slot is the paper's weighted Euclidean distance to one goal (eq. 2);
  several slots of unlimited capacity are an assignment in which a point can take
  any number of blocks (then the optimal assignment is each block's nearest slot).
- an *assignment* group matches its blocks one-to-one to slots by linear
  assignment (eq. 3/4), solved exactly (Hungarian / Jonker-Volgenant, O(n^3)).

The distance of one block to a goal pose is ``sqrt(wx dx^2 + wy dy^2 + wt dtheta^2)``
with dtheta wrapped to the block's rotational symmetry (a square compares angles
modulo 90 degrees). The total cost is the sum over groups; a block is at goal when
its distance is within the group's tolerance; TERMINAL is every constrained block at
goal at once (for assignment groups: a one-to-one matching with every block within
tolerance exists).

A search may steer by a cost with a *dead zone* (``region_dead_zone``, not in the paper): in
a group whose blocks share points (an unlimited group of more than one block, e.g. a sorting
region), a block adds nothing to the cost once within that fraction of the tolerance of its
point, so that greedy pushes stop packing a region's blocks towards its point (where they wall
in blocks of other classes) once they are well inside it. Which blocks are at goal does not
change.

A search may also measure a block's distance to a letter's slot around the other letters
(``detours``, not in the paper; :mod:`~rearrange_drake.core.detours`): the straight distance
plus a precomputed excess, zero wherever nothing is in the way.

Compiled kernels take a :class:`GoalArrays` tuple so that the surrogate can evaluate
the cost inside its rollout loop.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .detours import DETOUR_COARSE, DetourFields, detour_fields, no_detours
from .geometry import wrap_angle_kernel
from .jit import njit

if TYPE_CHECKING:
    from .problem import Task

_BIG = 1e18


class GoalArrays(NamedTuple):
    """Goal groups flattened into arrays for the compiled kernels."""

    members: np.ndarray  # (M,) int64 block ids, group by group
    member_ptr: np.ndarray  # (G+1,) int64 offsets into members
    slots: np.ndarray  # (S, 3) goal poses
    slot_ptr: np.ndarray  # (G+1,) int64 offsets into slots
    unlimited: np.ndarray  # (G,) bool
    weights: np.ndarray  # (G, 3)
    tolerance: np.ndarray  # (G,)
    period: np.ndarray  # (n,) symmetry period of each block [rad]
    block_group: np.ndarray  # (n,) group of each block, -1 if unconstrained
    dead_zone: np.ndarray  # (G,) weighted distance to its slot within which a block adds no cost
    detour_slot: np.ndarray  # (S,) int64 index of each slot's detour field, -1: the straight distance
    detour_fields: np.ndarray  # (ny, nx, F) excess path length on a grid (core.detours)
    detour_grid: np.ndarray  # (3,) x0, y0, cell of the fields' grid
    detour_zero: np.ndarray  # (cy, cx, F) bool: every node of the coarse cell (and its far edges) is 0


def goal_arrays(task: Task, *, region_dead_zone: float = 0.0, detours: DetourFields | None = None) -> GoalArrays:
    """Flatten a task's goal groups. ``region_dead_zone`` (a fraction of the tolerance, in
    [0, 1)): the dead zone of every unlimited group of more than one block (the module
    docstring); other groups have none. ``detours``: the slots' detour fields
    (:mod:`~rearrange_drake.core.detours`; None: straight distances)."""
    if not 0.0 <= region_dead_zone < 1.0:
        raise ValueError(f"region_dead_zone must be in [0, 1), got {region_dead_zone!r}")
    n = task.problem.num_blocks
    members, mptr, slots, sptr = [], [0], [], [0]
    block_group = -np.ones(n, dtype=np.int64)
    for gi, g in enumerate(task.goals):
        members.extend(g.block_ids)
        mptr.append(len(members))
        slots.extend(np.asarray(g.slots, dtype=np.float64).reshape(-1, 3))
        sptr.append(len(slots))
        block_group[list(g.block_ids)] = gi
    if detours is None:
        detours = no_detours(len(slots))
    elif len(detours.slot_field) != len(slots):
        raise ValueError(f"detour fields for {len(detours.slot_field)} slots, the goals have {len(slots)}")
    period = np.array([2 * math.pi / b.symmetry for b in task.problem.blocks])
    return GoalArrays(
        members=np.asarray(members, dtype=np.int64),
        member_ptr=np.asarray(mptr, dtype=np.int64),
        slots=np.asarray(slots, dtype=np.float64).reshape(-1, 3),
        slot_ptr=np.asarray(sptr, dtype=np.int64),
        unlimited=np.array([g.unlimited for g in task.goals], dtype=np.bool_),
        weights=np.array([g.weights for g in task.goals], dtype=np.float64).reshape(-1, 3),
        tolerance=np.array([g.tolerance for g in task.goals], dtype=np.float64),
        period=period,
        block_group=block_group,
        dead_zone=np.array([region_dead_zone * g.tolerance if g.unlimited and len(g.block_ids) > 1 else 0.0
                            for g in task.goals], dtype=np.float64),
        detour_slot=detours.slot_field,
        detour_fields=detours.fields,
        detour_grid=detours.grid,
        detour_zero=detours.zero,
    )


# --------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def pose_distance(x, y, th, gx, gy, gth, w0, w1, w2, period):
    """Weighted Euclidean distance of a pose to a goal pose, angle wrapped to symmetry
    (:func:`~rearrange_drake.core.geometry.wrap_angle`)."""
    dx = x - gx
    dy = y - gy
    dt = wrap_angle_kernel(th - gth, period)
    return math.sqrt(w0 * dx * dx + w1 * dy * dy + w2 * dt * dt)


@njit(cache=True, inline="always")
def _excess(ga, f, x, y):
    """Bilinear read of detour field ``f`` at (x, y), clamped to the grid; 0 without reading
    the field where its coarse mask says every node around is 0. (Scalar indexing only: no
    array views, whose reference counting would cost more than the read.)"""
    ny = ga.detour_fields.shape[0]
    nx = ga.detour_fields.shape[1]
    u = min(max((x - ga.detour_grid[0]) / ga.detour_grid[2], 0.0), nx - 1.000001)
    v = min(max((y - ga.detour_grid[1]) / ga.detour_grid[2], 0.0), ny - 1.000001)
    i = int(u)
    j = int(v)
    if ga.detour_zero[j // DETOUR_COARSE, i // DETOUR_COARSE, f]:
        return 0.0
    a = u - i
    b = v - j
    return ((1.0 - a) * (1.0 - b) * ga.detour_fields[j, i, f] + a * (1.0 - b) * ga.detour_fields[j, i + 1, f]
            + (1.0 - a) * b * ga.detour_fields[j + 1, i, f] + a * b * ga.detour_fields[j + 1, i + 1, f])


@njit(cache=True, inline="always")
def slot_distance(ga, k, x, y, th, w0, w1, w2, period):
    """:func:`pose_distance` of a pose to slot ``k`` of ``ga``, around other letters where the
    slot has a detour field and something is in the way (the straight distance plus the field's
    excess, weighted by the mean of the position weights; :mod:`~rearrange_drake.core.detours`);
    exactly :func:`pose_distance` elsewhere."""
    f = ga.detour_slot[k]
    if f >= 0:
        e = _excess(ga, f, x, y)
        if e > 0.0:
            dx = x - ga.slots[k, 0]
            dy = y - ga.slots[k, 1]
            dt = wrap_angle_kernel(th - ga.slots[k, 2], period)
            p = math.sqrt(w0 * dx * dx + w1 * dy * dy) + math.sqrt(0.5 * (w0 + w1)) * e
            return math.sqrt(p * p + w2 * dt * dt)
    return pose_distance(x, y, th, ga.slots[k, 0], ga.slots[k, 1], ga.slots[k, 2], w0, w1, w2, period)


@njit(cache=True)
def hungarian(cost, assign):
    """Minimum-cost assignment of n rows to distinct columns of an n x m matrix, n <= m.

    Writes the column of each row into ``assign`` and returns the total cost
    (the shortest augmenting path method with potentials, O(n^2 m)).
    """
    n, m = cost.shape
    return hungarian_duals(cost, assign, np.zeros(n + 1), np.zeros(m + 1))


@njit(cache=True)
def hungarian_duals(cost, assign, u, v):
    """:func:`hungarian` that also leaves the optimal dual potentials in ``u`` (n + 1)
    and ``v`` (m + 1), 1-based: cost[i, j] - u[i+1] - v[j+1] >= 0, with equality on
    the assignment and v <= 0 (v < 0 only on assigned columns)."""
    n, m = cost.shape
    u[:] = 0.0
    v[:] = 0.0
    p = np.zeros(m + 1, dtype=np.int64)  # p[j]: row (1-based) matched to column j
    way = np.zeros(m + 1, dtype=np.int64)
    minv = np.empty(m + 1)
    used = np.empty(m + 1, dtype=np.bool_)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv[:] = _BIG
        used[:] = False
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = _BIG
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    cur = cost[i0 - 1, j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    for j in range(1, m + 1):
        if p[j] != 0:
            assign[p[j] - 1] = j - 1
    total = 0.0
    for i in range(n):  # summed in row order, as the incremental tracker does
        total += cost[i, assign[i]]
    return total


@njit(cache=True)
def _distance_matrix(state, ga, g):
    m0, m1 = ga.member_ptr[g], ga.member_ptr[g + 1]
    s0, s1 = ga.slot_ptr[g], ga.slot_ptr[g + 1]
    w = ga.weights[g]
    d = np.empty((m1 - m0, s1 - s0))
    for a in range(m1 - m0):
        b = ga.members[m0 + a]
        for k in range(s1 - s0):
            d[a, k] = slot_distance(ga, s0 + k, state[b, 0], state[b, 1], state[b, 2],
                                    w[0], w[1], w[2], ga.period[b])
    return d


@njit(cache=True)
def group_cost(state, ga, g):
    """Distance of group ``g`` (eq. 2 for unlimited groups, eq. 3 for assignments)."""
    d = _distance_matrix(state, ga, g)
    if ga.unlimited[g]:
        total = 0.0
        for a in range(d.shape[0]):
            total += max(0.0, d[a].min() - ga.dead_zone[g])
        return total
    assign = np.empty(d.shape[0], dtype=np.int64)
    return hungarian(d, assign)


@njit(cache=True)
def total_cost(state, ga):
    """Total distance to goal of a state (eq. 2 / eq. 4), summed over groups."""
    total = 0.0
    for g in range(len(ga.unlimited)):
        total += group_cost(state, ga, g)
    return total


@njit(cache=True)
def tracker_init(state, ga, bval, u, v, assign, gcost):
    """Start incremental cost tracking of ``state``; returns the total cost.

    ``bval`` (n): each block's distance to its current goal slot (less its group's dead
    zone, at least 0); ``u`` (M + G) and
    ``v`` (S + G): per-group dual potentials, ``assign`` (M): slot of each member
    (assignment groups), ``gcost`` (G): group costs. See :func:`tracker_update`.
    """
    total = 0.0
    for g in range(len(ga.unlimited)):
        gcost[g] = _group_full(state, ga, g, bval, u, v, assign)
        total += gcost[g]
    return total


@njit(cache=True)
def _group_full(state, ga, g, bval, u, v, assign):
    m0, m1 = ga.member_ptr[g], ga.member_ptr[g + 1]
    s0, s1 = ga.slot_ptr[g], ga.slot_ptr[g + 1]
    d = _distance_matrix(state, ga, g)
    total = 0.0
    if ga.unlimited[g]:
        for a in range(m1 - m0):
            bval[ga.members[m0 + a]] = max(0.0, d[a].min() - ga.dead_zone[g])
            total += bval[ga.members[m0 + a]]
        return total
    total = hungarian_duals(d, assign[m0:m1], u[m0 + g:m1 + g + 1], v[s0 + g:s1 + g + 1])
    for a in range(m1 - m0):
        bval[ga.members[m0 + a]] = d[a, assign[m0 + a]]
    return total


@njit(cache=True)
def tracker_update(state, ga, moved, bval, u, v, assign, gcost):
    """Update the tracked cost after the blocks flagged in ``moved`` moved (flags are
    cleared); returns the total cost, exactly as :func:`total_cost` would.

    Unlimited groups recompute only the moved blocks' nearest slots. Assignment
    groups keep the previous optimal assignment when it stays optimal: each moved
    row's potential is re-minimised and, if its assigned slot is still tight, the
    duals certify optimality; otherwise the group is solved again from scratch.
    """
    total = 0.0
    for g in range(len(ga.unlimited)):
        m0, m1 = ga.member_ptr[g], ga.member_ptr[g + 1]
        s0, s1 = ga.slot_ptr[g], ga.slot_ptr[g + 1]
        w = ga.weights[g]
        changed = False
        ok = True
        da = 0.0
        ra = 0.0
        for a in range(m1 - m0):
            b = ga.members[m0 + a]
            if not moved[b]:
                continue
            changed = True
            x, y, th, per = state[b, 0], state[b, 1], state[b, 2], ga.period[b]
            if ga.unlimited[g]:
                best = 1e300
                for k in range(s0, s1):
                    dk = slot_distance(ga, k, x, y, th, w[0], w[1], w[2], per)
                    if dk < best:
                        best = dk
                bval[b] = max(0.0, best - ga.dead_zone[g])
            elif ok:
                # reduced costs of this row against the fixed column potentials
                rmin = 1e300
                for k in range(s1 - s0):
                    sk = s0 + k
                    dk = slot_distance(ga, sk, x, y, th, w[0], w[1], w[2], per)
                    r = dk - v[s0 + g + 1 + k]
                    if r < rmin:
                        rmin = r
                    if k == assign[m0 + a]:
                        da = dk
                        ra = r
                if ra > rmin + 1e-12 * (1.0 + abs(rmin)):
                    ok = False
                else:
                    u[m0 + g + 1 + a] = rmin
                    bval[b] = da
        if changed:
            if ok:
                c = 0.0
                for a in range(m1 - m0):
                    c += bval[ga.members[m0 + a]]
                gcost[g] = c
            else:
                gcost[g] = _group_full(state, ga, g, bval, u, v, assign)
        total += gcost[g]
    for b in range(state.shape[0]):
        moved[b] = False
    return total


@njit(cache=True)
def block_status(state, ga, at_goal, target):
    """Per block: at goal (bool) and the goal pose it is steered to (the cost-minimising
    assignment). Unconstrained blocks are reported at goal with target = own pose.
    Returns the number of constrained blocks at goal (a maximum matching within
    tolerance for assignment groups)."""
    n = state.shape[0]
    for b in range(n):
        at_goal[b] = True
        target[b, 0] = state[b, 0]
        target[b, 1] = state[b, 1]
        target[b, 2] = state[b, 2]
    count = 0
    for g in range(len(ga.unlimited)):
        m0 = ga.member_ptr[g]
        s0 = ga.slot_ptr[g]
        d = _distance_matrix(state, ga, g)
        nm = d.shape[0]
        tol = ga.tolerance[g]
        if ga.unlimited[g]:
            for a in range(nm):
                k = np.argmin(d[a])
                b = ga.members[m0 + a]
                at_goal[b] = d[a, k] <= tol
                target[b] = ga.slots[s0 + k]
                if at_goal[b]:
                    count += 1
        else:
            assign = np.empty(nm, dtype=np.int64)
            hungarian(d, assign)
            for a in range(nm):
                target[ga.members[m0 + a]] = ga.slots[s0 + assign[a]]
            # maximum number within tolerance at once: assignment on the indicator matrix
            ind = np.empty_like(d)
            for a in range(nm):
                for k in range(d.shape[1]):
                    ind[a, k] = 0.0 if d[a, k] <= tol else 1.0
            hungarian(ind, assign)
            for a in range(nm):
                b = ga.members[m0 + a]
                at_goal[b] = ind[a, assign[a]] == 0.0
                if at_goal[b]:
                    count += 1
    return count


@njit(cache=True)
def count_at_goal(state, ga):
    """Number of constrained blocks at goal."""
    n = state.shape[0]
    at_goal = np.empty(n, dtype=np.bool_)
    target = np.empty((n, 3))
    return block_status(state, ga, at_goal, target)


@njit(cache=True)
def total_cost_batch(states, ga):
    """Total distance of each state in a (B, n, 3) batch."""
    out = np.empty(states.shape[0])
    for i in range(states.shape[0]):
        out[i] = total_cost(states[i], ga)
    return out


@njit(cache=True)
def count_at_goal_batch(states, ga):
    """Blocks at goal for each state in a (B, n, 3) batch."""
    out = np.empty(states.shape[0], dtype=np.int64)
    for i in range(states.shape[0]):
        out[i] = count_at_goal(states[i], ga)
    return out


# --------------------------------------------------------------------------- Python API
class Goals:
    """Distance functions of one task, evaluated on single states or batches.

    All methods accept an (n, 3) state or a (B, n, 3) batch of states (x, y in length
    units, theta in radians). ``region_dead_zone``: see :func:`goal_arrays` (changes the
    cost only). ``detour_shapes``: the task's letter-like goals
    (:func:`~rearrange_drake.core.planning.shapes.goal_shapes`) whose slots' distances go
    around each other (:func:`~rearrange_drake.core.detours.detour_fields`; None: straight).
    """

    def __init__(self, task: Task, *, region_dead_zone: float = 0.0, detour_shapes=None):
        self.task = task
        detours = None if detour_shapes is None else detour_fields(task, detour_shapes)
        self.arrays = goal_arrays(task, region_dead_zone=region_dead_zone, detours=detours)
        self.num_constrained = int(np.sum(self.arrays.block_group >= 0))

    def cost(self, states: np.ndarray) -> float | np.ndarray:
        """Total distance to goal (a float, or a (B,) array for a batch)."""
        s = np.ascontiguousarray(states, dtype=np.float64)
        if s.ndim == 3:
            return total_cost_batch(s, self.arrays)
        return float(total_cost(s, self.arrays))

    def num_at_goal(self, states: np.ndarray) -> int | np.ndarray:
        """Number of constrained blocks within tolerance of a goal (int or (B,) array)."""
        s = np.ascontiguousarray(states, dtype=np.float64)
        if s.ndim == 3:
            return count_at_goal_batch(s, self.arrays)
        return int(count_at_goal(s, self.arrays))

    def status(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(at_goal mask (n,), target goal pose of each block (n, 3))."""
        s = np.ascontiguousarray(state, dtype=np.float64)
        at_goal = np.empty(len(s), dtype=np.bool_)
        target = np.empty((len(s), 3))
        block_status(s, self.arrays, at_goal, target)
        return at_goal, target

    def is_terminal(self, states: np.ndarray) -> bool | np.ndarray:
        """TERMINAL: every constrained block at goal at once."""
        return self.num_at_goal(states) == self.num_constrained

    def heading(self, block: int, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Where a greedy push of ``block`` at ``pose`` should head for its ``target`` slot
        (from :meth:`status`): the target itself, or with a detour field in the way a point
        down the detour's slope (the direction in which its distance falls fastest), as far
        away as the target."""
        ga = self.arrays
        if not ga.detour_fields.shape[2]:
            return target
        g = int(ga.block_group[block])
        if g < 0:
            return target
        s0, s1 = int(ga.slot_ptr[g]), int(ga.slot_ptr[g + 1])
        k = s0 + int(np.argmin(np.hypot(ga.slots[s0:s1, 0] - target[0], ga.slots[s0:s1, 1] - target[1])))
        f = int(ga.detour_slot[k])
        if f < 0:
            return target
        x, y = float(pose[0]), float(pose[1])
        h = 0.5 * float(ga.detour_grid[2])
        if max(_excess(ga, f, x + dx, y + dy) for dx in (-h, h) for dy in (-h, h)) <= 0.0:
            return target

        def dist(px, py):
            return math.hypot(px - ga.slots[k, 0], py - ga.slots[k, 1]) + _excess(ga, f, px, py)

        gx = (dist(x + h, y) - dist(x - h, y)) / (2 * h)
        gy = (dist(x, y + h) - dist(x, y - h)) / (2 * h)
        norm = math.hypot(gx, gy)
        if norm < 1e-12:
            return target
        reach = math.hypot(target[0] - x, target[1] - y)
        out = np.array(target, dtype=np.float64)
        out[0], out[1] = x - gx / norm * reach, y - gy / norm * reach
        return out


def balanced_task(task: Task) -> Task:
    """``task`` with every goal group whose several slots each take any number of blocks
    (``capacity: unlimited``) turned into a linear assignment over ceil(blocks / slots) copies
    of each slot: no slot takes more than its share of the group's blocks. Its TERMINAL states
    are TERMINAL for ``task`` too (each block within tolerance of some slot)."""
    groups = []
    for g in task.goals:
        slots = np.asarray(g.slots, dtype=np.float64).reshape(-1, 3)
        if g.unlimited and len(slots) > 1:
            share = -(-len(g.block_ids) // len(slots))
            g = replace(g, slots=np.repeat(slots, share, axis=0), unlimited=False)
        groups.append(g)
    return replace(task, goals=tuple(groups))


class SearchGoals(Goals):
    """What a planner's search steers by where it differs from ``task``'s own goals: with
    ``balanced`` (``region_capacity: balanced``) the cost and each block's status and target
    are those of :func:`balanced_task` (a block nearest to a region already holding its share
    heads for another); with ``region_dead_zone`` the cost has that dead zone
    (:func:`goal_arrays`). :meth:`num_at_goal` and :meth:`is_terminal` are ``task``'s own (what
    counts as solved), and so is ``own``'s cost. ``detour_shapes``: the search's distances go
    around those letters (:class:`Goals`)."""

    def __init__(self, task: Task, *, balanced: bool = False, region_dead_zone: float = 0.0, detour_shapes=None):
        super().__init__(balanced_task(task) if balanced else task, region_dead_zone=region_dead_zone,
                         detour_shapes=detour_shapes)
        self.own = Goals(task)

    def num_at_goal(self, states: np.ndarray) -> int | np.ndarray:
        """Number of constrained blocks within tolerance of a goal of the task's own goals."""
        return self.own.num_at_goal(states)


class BalancedGoals(SearchGoals):
    """:class:`SearchGoals` with ``balanced`` (the planner's goals with ``region_capacity: balanced``)."""

    def __init__(self, task: Task):
        super().__init__(task, balanced=True)
