"""Push motion: the joint trajectories the :class:`~.push_controller.PushController` follows.

A push is planned as one joint-space :class:`PushTrajectory` from the current commanded
posture: approach (to above the pre-push pose at the safe height), descend (to the push
height), dwell, push (straight along the push direction), settle (dwell), lift (to the safe
height) and, optionally, home. Waypoints come from Drake's InverseKinematics
(:func:`rearrange_drake.robot.arm_model.SolvePusherIK`) on a plant holding only the arm:

- straight tip lines (descend, push, lift) are dense chains of IK knots, one every
  ``knot_spacing_m``, each seeded by the previous one, so the fence tip follows the line to
  well under a millimetre; they are timed by a trapezoidal speed profile
  (:func:`TrapezoidalTimes`);
- transits (approach: straight from where the arm is, after the previous push's lift, to
  above the next pre-push pose; home) are straight joint-space moves timed by a trapezoidal
  profile within ``joint_speed_fraction`` of the arm's joint velocity limits and
  ``joint_accel_fraction`` of its acceleration limits
  (:data:`~rearrange_drake.robot.arm_model.VELOCITY_LIMITS_RAD_PER_S`,
  :data:`~rearrange_drake.robot.arm_model.ACCELERATION_LIMITS_RAD_PER_S2`;
  :func:`JointTrapezoidMove`), no faster on average than ``transit_speed_m_per_s`` at the
  tip, and checked by forward kinematics to stay above the safe height less
  ``transit_dip_m``, through checked via points above the path where it would dip
  (:data:`TRANSIT_VIA_RISES_M`).

The knots are joined by Drake's ``PiecewisePolynomial.FirstOrderHold`` (linear interpolation
between knots, constant before the first and after the last one); the named phases are kept
alongside. Planning failures raise :class:`PushPlanError` with the fault name the controller
reports (``unreachable``, ``off_table``).

Settings are read from a :class:`~.push_controller.PushControllerParams` (SI units).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.trajectories import PiecewisePolynomial

from .. import arm_model as am

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

    from .push_controller import PushControllerParams

PHASES = ("approach", "descend", "dwell", "push", "settle", "lift", "home", "hold")
"""Phase names a PushTrajectory may hold (``hold``: a short stop when nothing else can be planned)."""

MIN_KNOT_INTERVAL_S = 1e-9
"""Knots closer in time than this to the previous one are dropped (breaks must increase)."""

TRANSIT_VIA_RISES_M = (0.05, 0.10, 0.20, 0.40)
"""Heights above the higher end of a transit at which :meth:`PushMotionPlanner.transit` tries its
via points, in order, when the direct joint-space move would dip. Before every leg was checked,
one unchecked 5 cm via point took the fence down to 22-39 mm below the table top, through the
blocks, on 16 of 244 approaches of two Sorting-32 run logs (``benchmarks/closed_loop.md``)."""

MAX_KNOT_STEP_RAD = 0.2
"""The most any joint may turn between two IK knots of a straight tip line (``knot_spacing_m``
apart, 5 mm by default; replanning five Sorting-32 runs' pushes with ``benchmarks/ik_continuity.py``,
a continuous line turns a joint at most 0.038 rad per knot). More means the IK left the arm's
branch (e.g. joint 7 at its limit, solved again on the other side): between those two knots the arm would sweep the fence
through the blocks at several metres per second, so the line is refused (``unreachable``)."""

JOINT_LIMIT_MARGIN_RAD = 0.1
"""How close (rad) a descent, push or lift knot may bring any joint to its position limit.
An IK solution on a limit is clamped there (the line no longer follows the tip's path
exactly), and the push then ends in a posture from which no transit keeps the fence above the
blocks: in a Sorting-32 run, push 21 ended with joint 7 on its 175 deg limit and the elbow
folded, and the next seven pushes, every one, had no safe transit from there (the IK, drawn
towards home, leaves that branch within 5 mm of any line out of it). Such a line is refused
(``unreachable``), so the other face pushes instead, or the planner replans without the push."""


class PushPlanError(Exception):
    """A push cannot be planned: ``fault`` (a :data:`~.push_controller.FAULTS` name) and a
    one-line ``detail`` for the controller's status."""

    def __init__(self, fault: str, detail: str):
        super().__init__(detail)
        self.fault, self.detail = fault, detail

    def __reduce__(self):  # survive a pickle round trip (e.g. out of a worker process)
        return type(self), (self.fault, self.detail), self.__dict__


@dataclass(frozen=True, eq=False)
class PushTrajectory:
    """Commanded joint positions over time, with named phases.

    ``positions``: a (7 x 1) first-order-hold PiecewisePolynomial (rad, time in s, the
    simulation's clock); ``phases``: ((name, t_start_s, t_end_s), ...) in time order;
    ``end_positions_rad``: the last knot (7,, read-only) exactly (evaluating the polynomial at
    its end time rounds), where the arm is held afterwards and the next plan starts.
    Immutable: copies share the polynomial, which must not be modified (this keeps the
    controller's abstract state, copied by Drake on every update, cheap to copy).
    """

    positions: PiecewisePolynomial
    phases: tuple[tuple[str, float, float], ...]
    end_positions_rad: np.ndarray

    def __copy__(self) -> "PushTrajectory":
        return self

    def __deepcopy__(self, memo) -> "PushTrajectory":
        return self

    @property
    def start_time_s(self) -> float:
        return self.positions.start_time()

    @property
    def end_time_s(self) -> float:
        return self.positions.end_time()

    def value(self, time_s: float) -> np.ndarray:
        """Joint positions (7,) at ``time_s``, held constant outside the trajectory's span."""
        return self.positions.value(time_s)[:, 0]

    def phase(self, time_s: float) -> str:
        """Name of the phase at ``time_s``: 'end' at or after the end, '' before the start."""
        for name, t0, t1 in self.phases:
            if t0 <= time_s < t1:
                return name
        return "end" if time_s >= self.end_time_s else ""

    def phase_interval(self, name: str) -> tuple[float, float] | None:
        """(start, end) times (s) of the first phase called ``name``, None if there is none."""
        for n, t0, t1 in self.phases:
            if n == name:
                return t0, t1
        return None

    def then(self, other: "PushTrajectory") -> "PushTrajectory":
        """This trajectory followed by ``other``, which must start when this one ends."""
        positions = copy.copy(self.positions)
        positions.ConcatenateInTime(other.positions)
        return PushTrajectory(positions, self.phases + other.phases, other.end_positions_rad)


def AssembleTrajectory(t0_s: float, q0: Sequence[float], pieces) -> PushTrajectory:
    """A PushTrajectory starting at ``q0`` (rad) at ``t0_s`` from ``pieces``:
    [(phase name, durations (k,) s after the piece's start, knots (k, 7) rad), ...], each
    piece starting where the previous one ended. Knots within MIN_KNOT_INTERVAL_S of their
    predecessor are dropped."""
    ts, qs, phases = [t0_s], [np.asarray(q0, float)], []
    t = t0_s
    for name, dts, knots in pieces:
        start = t
        for dt, q in zip(dts, knots):
            ts.append(start + float(dt))
            qs.append(np.asarray(q, float))
        t = ts[-1]
        phases.append((name, start, t))
    tt, qq = np.asarray(ts), np.asarray(qs)
    keep = np.concatenate([[True], np.diff(tt) > MIN_KNOT_INTERVAL_S])
    tt, qq = tt[keep], qq[keep]
    q_end = qq[-1].copy()
    q_end.setflags(write=False)
    return PushTrajectory(PiecewisePolynomial.FirstOrderHold(tt, qq.T), tuple(phases), q_end)


def JointTrapezoidMove(q0: Sequence[float], q1: Sequence[float], velocity_limits_rad_per_s: Sequence[float],
                       accel_limits_rad_per_s2: Sequence[float], *, min_duration_s: float = 0.0,
                       max_knot_interval_s: float = 0.02):
    """Straight joint-space move q0 -> q1 (rad), all joints in step: q = q0 + s(t) (q1 - q0)
    with a trapezoidal profile of s (accelerate, cruise, decelerate, at rest at both ends)
    whose every joint stays within ``velocity_limits_rad_per_s`` and
    ``accel_limits_rad_per_s2`` (7, > 0). The duration is the shortest these allow, or
    ``min_duration_s`` if longer (the cruise speed is then lowered, never the limits
    exceeded). Returns (durations (k,) s after the start, knots (k, 7) rad), q0 itself
    excluded, knots at most ``max_knot_interval_s`` apart: joined by linear interpolation,
    each segment's joint speed is the profile's mean over it, and successive segments'
    speeds differ by at most the acceleration limit times the time between their midpoints,
    so the interpolated trajectory respects both limits too."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    delta = np.abs(q1 - q0)
    if float(delta.max(initial=0.0)) < 1e-12:
        T = max(float(min_duration_s), MIN_KNOT_INTERVAL_S * 10)
        return np.array([T]), q1[None, :].copy()
    moving = delta > 1e-12
    V = float(np.min(np.asarray(velocity_limits_rad_per_s, float)[moving] / delta[moving]))  # ds/dt limit
    A = float(np.min(np.asarray(accel_limits_rad_per_s2, float)[moving] / delta[moving]))  # d2s/dt2 limit
    T_fast = 1.0 / V + V / A if V * V / A < 1.0 else 2.0 * math.sqrt(1.0 / A)
    T = max(T_fast, float(min_duration_s))
    if T > T_fast:  # slower: the cruise speed v with T = 1 / v + v / A (the smaller root)
        V = 0.5 * (A * T - math.sqrt(max(A * A * T * T - 4.0 * A, 0.0)))
    v_peak = min(V, math.sqrt(A))  # a triangle profile peaks at sqrt(A) (s from 0 to 1)
    t_acc = v_peak / A
    s_acc = 0.5 * A * t_acc ** 2

    def s_at(t: float) -> float:
        if t <= t_acc:
            return 0.5 * A * t * t
        if t >= T - t_acc:
            return 1.0 - 0.5 * A * (T - t) ** 2
        return s_acc + v_peak * (t - t_acc)

    k = max(4, int(math.ceil(T / max_knot_interval_s)))
    ts = np.linspace(0.0, T, k + 1)[1:]
    s = np.array([s_at(t) for t in ts])
    s[-1] = 1.0
    return ts, q0 + s[:, None] * (q1 - q0)


def JointRateScale(ts, qs, velocity_limits_rad_per_s, accel_limits_rad_per_s2) -> float:
    """The factor k >= 1 by which the times ``ts`` (k,) s of knots ``qs`` (k, 7) rad, at rest
    before the first and after the last and joined linearly, must be stretched so that every
    segment's joint speed and every change of speed between segments (over the time between
    their midpoints) stays within the limits (speeds scale as 1/k, accelerations as 1/k^2)."""
    ts, qs = np.asarray(ts, float), np.asarray(qs, float)
    h = np.diff(ts)
    if len(h) == 0 or np.any(h <= 0):
        return 1.0
    v = np.diff(qs, axis=0) / h[:, None]
    vz = np.vstack([np.zeros(qs.shape[1]), v, np.zeros(qs.shape[1])])
    mid = np.concatenate([[ts[0]], 0.5 * (ts[:-1] + ts[1:]), [ts[-1]]])
    a = np.diff(vz, axis=0) / np.diff(mid)[:, None]
    rv = float(np.max(np.abs(v) / np.asarray(velocity_limits_rad_per_s)))
    ra = float(np.max(np.abs(a) / np.asarray(accel_limits_rad_per_s2)))
    return max(1.0, rv, math.sqrt(ra))


def TrapezoidalTimes(length_m: float, speed_m_per_s: float, accel_m_per_s2: float):
    """Time (s) at which a trapezoidal speed profile (accelerate at ``accel_m_per_s2`` to
    ``speed_m_per_s`` or as far as half the length allows, cruise, decelerate to rest)
    reaches arc length s along a path of ``length_m``: returns ``time_at(s)``."""
    L, a = float(length_m), float(accel_m_per_s2)
    speed = float(speed_m_per_s)
    d_acc = min(speed ** 2 / (2 * a), L / 2)
    v_peak = math.sqrt(2 * a * d_acc)
    t_acc = v_peak / a
    t_total = 2 * t_acc + (L - 2 * d_acc) / v_peak if v_peak > 0 else 0.0

    def time_at(s: float) -> float:
        if s <= d_acc:
            return math.sqrt(2 * s / a)
        if s <= L - d_acc:
            return t_acc + (s - d_acc) / v_peak
        return t_total - math.sqrt(max(2 * (L - s) / a, 0.0))

    return time_at


def CheckFenceOnTable(table_xy_bounds_m: Sequence[float] | None, start_xy_m: Sequence[float],
                      direction: Sequence[float], distance_m: float, *, fence_width_m: float,
                      fence_thickness_m: float) -> None:
    """Raise PushPlanError('off_table') if the fence (``fence_width_m`` across the unit
    ``direction``, ``fence_thickness_m`` along it, centred on the pusher centre) leaves the
    table (xmin, xmax, ymin, ymax) at the start or the end of the push; the path between
    is their convex hull, so checking both ends checks it all. None bounds: no check."""
    b = table_xy_bounds_m
    if b is None:
        return
    d = np.asarray(direction)
    nrm = np.array([-d[1], d[0]])
    hw, ht = fence_width_m / 2, fence_thickness_m / 2
    for c in (np.asarray(start_xy_m), np.asarray(start_xy_m) + distance_m * d):
        for sa in (-1, 1):
            for sb in (-1, 1):
                x, y = c + sa * ht * d + sb * hw * nrm
                if not (b[0] <= x <= b[1] and b[2] <= y <= b[3]):
                    raise PushPlanError("off_table", f"the fence would leave the table at "
                                        f"x={x:.3f} y={y:.3f} m (table x {b[0]:.3f}..{b[1]:.3f}, "
                                        f"y {b[2]:.3f}..{b[3]:.3f} m)")


def _yaw(X: "RigidTransform") -> float:
    R = X.rotation().matrix()
    return math.atan2(R[1, 0], R[0, 0])


class PushMotionPlanner:
    """Plans push trajectories on ``controller_plant``, a finalized plant holding only the
    arm at the station's base pose (:func:`~.push_controller.MakeArmControllerPlant`), with
    the settings ``params``. Holds its own plant context for IK and forward kinematics, so
    one planner must not be used from two threads at once."""

    def __init__(self, controller_plant: MultibodyPlant, params: "PushControllerParams"):
        self.params = params
        self.plant = controller_plant
        self._ctx = controller_plant.CreateDefaultContext()
        self._tip = controller_plant.GetFrameByName(am.PUSHER_TIP_FRAME)
        self.velocity_limits_rad_per_s = np.asarray(controller_plant.GetVelocityUpperLimits(), float)
        self.position_limits_rad = (np.asarray(controller_plant.GetPositionLowerLimits(), float),
                                    np.asarray(controller_plant.GetPositionUpperLimits(), float))
        self.accel_limits_rad_per_s2 = np.asarray(am.ACCELERATION_LIMITS_RAD_PER_S2, float)
        self.home_positions_rad = np.asarray(params.home_positions_rad, float)

    # ------------------------------------------------------------------ kinematics
    def tip_pose(self, q: Sequence[float]) -> "RigidTransform":
        """pusher_tip pose in the world for joint positions ``q`` (rad)."""
        self.plant.SetPositions(self._ctx, q)
        return self._tip.CalcPoseInWorld(self._ctx)

    def solve_ik(self, xyz_m: Sequence[float], yaw_rad: float, seed: Sequence[float], what: str) -> np.ndarray:
        """Joint positions (7,) putting pusher_tip at ``xyz_m`` facing ``yaw_rad``, drawn towards
        the home posture and seeded by ``seed``; PushPlanError('unreachable') naming ``what``."""
        q = am.SolvePusherIK(self.plant, xyz_m, yaw_rad, q_nominal=self.home_positions_rad, q_seed=seed,
                             context=self._ctx)
        if q is None:
            raise PushPlanError("unreachable", f"no IK solution for the {what} "
                                f"(tip at x={xyz_m[0]:.3f} y={xyz_m[1]:.3f} z={xyz_m[2]:.3f} m, "
                                f"yaw {math.degrees(yaw_rad):.0f} deg)")
        return q

    # ------------------------------------------------------------------ pieces
    def joint_move(self, q0, q1, min_duration_s: float = 0.0):
        """:func:`JointTrapezoidMove` within ``joint_speed_fraction`` of this arm's velocity
        limits and ``joint_accel_fraction`` of its acceleration limits."""
        p = self.params
        return JointTrapezoidMove(q0, q1, p.joint_speed_fraction * self.velocity_limits_rad_per_s,
                                  p.joint_accel_fraction * self.accel_limits_rad_per_s2,
                                  min_duration_s=min_duration_s)

    def transit(self, q0, q1, speed_m_per_s: float):
        """Joint-space transit q0 -> q1 (durations, knots), each leg lasting at least the tip's
        straight-line distance / ``speed_m_per_s``. Every knot must keep the tip no lower than
        ``transit_dip_m`` below the lower of the end heights and the safe height. Where the
        direct move dips below that, the first of these that stays above is taken, at each
        rise of :data:`TRANSIT_VIA_RISES_M` above the higher end: a via point midway; up above
        the start, across, down above the end; the same through the home posture. Raises
        PushPlanError('unreachable') if none does."""
        p0, p1 = self.tip_pose(q0).translation(), self.tip_pose(q1).translation()
        floor = min(p0[2], p1[2], self.params.safe_height_m) - self.params.transit_dip_m
        yaw0, yaw1 = _yaw(self.tip_pose(q0)), _yaw(self.tip_pose(q1))
        top = max(p0[2], p1[2])
        mid = 0.5 * (p0 + p1)
        # via points as (tip xyz, yaw, IK seed), None for the home posture; the direct move first
        candidates = [[]]
        candidates += [[(np.r_[mid[:2], top + r], yaw1, q1)] for r in TRANSIT_VIA_RISES_M]
        for home in (False, True):
            candidates += [[(p0 + [0.0, 0.0, r], yaw0, q0)] + ([None] if home else []) + [(p1 + [0.0, 0.0, r], yaw1, q1)]
                           for r in TRANSIT_VIA_RISES_M]
        for vias in candidates:
            try:
                way = [q0] + [self.home_positions_rad if v is None else self.solve_ik(*v, "transit via point")
                              for v in vias] + [q1]
            except PushPlanError:
                continue
            legs = [self.joint_move(a, b, float(np.linalg.norm(self.tip_pose(b).translation()
                                                                - self.tip_pose(a).translation())) / speed_m_per_s)
                    for a, b in zip(way[:-1], way[1:])]
            if min(self._lowest_tip(k) for _, k in legs) >= floor:
                t, dts = 0.0, []
                for d, _ in legs:
                    dts.append(t + d)
                    t += d[-1]
                return np.concatenate(dts), np.vstack([k for _, k in legs])
        raise PushPlanError("unreachable", f"no transit from x={p0[0]:.3f} y={p0[1]:.3f} to x={p1[0]:.3f} "
                            f"y={p1[1]:.3f} m keeps the fence above {floor:.3f} m")

    def _lowest_tip(self, knots) -> float:
        """The lowest tip height (m) over joint-space ``knots``."""
        return min(self.tip_pose(q).translation()[2] for q in knots)

    def line(self, q_start, p0, p1, yaw_rad: float, speed_m_per_s: float, what: str,
             accel_m_per_s2: float | None = None, joint_limited: bool = False):
        """Straight tip line p0 -> p1 (m) at constant yaw: (durations, knots) with an IK knot
        every ``knot_spacing_m`` (each seeded by the previous, the first by ``q_start``),
        timed by :func:`TrapezoidalTimes` (``accel_m_per_s2``, default the params', cruise
        ``speed_m_per_s``). ``joint_limited``: slowed down uniformly, if needed, so that the
        knots' joint speeds and accelerations stay within the transits' limits (near full reach a
        small tip motion needs a large elbow motion)."""
        L = float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))
        if L < 1e-9:  # nothing to travel (a zero-length push, a lift from the safe height):
            # one knot at the start posture, which is already at p0 = p1
            return np.array([1e-3]), np.asarray(q_start, dtype=float)[None, :].copy()
        n = max(1, int(math.ceil(L / self.params.knot_spacing_m)))
        time_at = TrapezoidalTimes(L, speed_m_per_s, accel_m_per_s2 or self.params.accel_m_per_s2)
        q, ts, qs = np.asarray(q_start), [], []
        for k in range(1, n + 1):
            s = L * k / n
            p = np.asarray(p0) + (np.asarray(p1) - np.asarray(p0)) * (s / L)
            q_prev, q = q, self.solve_ik(p, yaw_rad, q, what)
            step = np.abs(q - q_prev)
            if step.max() > MAX_KNOT_STEP_RAD:
                j = int(np.argmax(step))
                raise PushPlanError("unreachable", f"the {what} line leaves the arm's IK branch at "
                                    f"x={p[0]:.3f} y={p[1]:.3f} z={p[2]:.3f} m (joint {j + 1} would turn "
                                    f"{step[j]:.2f} rad in {L / n * 1e3:.1f} mm)")
            ts.append(time_at(s))
            qs.append(q)
        ts, qs = np.asarray(ts), np.asarray(qs)
        if joint_limited:
            p = self.params
            ts = ts * JointRateScale(np.concatenate([[0.0], ts]), np.vstack([q_start, qs]),
                                     p.joint_speed_fraction * self.velocity_limits_rad_per_s,
                                     p.joint_accel_fraction * self.accel_limits_rad_per_s2)
        return ts, qs

    # ------------------------------------------------------------------ plans
    def check_table(self, start_xy_m, direction, distance_m: float) -> None:
        """:func:`CheckFenceOnTable` with this planner's table bounds and fence size."""
        p = self.params
        CheckFenceOnTable(p.table_xy_bounds_m, start_xy_m, direction, distance_m,
                          fence_width_m=p.fence_width_m, fence_thickness_m=p.fence_thickness_m)

    def plan_push(self, t0_s: float, q_now, start_xy_m, direction, distance_m: float) -> PushTrajectory:
        """The push trajectory from ``q_now`` at ``t0_s``: approach, descend, dwell, push,
        settle, lift, and home if ``return_home``. ``start_xy_m``: pusher centre at the
        pre-push pose; ``direction``: unit push direction. Raises PushPlanError.

        The fence is symmetric, so either of its faces can push: the planner takes the one
        (pusher_tip yaw = push yaw, or push yaw + pi with the tip frame on the far face)
        whose pre-push posture is nearer the current one in joint time (the joint-space
        transit's duration), which halves the worst joint 7 swing, or the other one where the
        first's descent, push or lift would leave the arm's IK branch (:data:`MAX_KNOT_STEP_RAD`)
        or no transit to it stays above the safe height (:meth:`transit`); ``unreachable`` if
        neither face can push."""
        p = self.params
        d = np.asarray(direction, float)
        yaw = math.atan2(d[1], d[0])
        face0 = np.asarray(start_xy_m, float) + p.fence_thickness_m / 2 * d
        options, err = [], None
        for flip in (False, True):
            tip0 = face0 - (p.fence_thickness_m * d if flip else 0.0)
            above = np.array([tip0[0], tip0[1], p.safe_height_m])
            y = yaw + (math.pi if flip else 0.0)
            try:
                qa = self.solve_ik(above, y, q_now, "pre-push pose at safe height")
            except PushPlanError as e:
                err = e
                continue
            options.append((float(self.joint_move(q_now, qa)[0][-1]), flip, tip0, y, qa))  # transit time (s)
        # the face with the quicker transit first; the other if the first's lines leave its IK
        # branch or no transit to it stays above the safe height
        for _, _, tip0, yaw, q_above in sorted(options, key=lambda o: (o[0], o[1])):
            try:
                lines = self._push_lines(tip0, yaw, q_above, d, distance_m)
                approach = self.transit(q_now, q_above, p.transit_speed_m_per_s)
            except PushPlanError as e:
                err = e
                continue
            break
        else:
            raise err
        (above, dt_desc, q_desc), (dt_push, q_push), (dt_lift, q_lift) = lines
        pieces = [("approach",) + approach]
        pieces.append(("descend", dt_desc, q_desc))
        pieces.append(("dwell", np.array([p.dwell_s]), q_desc[-1:].copy()))
        pieces.append(("push", dt_push, q_push))
        pieces.append(("settle", np.array([p.settle_s]), q_push[-1:].copy()))  # stop before lifting
        pieces.append(("lift", dt_lift, q_lift))
        if p.return_home:
            pieces.append(("home",) + self.transit(q_lift[-1], self.home_positions_rad, p.transit_speed_m_per_s))
        return AssembleTrajectory(t0_s, q_now, pieces)

    def _push_lines(self, tip0, yaw, q_above, d, distance_m: float):
        """Descent, push and lift lines for the fence tip starting at ``tip0`` (xy, m) facing
        ``yaw``: ((above, durations, knots), (durations, knots), (durations, knots))."""
        p = self.params
        tip1 = tip0 + distance_m * d
        above = np.array([tip0[0], tip0[1], p.safe_height_m])
        down = np.array([tip0[0], tip0[1], p.push_height_m])
        end = np.array([tip1[0], tip1[1], p.push_height_m])
        end_up = np.array([tip1[0], tip1[1], p.safe_height_m])
        dt_desc, q_desc = self.line(q_above, above, down, yaw, p.descent_speed_m_per_s, "descent",
                                    p.vertical_accel_m_per_s2, joint_limited=True)
        dt_push, q_push = self.line(q_desc[-1], down, end, yaw, p.speed_m_per_s, "push")
        dt_lift, q_lift = self.line(q_push[-1], end, end_up, yaw, p.lift_speed_m_per_s, "lift",
                                    p.vertical_accel_m_per_s2, joint_limited=True)
        for what, knots in (("descent", np.vstack([q_above, q_desc])), ("push", q_push), ("lift", q_lift)):
            self.check_limit_margin(knots, what)
        return (above, dt_desc, q_desc), (dt_push, q_push), (dt_lift, q_lift)

    def check_limit_margin(self, knots, what: str) -> None:
        """PushPlanError('unreachable') if a knot brings a joint within
        :data:`JOINT_LIMIT_MARGIN_RAD` of its position limit."""
        lo, hi = self.position_limits_rad
        knots = np.atleast_2d(np.asarray(knots, dtype=float))
        room = np.minimum(knots - lo, hi - knots)
        k, j = np.unravel_index(int(np.argmin(room)), room.shape)
        if room[k, j] < JOINT_LIMIT_MARGIN_RAD:
            raise PushPlanError("unreachable", f"the {what} line takes joint {j + 1} within {max(room[k, j], 0.0):.3f} rad "
                                f"of its limit (at {knots[k, j]:.3f} rad; margin {JOINT_LIMIT_MARGIN_RAD} rad)")

    def plan_lift_and_home(self, t0_s: float, q_now, then_home: bool) -> PushTrajectory:
        """Lift straight up to the safe height from ``q_now`` at ``t0_s`` (skipped if IK fails),
        then go home if ``then_home``; a 0.05 s hold if neither is possible."""
        p = self.params
        X = self.tip_pose(q_now)
        pos = X.translation()
        up = np.array([pos[0], pos[1], max(p.safe_height_m, pos[2])])
        pieces = []
        try:
            dt, q = self.line(q_now, pos, up, _yaw(X), p.lift_speed_m_per_s, "lift", p.vertical_accel_m_per_s2,
                              joint_limited=True)
            pieces.append(("lift", dt, q))
            q_up = q[-1]
        except PushPlanError:
            q_up = np.asarray(q_now)
        if then_home:
            pieces.append(("home",) + self.transit(q_up, self.home_positions_rad, p.transit_speed_m_per_s))
        if not pieces:
            pieces.append(("hold", np.array([0.05]), np.asarray(q_now)[None, :]))
        return AssembleTrajectory(t0_s, q_now, pieces)

    def plan_back_off_retry(self, t0_s: float, q_now, start_xy_m, direction, distance_m: float):
        """After the fence landed on something: lift from ``q_now`` at ``t0_s``, then push
        again from ``back_off_m`` further back against the unit ``direction`` with the same
        end point. Returns (new start_xy_m (2,), new distance_m, trajectory); raises
        PushPlanError (off_table, unreachable) if the backed-off push cannot be planned."""
        d = np.asarray(direction, float)
        start = np.asarray(start_xy_m, float) - self.params.back_off_m * d
        distance = distance_m + self.params.back_off_m
        self.check_table(start, d, distance)
        lift = self.plan_lift_and_home(t0_s, q_now, False)
        again = self.plan_push(lift.end_time_s, lift.end_positions_rad, start, d, distance)
        return start, distance, lift.then(again)


__all__ = ["AssembleTrajectory", "CheckFenceOnTable", "MAX_KNOT_STEP_RAD", "MIN_KNOT_INTERVAL_S", "PHASES", "PushMotionPlanner",
           "JOINT_LIMIT_MARGIN_RAD", "JointRateScale", "JointTrapezoidMove", "TRANSIT_VIA_RISES_M", "PushPlanError", "PushTrajectory", "TrapezoidalTimes"]
