"""PushController: drives the arm's fence through one straight push at a time.

A push (:class:`PushCommand`, world frame, SI) is executed as: move above the pre-push
pose at the safe height, descend to the push height, dwell, push in a straight line at the
set speed, settle, lift, and (``return_home``) retreat to the home posture. The motion is
planned by :class:`~.push_motion.PushMotionPlanner` when the command is taken: Drake's
InverseKinematics on a controller plant holding only the arm
(:func:`MakeArmControllerPlant`); the straight lines are dense chains of IK knots (every
``knot_spacing_m``, each seeded by the previous one), so the fence tip follows the line to
well under a millimetre; transit moves interpolate in joint space with smooth (zero
end-velocity) time scaling and are checked by forward kinematics to stay above the safe
height. The controller samples the planned PiecewisePolynomial at the context time.

Faults are handled and reported in :class:`PushStatus` (mode ``aborted``, ``fault``):

- ``invalid_command``: zero direction or a negative / non-finite distance.
- ``internal``: any other error inside the controller's update (reported, not raised).
- ``off_table``: the fence's footprint (its full width and thickness) at the start or the
  end of the push leaves the table rectangle: rejected before any motion.
- ``unreachable``: IK finds no joint positions for a waypoint: aborted before any motion.
- ``fence_on_block``: during the descent or the dwell after it the fence stops on something
  (measured fence height above the commanded one by more than ``landing_threshold_m`` while
  it descends slower than ``landing_speed_m_per_s``: a fence that lags behind its command
  but still comes down has not landed; or,
  when the ``contact_results`` input is connected and ``fence_geometry_ids`` are given, a
  fence contact above the push height whose force is mostly vertical, like the paper's linear
  potentiometer; side contacts with a neighbouring block, and the table under a fence that
  overshoots its descent, do not count): lift, back off ``back_off_m`` (3 mm)
  against the push direction keeping the push's end point, and retry, at most
  ``max_retries`` (3) times; then lift, go home (``return_home``) and abort.

The controller never raises during a simulation: a fault ends the push and the controller
waits for the next command (a command is taken when its ``id`` differs from the last one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from .. import arm_model as am
from .push_motion import PushMotionPlanner, PushPlanError, PushTrajectory

if TYPE_CHECKING:
    from ..station_spec import StationSpec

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
    """Motion and fault-handling settings (SI: m, s, rad, N).

    Speeds: ``speed_m_per_s`` (push; the paper's 0.15 m/s), ``transit_speed_m_per_s``
    (approach, home: the most the tip may average along the straight line between the ends, a
    floor on their duration), ``descent_speed_m_per_s`` (descend), ``lift_speed_m_per_s``
    (lift), ``accel_m_per_s2`` (the push's trapezoidal profile), ``vertical_accel_m_per_s2``
    (descend's and lift's, which are also slowed where needed to keep the joints within the
    transits' velocity and acceleration limits). Transits are timed in
    joint space within ``joint_speed_fraction`` of the arm's joint velocity limits (0.9 x
    1.31-2.36 rad/s) and ``joint_accel_fraction`` (0.9) of its acceleration limits (8.6-15.7 rad/s^2,
    :data:`~rearrange_drake.robot.arm_model.ACCELERATION_LIMITS_RAD_PER_S2`); a transit may dip
    at most ``transit_dip_m`` below the safe height. Heights, of the fence's bottom edge
    above the table (z=0): ``push_height_m``, ``safe_height_m`` (default 0.035 m: 25.4 mm
    blocks plus a 9.6 mm margin). ``table_xy_bounds_m`` = (xmin, xmax, ymin, ymax) of the
    table top, None: no off-table check. ``knot_spacing_m``: IK knot spacing on straight
    lines; ``dwell_s``: stop at push height before the push (where a landing on a block
    shows); ``settle_s``: stop after the push, before lifting; ``return_home``: end each push
    at ``home_positions_rad`` (default False: the next push's approach starts where the lift
    ended). Landing on a block: detected from a tracking error above
    ``landing_threshold_m`` while the measured fence descends slower than
    ``landing_speed_m_per_s`` (since the last update that measured another height), or a
    vertical fence force above ``landing_force_n`` on a contact above the push height; handled by
    at most ``max_retries`` back-offs of ``back_off_m``. ``control_period_s``: update period.
    """

    speed_m_per_s: float = 0.15
    transit_speed_m_per_s: float = 0.75
    descent_speed_m_per_s: float = 0.4
    lift_speed_m_per_s: float = 0.4
    vertical_accel_m_per_s2: float = 6.0
    push_height_m: float = 0.003
    safe_height_m: float = 0.035
    fence_width_m: float = am.DEFAULT_FENCE_WIDTH_M
    fence_thickness_m: float = am.DEFAULT_FENCE_THICKNESS_M
    table_xy_bounds_m: tuple | None = None
    home_positions_rad: tuple = tuple(am.DEFAULT_HOME_POSITIONS_RAD)
    return_home: bool = False
    joint_speed_fraction: float = 0.9
    joint_accel_fraction: float = 0.9
    transit_dip_m: float = 0.005
    accel_m_per_s2: float = 1.5
    knot_spacing_m: float = 0.005
    dwell_s: float = 0.03
    settle_s: float = 0.03
    back_off_m: float = 0.003
    max_retries: int = 3
    landing_threshold_m: float = 0.005
    landing_speed_m_per_s: float = 0.02
    landing_force_n: float = 0.5
    control_period_s: float = 0.005

    @staticmethod
    def from_spec(spec: "StationSpec", **overrides) -> "PushControllerParams":
        """Settings for the station ``spec``: fence width and thickness, home posture and
        table bounds from the spec, speeds, heights and ``return_home`` from ``spec.scenario.pusher``, the
        rest the defaults; then ``overrides`` (field name -> value)."""
        p = spec.scenario.pusher
        kw = dict(speed_m_per_s=p.speed_m_per_s, transit_speed_m_per_s=p.transit_speed_m_per_s,
                  push_height_m=p.push_height_m, safe_height_m=spec.safe_height_m,
                  fence_width_m=spec.fence_width_m, fence_thickness_m=spec.fence_thickness_m,
                  home_positions_rad=tuple(spec.home_positions_rad),
                  table_xy_bounds_m=tuple(spec.table_xy_bounds_m), return_home=bool(p.return_home))
        kw.update(overrides)
        return PushControllerParams(**kw)


def MakeArmControllerPlant(spec: "StationSpec | None" = None) -> MultibodyPlant:
    """A finalized continuous MultibodyPlant holding only the arm (no SceneGraph), with the
    station's base pose, home posture and fence from ``spec`` (None: the
    :mod:`~rearrange_drake.robot.arm_model` defaults), for the controller's IK and FK."""
    plant = MultibodyPlant(0.0)
    if spec is None:
        am.AddArm(plant)
    else:
        am.AddArm(plant, **spec.arm_kwargs)
    plant.Finalize()
    return plant


@dataclass(frozen=True)
class _State:
    """The controller's abstract state: the status, the trajectory being followed (None:
    holding ``hold_q``), and the push being executed (its possibly backed-off start, distance,
    retry count, and how it ends: ``final_mode`` done, or aborted with ``final_fault``)."""

    status: PushStatus = PushStatus()
    traj: PushTrajectory | None = None
    hold_q: tuple = ()
    command: PushCommand | None = None
    start_xy_m: tuple = ()  # current (possibly backed-off) pusher centre start
    distance_m: float = 0.0
    attempt: int = 0
    final_mode: str = "done"
    final_fault: str = ""
    final_detail: str = ""
    fence_z: tuple = ()  # (time s, measured fence height m) at the last update of a descent or dwell


class PushController(LeafSystem):
    """Executes :class:`PushCommand` s with the arm (see the module docstring).

    .. pydrake_system::

        name: PushController
        input_ports:
        - push_command
        - position_measured
        - contact_results
        output_ports:
        - position
        - push_status

    Inputs: ``push_command`` (abstract PushCommand; unconnected: none), ``position_measured``
    (7, rad; unconnected: the home posture), ``contact_results`` (abstract ContactResults,
    optional). Outputs: ``position`` (7, rad, commanded; depends on the state and the time
    only, so there is no direct feedthrough), ``push_status`` (abstract PushStatus).
    ``controller_plant`` is an arm-only plant (:func:`MakeArmControllerPlant`) at the
    station's base pose; ``fence_geometry_ids`` the station's fence GeometryIds, used with
    ``contact_results`` to detect fence contact. The state is updated every
    ``params.control_period_s``.
    """

    def __init__(self, controller_plant: MultibodyPlant, params: PushControllerParams | None = None,
                 *, fence_geometry_ids: Sequence[Any] = ()):
        super().__init__()
        self.params = params or PushControllerParams()
        self.planner = PushMotionPlanner(controller_plant, self.params)
        self._nq = controller_plant.num_positions()
        self._fence_ids = set(fence_geometry_ids)
        self._home = np.asarray(self.params.home_positions_rad, float)
        self._cmd_port = self.DeclareAbstractInputPort("push_command", AbstractValue.Make(NO_COMMAND))
        self._q_port = self.DeclareVectorInputPort("position_measured", self._nq)
        self._contact_port = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State()))
        state_ticket = self.abstract_state_ticket(self._state_index)
        self.DeclareVectorOutputPort("position", self._nq, self._calc_position,
                                     prerequisites_of_calc={self.time_ticket(), state_ticket})
        self.DeclareAbstractOutputPort("push_status", lambda: AbstractValue.Make(PushStatus()),
                                       self._calc_status, prerequisites_of_calc={state_ticket})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.params.control_period_s, 0.0, self._update)

    def tip_pose(self, q: np.ndarray):
        """pusher_tip pose in the world for joint positions ``q`` (a RigidTransform)."""
        return self.planner.tip_pose(q)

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
        output.SetFromVector(self._current_command_q(s, context.get_time()))

    def _calc_status(self, context, output):
        output.set_value(context.get_abstract_state(self._state_index).get_value().status)

    # ------------------------------------------------------------------ events
    def _update(self, context, state):
        s: _State = context.get_abstract_state(self._state_index).get_value()
        t = context.get_time()
        try:
            new = self._step(context, s, t)
        except PushPlanError as e:  # safety net: never raise inside the simulation
            new = self._abort(s, t, e.fault, e.detail)
        except Exception as e:  # noqa: BLE001 - reported in the status instead
            new = self._abort(s, t, "internal", f"{type(e).__name__}: {' '.join(str(e).split())}")
        if new is not s:
            state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    def _current_command_q(self, s: _State, t: float) -> np.ndarray:
        """The commanded joint positions: the trajectory at ``t``, else the held posture,
        else (before initialization) home."""
        if s.traj is not None:
            return s.traj.value(t)
        return np.asarray(s.hold_q, float) if s.hold_q else self._home.copy()

    def _abort(self, s: _State, t: float, fault: str, detail: str) -> _State:
        st = replace(s.status, mode="aborted", fault=fault, detail=detail,
                     pushes_aborted=s.status.pushes_aborted + 1, retries=s.attempt)
        return replace(s, status=st, traj=None, hold_q=tuple(self._current_command_q(s, t)))

    def _step(self, context, s: _State, t: float) -> _State:
        cmd = self._cmd_port.Eval(context) if self._cmd_port.HasValue(context) else NO_COMMAND
        if s.status.mode != "busy":
            if cmd.id < 0 or cmd.id == s.status.last_push_id:
                return s
            return self._start(s, t, cmd)
        traj = s.traj
        phase = traj.phase(t)
        if phase in ("descend", "dwell") and s.final_mode == "done":
            landed, s = self._landed(context, s, t)
            if landed:
                return self._retry(replace(s, fence_z=()), t)
        if t >= traj.end_time_s:
            if s.final_mode == "done":
                st = replace(s.status, mode="done", fault="", detail="",
                             pushes_done=s.status.pushes_done + 1, retries=s.attempt)
            else:
                st = replace(s.status, mode="aborted", fault=s.final_fault, detail=s.final_detail,
                             pushes_aborted=s.status.pushes_aborted + 1, retries=s.attempt)
            return replace(s, status=st, traj=None, hold_q=tuple(traj.end_positions_rad))
        return s

    def _start(self, s: _State, t: float, cmd: PushCommand) -> _State:
        d = np.asarray(cmd.direction, float)
        n = float(np.hypot(*d))
        base = replace(s, status=replace(s.status, mode="busy", last_push_id=int(cmd.id), fault="",
                                         detail="", retries=0),
                       command=cmd, attempt=0, final_mode="done", final_fault="", final_detail="", fence_z=())
        if not (n > 1e-9 and math.isfinite(cmd.distance_m) and cmd.distance_m >= 0):
            return self._abort(base, t, "invalid_command", "zero direction or a negative/non-finite distance")
        d = d / n
        start = np.asarray(cmd.start_xy_m, float)
        q_now = self._current_command_q(s, t)
        try:
            self.planner.check_table(start, d, cmd.distance_m)
            traj = self.planner.plan_push(t, q_now, start, d, cmd.distance_m)
        except PushPlanError as e:
            return self._abort(base, t, e.fault, e.detail)
        return replace(base, traj=traj, start_xy_m=tuple(start), distance_m=float(cmd.distance_m))

    def _landed(self, context, s: _State, t: float) -> tuple[bool, _State]:
        """Whether the fence is held up during the descent: a mostly vertical fence contact higher
        than ``landing_threshold_m`` above the push height (if contact results and fence ids are
        known: the table under an overshooting fence is no landing), or a height tracking error
        above ``landing_threshold_m`` while the fence descends slower than
        ``landing_speed_m_per_s`` (a fast descent lags its command by more than the threshold
        with nothing under the fence). The speed is taken since the last update that measured
        another height; a height repeated for less than 2.5 control periods, which may be a stale
        measurement, decides nothing. Returns it and the state with this update's fence height."""
        if self._fence_ids and self._contact_port.HasValue(context):
            above_table = self.params.push_height_m + self.params.landing_threshold_m
            cr = self._contact_port.Eval(context)
            for i in range(cr.num_hydroelastic_contacts()):
                info = cr.hydroelastic_contact_info(i)
                surf = info.contact_surface()
                if ((surf.id_M() in self._fence_ids or surf.id_N() in self._fence_ids)
                        and surf.centroid()[2] > above_table):
                    f = info.F_Ac_W().translational()
                    if abs(f[2]) > max(self.params.landing_force_n, float(np.hypot(f[0], f[1]))):
                        return True, s
            for i in range(cr.num_point_pair_contacts()):
                info = cr.point_pair_contact_info(i)
                pp = info.point_pair()
                if ((pp.id_A in self._fence_ids or pp.id_B in self._fence_ids)
                        and info.contact_point()[2] > above_table):
                    f = info.contact_force()
                    if abs(f[2]) > max(self.params.landing_force_n, float(np.hypot(f[0], f[1]))):
                        return True, s
        if not self._q_port.HasValue(context):
            return False, s
        z_meas = float(self.tip_pose(self._measured_q(context)).translation()[2])
        z_cmd = float(self.tip_pose(s.traj.value(t)).translation()[2])
        previous = s.fence_z
        if not previous or z_meas != previous[1]:  # a repeated measurement keeps the older sample
            s = replace(s, fence_z=(t, z_meas))
        if z_meas - z_cmd <= self.params.landing_threshold_m or not previous or t <= previous[0]:
            return False, s
        if z_meas == previous[1] and t - previous[0] < 2.5 * self.params.control_period_s:
            return False, s  # one repeat may be a stale measurement; a stop repeats longer
        descent_speed = (previous[1] - z_meas) / (t - previous[0])
        return descent_speed < self.params.landing_speed_m_per_s, s

    def _retry(self, s: _State, t: float) -> _State:
        """After a landing: back off and push again, or, after ``max_retries`` back-offs or if
        the backed-off push cannot be planned, lift, go home and end the push aborted."""
        p = self.params
        q_now = s.traj.value(t)
        if s.attempt >= p.max_retries:
            traj = self.planner.plan_lift_and_home(t, q_now, p.return_home)
            return replace(s, traj=traj, attempt=s.attempt, final_mode="aborted",
                           final_fault="fence_on_block",
                           final_detail=f"the fence landed on a block {s.attempt + 1} times "
                                        f"(after {s.attempt} back-offs of {p.back_off_m * 1e3:.0f} mm)")
        d = np.asarray(s.command.direction, float)
        d = d / np.hypot(*d)
        try:
            start, distance, traj = self.planner.plan_back_off_retry(t, q_now, s.start_xy_m, d, s.distance_m)
        except PushPlanError as e:
            traj = self.planner.plan_lift_and_home(t, q_now, p.return_home)
            return replace(s, traj=traj, final_mode="aborted", final_fault=e.fault, final_detail=e.detail,
                           attempt=s.attempt + 1)
        return replace(s, traj=traj, start_xy_m=tuple(start), distance_m=distance, attempt=s.attempt + 1,
                       status=replace(s.status, retries=s.attempt + 1))
