"""PushController: drives the arm's fence through one straight push at a time.

A push (:class:`PushCommand`, world frame, SI) is executed as: move above the pre-push
pose at the safe height, descend to the push height, push in a straight line at the set
speed, lift, and retreat to the home posture. Waypoints come from Drake's
InverseKinematics on a controller plant holding only the arm (:func:`MakeArmControllerPlant`);
the straight push is a dense chain of IK knots (every ``knot_spacing_m``, each seeded by the
previous one), so the fence tip follows the line to well under a millimetre; transit moves
interpolate in joint space with smooth (zero end-velocity) time scaling and are checked by
forward kinematics to stay above the safe height.

Faults are handled and reported in :class:`PushStatus` (mode ``aborted``, ``fault``):

- ``invalid_command``: zero direction or a negative / non-finite distance.
- ``internal``: any other error inside the controller's update (reported, not raised).
- ``off_table``: the fence's swept path (start to end, its full width and thickness) leaves
  the table rectangle: rejected before any motion.
- ``unreachable``: IK finds no joint positions for a waypoint: aborted before any motion.
- ``fence_on_block``: during the descent the fence stops on something (measured fence
  height above the commanded one by more than ``landing_threshold_m``, or, when the
  ``contact_results`` input is connected and ``fence_geometry_ids`` are given, a fence
  contact whose force is mostly vertical, like the paper's linear potentiometer; side
  contacts with a neighbouring block do not count): lift, back off ``back_off_m`` (3 mm) against the push direction keeping the push's
  end point, and retry, at most ``max_retries`` (3) times; then lift, go home and abort.

The controller never raises during a simulation: a fault ends the push and the controller
waits for the next command (a command is taken when its ``id`` differs from the last one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from .. import arm_model as am

MODES = ("idle", "busy", "done", "aborted")
FAULTS = ("", "unreachable", "fence_on_block", "off_table", "invalid_command", "internal")


@dataclass(frozen=True)
class PushCommand:
    """One straight push in the world frame (SI).

    ``start_xy_m``: the pusher's centre at the pre-push pose (as in plans: the fence's
    pushing face is ``thickness / 2`` ahead of it); ``direction``: unit push direction
    (normalised on use); ``distance_m``: pusher travel. ``id`` >= 0 identifies the push; the
    controller starts a push when it sees an id different from the last one it took.
    """

    id: int = -1
    start_xy_m: tuple = (0.0, 0.0)
    direction: tuple = (1.0, 0.0)
    distance_m: float = 0.0


NO_COMMAND = PushCommand()


@dataclass(frozen=True)
class PushStatus:
    """The controller's status: ``mode`` in idle | busy | done | aborted (of the last push
    taken), ``pushes_done`` completed pushes, ``pushes_aborted``, ``last_push_id``, ``fault``
    ('' or unreachable | fence_on_block | off_table | invalid_command | internal) with a
    one-line ``detail``, and the number of descent ``retries`` used by the last push."""

    mode: str = "idle"
    pushes_done: int = 0
    pushes_aborted: int = 0
    last_push_id: int = -1
    fault: str = ""
    detail: str = ""
    retries: int = 0


@dataclass(frozen=True)
class PushControllerParams:
    """Motion settings (SI). ``table_xy_bounds_m`` = (xmin, xmax, ymin, ymax) of the table top,
    None: no off-table check. Heights are of the fence's bottom edge above the table (z=0)."""

    speed_m_per_s: float = 0.15
    transit_speed_m_per_s: float = 0.3
    descent_speed_m_per_s: float = 0.15
    push_height_m: float = 0.003
    safe_height_m: float = 0.06
    fence_width_m: float = am.DEFAULT_FENCE_WIDTH_M
    fence_thickness_m: float = am.DEFAULT_FENCE_THICKNESS_M
    table_xy_bounds_m: tuple | None = None
    home_positions_rad: tuple = tuple(am.DEFAULT_HOME_POSITIONS_RAD)
    return_home: bool = True
    joint_speed_fraction: float = 0.8
    accel_m_per_s2: float = 1.5
    knot_spacing_m: float = 0.005
    dwell_s: float = 0.1
    back_off_m: float = 0.003
    max_retries: int = 3
    landing_threshold_m: float = 0.005
    landing_force_n: float = 0.5
    control_period_s: float = 0.005

    @staticmethod
    def from_scenario(scenario: Any, **overrides) -> "PushControllerParams":
        """Settings from a Scenario (``pusher``, ``arm.home_positions_rad``; fence size as in
        :func:`rearrange_drake.robot.arm_model.fence_dimensions`), then ``overrides``."""
        p = scenario.pusher
        dims = am.fence_dimensions(scenario)
        kw = dict(speed_m_per_s=p.speed_m_per_s, transit_speed_m_per_s=p.transit_speed_m_per_s,
                  push_height_m=p.push_height_m, safe_height_m=p.safe_height_m,
                  fence_width_m=dims["fence_width_m"], fence_thickness_m=dims["fence_thickness_m"])
        home = getattr(getattr(scenario, "arm", None), "home_positions_rad", None)
        if home:
            kw["home_positions_rad"] = tuple(home)
        kw.update(overrides)
        return PushControllerParams(**kw)


def MakeArmControllerPlant(*, scenario: Any = None, **arm_kwargs) -> MultibodyPlant:
    """A finalized continuous MultibodyPlant holding only the arm (no SceneGraph), welded
    at the same base pose as :func:`rearrange_drake.robot.arm_model.AddArm` would in the station."""
    plant = MultibodyPlant(0.0)
    am.AddArm(plant, scenario=scenario, **arm_kwargs)
    plant.Finalize()
    return plant


@dataclass
class _Trajectory:
    """Joint-space knots (times (N,), q (N, 7)) and named phases [(name, t0, t1)]."""

    t: np.ndarray
    q: np.ndarray
    phases: list = field(default_factory=list)

    def value(self, time: float) -> np.ndarray:
        if time <= self.t[0]:
            return self.q[0].copy()
        if time >= self.t[-1]:
            return self.q[-1].copy()
        i = int(np.searchsorted(self.t, time, side="right")) - 1
        s = (time - self.t[i]) / max(self.t[i + 1] - self.t[i], 1e-12)
        return (1 - s) * self.q[i] + s * self.q[i + 1]

    def phase(self, time: float) -> str:
        for name, t0, t1 in self.phases:
            if t0 <= time < t1:
                return name
        return "end" if time >= self.t[-1] else ""

    def phase_interval(self, name: str) -> tuple[float, float] | None:
        for n, t0, t1 in self.phases:
            if n == name:
                return t0, t1
        return None


@dataclass(frozen=True)
class _State:
    status: PushStatus = PushStatus()
    traj: _Trajectory | None = None
    hold_q: tuple = ()
    command: PushCommand | None = None
    start_xy_m: tuple = ()  # current (possibly backed-off) pusher centre start
    distance_m: float = 0.0
    attempt: int = 0
    final_mode: str = "done"
    final_fault: str = ""
    final_detail: str = ""


class _PlanError(Exception):
    def __init__(self, fault: str, detail: str):
        super().__init__(detail)
        self.fault, self.detail = fault, detail


class PushController(LeafSystem):
    """Executes :class:`PushCommand` s with the arm (see the module docstring).

    Input ports: ``push_command`` (abstract PushCommand; unconnected = none),
    ``iiwa.position_measured`` (7, rad), ``contact_results`` (abstract ContactResults,
    optional). Output ports: ``iiwa.position`` (7, rad, commanded), ``status`` (abstract
    PushStatus). ``controller_plant`` is an arm-only plant
    (:func:`MakeArmControllerPlant`) at the station's base pose; ``fence_geometry_ids`` the
    station's fence GeometryIds, used with ``contact_results`` to detect fence contact.
    """

    def __init__(self, controller_plant: MultibodyPlant, params: PushControllerParams | None = None,
                 *, fence_geometry_ids: Sequence[Any] = ()):
        super().__init__()
        self.params = params or PushControllerParams()
        self._plant = controller_plant
        self._ctx = controller_plant.CreateDefaultContext()
        self._tip = controller_plant.GetFrameByName(am.PUSHER_TIP_FRAME)
        self._nq = controller_plant.num_positions()
        self._vlim = np.asarray(controller_plant.GetVelocityUpperLimits(), float)
        self._fence_ids = set(fence_geometry_ids)
        self._home = np.asarray(self.params.home_positions_rad, float)
        self._cmd_port = self.DeclareAbstractInputPort("push_command", AbstractValue.Make(NO_COMMAND))
        self._q_port = self.DeclareVectorInputPort("iiwa.position_measured", self._nq)
        from pydrake.multibody.plant import ContactResults
        self._contact_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State()))
        self.DeclareVectorOutputPort("iiwa.position", self._nq, self._calc_position)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(PushStatus()),
                                       self._calc_status)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.params.control_period_s, 0.0, self._update)

    # ------------------------------------------------------------------ ports
    def _measured_q(self, context) -> np.ndarray:
        if self._q_port.HasValue(context):
            return np.asarray(self._q_port.Eval(context), float).copy()
        return self._home.copy()

    def _initialize(self, context, state):
        s = context.get_abstract_state(self._state_index).get_value()
        state.get_mutable_abstract_state(self._state_index).set_value(
            replace(s, hold_q=tuple(self._measured_q(context))))
        return EventStatus.Succeeded()

    def _calc_position(self, context, output: BasicVector):
        s: _State = context.get_abstract_state(self._state_index).get_value()
        if s.traj is not None:
            q = s.traj.value(context.get_time())
        elif s.hold_q:
            q = np.asarray(s.hold_q)
        else:
            q = self._home
        output.SetFromVector(q)

    def _calc_status(self, context, output):
        output.set_value(context.get_abstract_state(self._state_index).get_value().status)

    # ------------------------------------------------------------------ kinematics
    def tip_pose(self, q: np.ndarray):
        """pusher_tip pose in the world for joint positions ``q`` (a RigidTransform)."""
        self._plant.SetPositions(self._ctx, q)
        return self._tip.CalcPoseInWorld(self._ctx)

    def _ik(self, xyz, yaw, seed, what: str) -> np.ndarray:
        q = am.SolvePusherIK(self._plant, xyz, yaw, q_nominal=self._home, q_seed=seed, context=self._ctx)
        if q is None:
            raise _PlanError("unreachable", f"no IK solution for the {what} "
                             f"(tip at x={xyz[0]:.3f} y={xyz[1]:.3f} z={xyz[2]:.3f} m, "
                             f"yaw {math.degrees(yaw):.0f} deg)")
        return q

    # ------------------------------------------------------------------ trajectory pieces
    def _joint_move(self, q0, q1, min_duration_s: float = 0.0, samples: int = 12):
        """Smooth (3s^2 - 2s^3) joint-space move: (durations (k,), knots (k, 7)) after q0."""
        q0, q1 = np.asarray(q0), np.asarray(q1)
        frac = self.params.joint_speed_fraction
        T = max(1.5 * float(np.max(np.abs(q1 - q0) / (frac * self._vlim))), min_duration_s, 0.05)
        tau = np.linspace(0, 1, samples + 1)[1:]
        s = 3 * tau ** 2 - 2 * tau ** 3
        return T * tau, q0 + s[:, None] * (q1 - q0)

    def _transit(self, q0, q1, speed: float):
        """Joint-space transit with duration from joint-speed and Cartesian-speed limits;
        adds a via point above the path if a sample would dip below the safe height."""
        p0, p1 = self.tip_pose(q0).translation(), self.tip_pose(q1).translation()
        dist = float(np.linalg.norm(p1 - p0))
        dt, knots = self._joint_move(q0, q1, 1.5 * dist / speed)
        floor = min(p0[2], p1[2], self.params.safe_height_m) - 0.01
        zs = [self.tip_pose(q).translation()[2] for q in knots]
        if min(zs) >= floor:
            return dt, knots
        mid = 0.5 * (p0 + p1)
        mid[2] = max(p0[2], p1[2]) + 0.05
        yaw = _yaw(self.tip_pose(q1))
        qv = self._ik(mid, yaw, q1, "transit via point")
        dt_a, k_a = self._joint_move(q0, qv, 0.75 * dist / speed)
        dt_b, k_b = self._joint_move(qv, q1, 0.75 * dist / speed)
        return np.concatenate([dt_a, dt_a[-1] + dt_b]), np.vstack([k_a, k_b])

    def _line(self, q_start, p0, p1, yaw, speed: float, what: str):
        """Straight tip line p0 -> p1 at constant yaw: IK knots every knot_spacing_m, timed
        by a trapezoidal speed profile (accel_m_per_s2, cruise ``speed``)."""
        L = float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))
        n = max(1, int(math.ceil(L / self.params.knot_spacing_m)))
        a = self.params.accel_m_per_s2
        d_acc = min(speed ** 2 / (2 * a), L / 2)
        v_peak = math.sqrt(2 * a * d_acc)
        t_acc = v_peak / a
        t_total = 2 * t_acc + (L - 2 * d_acc) / v_peak if v_peak > 0 else 0.0

        def time_at(s):
            if s <= d_acc:
                return math.sqrt(2 * s / a)
            if s <= L - d_acc:
                return t_acc + (s - d_acc) / v_peak
            return t_total - math.sqrt(max(2 * (L - s) / a, 0.0))

        q, ts, qs = np.asarray(q_start), [], []
        for k in range(1, n + 1):
            s = L * k / n
            p = np.asarray(p0) + (np.asarray(p1) - np.asarray(p0)) * (s / L)
            q = self._ik(p, yaw, q, what)
            ts.append(time_at(s))
            qs.append(q)
        return np.asarray(ts), np.asarray(qs)

    # ------------------------------------------------------------------ planning
    def _check_table(self, start, direction, distance):
        b = self.params.table_xy_bounds_m
        if b is None:
            return
        d = np.asarray(direction)
        nrm = np.array([-d[1], d[0]])
        hw, ht = self.params.fence_width_m / 2, self.params.fence_thickness_m / 2
        for c in (np.asarray(start), np.asarray(start) + distance * d):
            for sa in (-1, 1):
                for sb in (-1, 1):
                    x, y = c + sa * ht * d + sb * hw * nrm
                    if not (b[0] <= x <= b[1] and b[2] <= y <= b[3]):
                        raise _PlanError("off_table", f"the fence would leave the table at "
                                         f"x={x:.3f} y={y:.3f} m (table x {b[0]:.3f}..{b[1]:.3f}, "
                                         f"y {b[2]:.3f}..{b[3]:.3f} m)")

    def _plan(self, t0: float, q_now, start, direction, distance) -> _Trajectory:
        """Trajectory from q_now at t0: to above the pre-push pose, descend, dwell, push,
        settle (dwell), lift, [home]. Raises _PlanError.

        The fence is symmetric, so either of its faces can push: the controller takes the
        one (pusher_tip yaw = push yaw, or push yaw + pi with the tip frame on the far face)
        whose pre-push posture is nearer the current one in joint time, which halves the
        worst joint 7 swing."""
        p = self.params
        d = np.asarray(direction, float)
        yaw = math.atan2(d[1], d[0])
        face0 = np.asarray(start, float) + p.fence_thickness_m / 2 * d
        best = None
        for flip in (False, True):
            tip0 = face0 - (p.fence_thickness_m * d if flip else 0.0)
            above = np.array([tip0[0], tip0[1], p.safe_height_m])
            y = yaw + (math.pi if flip else 0.0)
            try:
                qa = self._ik(above, y, q_now, "pre-push pose at safe height")
            except _PlanError as e:
                err = e
                continue
            cost = float(np.max(np.abs(qa - q_now) / self._vlim))
            if best is None or cost < best[0]:
                best = (cost, tip0, y, qa)
        if best is None:
            raise err
        _, tip0, yaw, q_above = best
        tip1 = tip0 + distance * d
        above = np.array([tip0[0], tip0[1], p.safe_height_m])
        down = np.array([tip0[0], tip0[1], p.push_height_m])
        end = np.array([tip1[0], tip1[1], p.push_height_m])
        end_up = np.array([tip1[0], tip1[1], p.safe_height_m])
        q_down = self._ik(down, yaw, q_above, "pre-push pose at push height")
        dt_push, q_push = self._line(q_down, down, end, yaw, p.speed_m_per_s, "push")
        q_end = q_push[-1]
        dt_lift, q_lift = self._line(q_end, end, end_up, yaw, p.descent_speed_m_per_s, "lift")
        q_up = q_lift[-1]
        pieces = []  # (name, durations, knots)
        pieces.append(("approach",) + self._transit(q_now, q_above, p.transit_speed_m_per_s))
        dt_desc, q_desc = self._line(q_above, above, down, yaw, p.descent_speed_m_per_s, "descent")
        pieces.append(("descend", dt_desc, q_desc))
        pieces.append(("dwell", np.array([p.dwell_s]), q_desc[-1:].copy()))
        pieces.append(("push", dt_push, q_push))
        pieces.append(("settle", np.array([p.dwell_s]), q_push[-1:].copy()))  # stop before lifting
        pieces.append(("lift", dt_lift, q_lift))
        if p.return_home:
            pieces.append(("home",) + self._transit(q_up, self._home, p.transit_speed_m_per_s))
        return _assemble(t0, q_now, pieces)

    def _lift_and_home(self, t0: float, q_now, then_home: bool) -> _Trajectory:
        """Lift straight up to the safe height from q_now, then (optionally) go home."""
        p = self.params
        X = self.tip_pose(q_now)
        pos = X.translation()
        up = np.array([pos[0], pos[1], max(p.safe_height_m, pos[2])])
        pieces = []
        try:
            dt, q = self._line(q_now, pos, up, _yaw(X), p.descent_speed_m_per_s, "lift")
            pieces.append(("lift", dt, q))
            q_up = q[-1]
        except _PlanError:
            q_up = np.asarray(q_now)
        if then_home:
            pieces.append(("home",) + self._transit(q_up, self._home, p.transit_speed_m_per_s))
        if not pieces:
            pieces.append(("hold", np.array([0.05]), np.asarray(q_now)[None, :]))
        return _assemble(t0, q_now, pieces)

    # ------------------------------------------------------------------ events
    def _update(self, context, state):
        s: _State = context.get_abstract_state(self._state_index).get_value()
        t = context.get_time()
        try:
            new = self._step(context, s, t)
        except _PlanError as e:  # safety net: never raise inside the simulation
            new = self._abort(s, t, e.fault, e.detail)
        except Exception as e:  # noqa: BLE001 - reported in the status instead
            new = self._abort(s, t, "internal", f"{type(e).__name__}: {' '.join(str(e).split())}")
        if new is not s:
            state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    def _current_command_q(self, s: _State, t: float) -> np.ndarray:
        if s.traj is not None:
            return s.traj.value(t)
        return np.asarray(s.hold_q) if s.hold_q else self._home.copy()

    def _abort(self, s: _State, t: float, fault: str, detail: str) -> _State:
        st = replace(s.status, mode="aborted", fault=fault, detail=detail,
                     pushes_aborted=s.status.pushes_aborted + 1, retries=s.attempt)
        return replace(s, status=st, traj=None, hold_q=tuple(self._current_command_q(s, t)))

    def _step(self, context, s: _State, t: float) -> _State:
        cmd = self._cmd_port.Eval(context) if self._cmd_port.HasValue(context) else NO_COMMAND
        if s.status.mode != "busy":
            if cmd.id < 0 or cmd.id == s.status.last_push_id:
                return s
            return self._start(context, s, t, cmd)
        traj = s.traj
        phase = traj.phase(t)
        if phase in ("descend", "dwell") and s.final_mode == "done" and self._landed(context, s, t):
            return self._retry(context, s, t)
        if t >= traj.t[-1]:
            q_end = traj.q[-1]
            if s.final_mode == "done":
                st = replace(s.status, mode="done", fault="", detail="",
                             pushes_done=s.status.pushes_done + 1, retries=s.attempt)
            else:
                st = replace(s.status, mode="aborted", fault=s.final_fault, detail=s.final_detail,
                             pushes_aborted=s.status.pushes_aborted + 1, retries=s.attempt)
            return replace(s, status=st, traj=None, hold_q=tuple(q_end))
        return s

    def _start(self, context, s: _State, t: float, cmd: PushCommand) -> _State:
        d = np.asarray(cmd.direction, float)
        n = float(np.hypot(*d))
        base = replace(s, status=replace(s.status, mode="busy", last_push_id=int(cmd.id), fault="",
                                         detail="", retries=0),
                       command=cmd, attempt=0, final_mode="done", final_fault="", final_detail="")
        if not (n > 1e-9 and math.isfinite(cmd.distance_m) and cmd.distance_m >= 0):
            return self._abort(base, t, "invalid_command", "zero direction or a negative/non-finite distance")
        d = d / n
        start = np.asarray(cmd.start_xy_m, float)
        q_now = self._current_command_q(s, t)
        try:
            self._check_table(start, d, cmd.distance_m)
            traj = self._plan(t, q_now, start, d, cmd.distance_m)
        except _PlanError as e:
            return self._abort(base, t, e.fault, e.detail)
        return replace(base, traj=traj, start_xy_m=tuple(start), distance_m=float(cmd.distance_m))

    def _landed(self, context, s: _State, t: float) -> bool:
        """The fence is held up during the descent: contact (if known) or tracking error."""
        if self._fence_ids and self._contact_port.HasValue(context):
            cr = self._contact_port.Eval(context)
            for i in range(cr.num_hydroelastic_contacts()):
                info = cr.hydroelastic_contact_info(i)
                surf = info.contact_surface()
                if surf.id_M() in self._fence_ids or surf.id_N() in self._fence_ids:
                    f = info.F_Ac_W().translational()
                    if abs(f[2]) > max(self.params.landing_force_n, float(np.hypot(f[0], f[1]))):
                        return True
            for i in range(cr.num_point_pair_contacts()):
                info = cr.point_pair_contact_info(i)
                pp = info.point_pair()
                if pp.id_A in self._fence_ids or pp.id_B in self._fence_ids:
                    f = info.contact_force()
                    if abs(f[2]) > max(self.params.landing_force_n, float(np.hypot(f[0], f[1]))):
                        return True
        if not self._q_port.HasValue(context):
            return False
        z_meas = self.tip_pose(self._measured_q(context)).translation()[2]
        z_cmd = self.tip_pose(s.traj.value(t)).translation()[2]
        return z_meas - z_cmd > self.params.landing_threshold_m

    def _retry(self, context, s: _State, t: float) -> _State:
        p = self.params
        q_now = s.traj.value(t)
        if s.attempt >= p.max_retries:
            traj = self._lift_and_home(t, q_now, p.return_home)
            return replace(s, traj=traj, attempt=s.attempt, final_mode="aborted",
                           final_fault="fence_on_block",
                           final_detail=f"the fence landed on a block {s.attempt + 1} times "
                                        f"(after {s.attempt} back-offs of {p.back_off_m * 1e3:.0f} mm)")
        d = np.asarray(s.command.direction, float)
        d = d / np.hypot(*d)
        start = np.asarray(s.start_xy_m) - p.back_off_m * d
        distance = s.distance_m + p.back_off_m
        try:
            self._check_table(start, d, distance)
            lift = self._lift_and_home(t, q_now, False)
            t_up = lift.t[-1]
            again = self._plan(t_up, lift.q[-1], start, d, distance)
        except _PlanError as e:
            traj = self._lift_and_home(t, q_now, p.return_home)
            return replace(s, traj=traj, final_mode="aborted", final_fault=e.fault, final_detail=e.detail,
                           attempt=s.attempt + 1)
        traj = _concat(lift, again)
        return replace(s, traj=traj, start_xy_m=tuple(start), distance_m=distance, attempt=s.attempt + 1,
                       status=replace(s.status, retries=s.attempt + 1))


def _yaw(X) -> float:
    R = X.rotation().matrix()
    return math.atan2(R[1, 0], R[0, 0])


def _assemble(t0: float, q0, pieces) -> _Trajectory:
    ts, qs, phases = [t0], [np.asarray(q0, float)], []
    t = t0
    for name, dts, knots in pieces:
        start = t
        for dt, q in zip(dts, knots):
            ts.append(start + float(dt))
            qs.append(np.asarray(q, float))
        t = ts[-1]
        phases.append((name, start, t))
    tt, qq = np.asarray(ts), np.asarray(qs)
    # enforce strictly increasing times
    keep = np.concatenate([[True], np.diff(tt) > 1e-9])
    return _Trajectory(tt[keep], qq[keep], phases)


def _concat(a: _Trajectory, b: _Trajectory) -> _Trajectory:
    keep = b.t > a.t[-1] + 1e-9
    return _Trajectory(np.concatenate([a.t, b.t[keep]]), np.vstack([a.q, b.q[keep]]),
                       a.phases + b.phases)
