"""``CommandGuard``: the last system before the arm on hardware. It checks every joint command
against the arm's limits before it is sent, and holds the arm while ``IIWA_STATUS`` or the block
estimate is stale.

Holding does not drop the controller's motion: the controller's commands are queued while the
arm holds and replayed, unchanged and at their own pace, once the inputs are fresh again (so the
arm resumes on the planned path, never with a jump), and the queue drains while the controller
stands still after its push. The controller's ``push_status`` is passed on only once the queue is
empty, so the planner sees a push end when the arm has finished it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from .. import arm_model as am
from ..perception.estimates import EstimatedPoses
from ..systems.push_controller import PushStatus

GUARD_MODES = ("waiting", "passing", "holding", "stopped")


@dataclass(frozen=True)
class GuardStatus:
    """What the guard reports (``guard_status``).

    ``mode``: waiting (no ``IIWA_STATUS`` yet: nothing is sent), passing (commands go out),
    holding (the last command is repeated; ``reason`` says why), stopped (a limit was hit or the
    run was stopped: the arm holds its measured position until the end; ``reason``). ``holds``:
    hold episodes so far; ``delay_s``: how far the commands are behind the controller (s);
    ``status_age_s``: clock seconds since the last new ``IIWA_STATUS`` (inf before the first);
    ``refused``: commands refused by the limit checks.
    """

    mode: str = "waiting"
    reason: str = ""
    holds: int = 0
    delay_s: float = 0.0
    status_age_s: float = math.inf
    refused: int = 0


@dataclass(frozen=True)
class GuardLimits:
    """The checks every command passes (SI). Joint positions within the iiwa's limits less
    ``joint_margin_rad``; per period at most ``speed_fraction`` of its joint velocity limits;
    the pusher tip within ``xy_bounds_m`` (xmin, xmax, ymin, ymax) and ``z_range_m`` (min, max)."""

    position_limits_rad: tuple = am.POSITION_LIMITS_RAD
    velocity_limits_rad_per_s: tuple = am.VELOCITY_LIMITS_RAD_PER_S
    joint_margin_rad: float = 0.0
    speed_fraction: float = 1.0
    xy_bounds_m: tuple = (-math.inf, math.inf, -math.inf, math.inf)
    z_range_m: tuple = (-0.002, 0.6)

    @staticmethod
    def from_scenario(spec) -> "GuardLimits":
        """Limits from ``spec.scenario.hardware`` and the table of ``spec`` (a StationSpec)."""
        hw = spec.scenario.hardware
        m = float(hw.workspace_margin_m)
        x0, x1, y0, y1 = spec.table_xy_bounds_m
        return GuardLimits(joint_margin_rad=float(hw.joint_limit_margin_rad),
                           speed_fraction=float(hw.max_joint_speed_fraction),
                           xy_bounds_m=(x0 - m, x1 + m, y0 - m, y1 + m),
                           z_range_m=(float(hw.workspace_min_z_m), float(hw.workspace_max_z_m)))


@dataclass(frozen=True)
class _State:
    status: GuardStatus = GuardStatus()
    q_sent: tuple = ()
    queue: tuple = ()
    push_status: PushStatus = PushStatus()
    time_measured: float = math.nan
    status_clock_s: float = math.nan

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self  # immutable


class CommandGuard(LeafSystem):
    """Limit checks, holds and the replay queue between the PushController and the station.

    .. pydrake_system::

        name: CommandGuard
        input_ports:
        - position_desired
        - push_status_desired
        - position_measured
        - time_measured
        - position_commanded
        - estimated_poses
        output_ports:
        - position
        - command_enabled
        - push_status
        - position_measured_compensated
        - guard_status

    Inputs: ``position_desired`` (7, rad: the controller's ``position``), ``push_status_desired``
    (the controller's PushStatus), ``position_measured`` (7, rad) and ``time_measured`` (1, s:
    the station's, from ``IIWA_STATUS``), ``position_commanded`` (7, rad: the command the arm
    reports it is following), ``estimated_poses`` (EstimatedPoses; unconnected: never stale).
    Outputs: ``position`` (7, rad: the command to send), ``command_enabled`` (1: 0 until the first
    status), ``push_status`` (the controller's, passed on when the queue is empty),
    ``position_measured_compensated`` (7, rad: the measured position plus the motion sent but not
    yet echoed as commanded, for the controller, whose landing check compares the measured
    position with its own command: over LCM the measurement is 10-30 ms late, which at descent
    speed alone would read as a landing on a block), ``guard_status`` (:class:`GuardStatus`).
    Updated every ``period_s``.

    ``controller``: the PushController (its ``tip_pose(q)`` gives the pusher tip for the
    workspace check). ``status_stale_s``: hold when ``time_measured`` has not changed for this
    long on ``clock`` (default ``time.monotonic``: wall seconds, as a real arm lives in; None: the
    context time); ``estimate_stale_s``: hold when no block has been seen for this long (context
    time); ``max_delay_s``: stop when the queue grows longer than this.
    """

    def __init__(self, controller, limits: GuardLimits, *, period_s: float, status_stale_s: float = 0.1,
                 estimate_stale_s: float = 1.0, max_delay_s: float = 30.0,
                 clock: Callable[[], float] | None = time.monotonic, block_ids=()):
        super().__init__()
        self._controller = controller
        self.limits = limits
        self.period_s = float(period_s)
        self.status_stale_s = float(status_stale_s)
        self.estimate_stale_s = float(estimate_stale_s)
        self.max_delay_s = float(max_delay_s)
        self._clock = clock
        lo = np.asarray(limits.position_limits_rad, float) - limits.joint_margin_rad
        self._q_max = lo
        self._dq_max = np.asarray(limits.velocity_limits_rad_per_s, float) * limits.speed_fraction * self.period_s
        self._desired = self.DeclareVectorInputPort("position_desired", 7)
        self._push_in = self.DeclareAbstractInputPort("push_status_desired", AbstractValue.Make(PushStatus()))
        self._measured = self.DeclareVectorInputPort("position_measured", 7)
        self._time_measured = self.DeclareVectorInputPort("time_measured", 1)
        self._commanded = self.DeclareVectorInputPort("position_commanded", 7)
        self._estimate = self.DeclareAbstractInputPort("estimated_poses",
                                                       AbstractValue.Make(EstimatedPoses.never_seen(block_ids)))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_State()))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort("position", 7, self._calc_position, ticket)
        self.DeclareVectorOutputPort("command_enabled", 1, self._calc_enabled, ticket)
        self.DeclareVectorOutputPort("position_measured_compensated", 7, self._calc_compensated,
                                     ticket | {self.input_port_ticket(self._measured.get_index()),
                                               self.input_port_ticket(self._commanded.get_index())})
        self.DeclareAbstractOutputPort("push_status", lambda: AbstractValue.Make(PushStatus()),
                                       lambda c, o: o.set_value(self._get(c).push_status), ticket)
        self.DeclareAbstractOutputPort("guard_status", lambda: AbstractValue.Make(GuardStatus()),
                                       lambda c, o: o.set_value(self._get(c).status), ticket)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period_s, 0.0, self._update)

    # ------------------------------------------------------------------ checks
    def check(self, q_from, q_to) -> str:
        """Why the command ``q_to`` after ``q_from`` (7, rad; None: no previous command) may not be
        sent, in one line; '' when it passes the joint position, velocity and workspace limits."""
        q = np.asarray(q_to, float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            return "the command is not 7 finite joint positions"
        over = np.flatnonzero(np.abs(q) > self._q_max)
        if len(over):
            j = int(over[0])
            return (f"joint {j + 1} position {math.degrees(q[j]):.1f} deg is beyond its limit "
                    f"+-{math.degrees(self._q_max[j]):.1f} deg")
        if q_from is not None and len(q_from):
            dq = np.abs(q - np.asarray(q_from, float))
            fast = np.flatnonzero(dq > self._dq_max + 1e-12)
            if len(fast):
                j = int(fast[0])
                return (f"joint {j + 1} would move at {dq[j] / self.period_s:.2f} rad/s, over its limit "
                        f"{self._dq_max[j] / self.period_s:.2f} rad/s")
        p = self._controller.tip_pose(q).translation()
        x0, x1, y0, y1 = self.limits.xy_bounds_m
        z0, z1 = self.limits.z_range_m
        if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and z0 <= p[2] <= z1):
            return (f"the pusher tip would be at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, outside the workspace "
                    f"x [{x0:.3f}, {x1:.3f}], y [{y0:.3f}, {y1:.3f}], z [{z0:.3f}, {z1:.3f}] m")
        return ""

    # ------------------------------------------------------------------ state access
    def _get(self, context) -> _State:
        return context.get_abstract_state(self._state).get_value()

    def get_guard_status(self, context) -> GuardStatus:
        """The status in ``context`` (this system's context)."""
        return self._get(context).status

    def Stop(self, context, reason: str) -> None:
        """Stop sending the controller's commands (this system's mutable ``context``): the arm
        holds its measured position (the last command if the status is stale) from now on."""
        s = self._get(context)
        if s.status.mode == "stopped":
            return
        q = self._hold_position(context, s)
        context.get_mutable_abstract_state(self._state).set_value(
            replace(s, q_sent=tuple(q), queue=(), status=replace(s.status, mode="stopped", reason=reason)))

    def _calc_position(self, context, output: BasicVector):
        s = self._get(context)
        if s.q_sent:
            output.SetFromVector(np.asarray(s.q_sent, float))
        else:  # before initialization: the measured position (nothing is sent while waiting)
            output.SetFromVector(np.asarray(self._measured.Eval(context), float) if self._measured.HasValue(context)
                                 else np.zeros(7))

    def _calc_compensated(self, context, output: BasicVector):
        q_m = np.asarray(self._measured.Eval(context), float) if self._measured.HasValue(context) else np.zeros(7)
        s = self._get(context)
        if s.q_sent and s.status.mode != "waiting" and self._commanded.HasValue(context):
            # the motion still in flight: sent, not yet echoed back by the arm as commanded
            q_m = q_m + (np.asarray(s.q_sent, float) - np.asarray(self._commanded.Eval(context), float))
        output.SetFromVector(q_m)

    def _calc_enabled(self, context, output: BasicVector):
        s = self._get(context)
        output.SetFromVector([0.0 if (s.status.mode == "waiting" or not s.q_sent) else 1.0])

    # ------------------------------------------------------------------ update
    def _now(self, context) -> float:
        return self._clock() if self._clock is not None else context.get_time()

    def _hold_position(self, context, s: _State) -> np.ndarray:
        fresh = s.status.status_age_s <= self.status_stale_s
        if fresh and self._measured.HasValue(context):
            q = np.asarray(self._measured.Eval(context), float)
            if not self.check(None, q):
                return q
        return np.asarray(s.q_sent, float) if s.q_sent else np.asarray(self._measured.Eval(context), float)

    def _estimate_age(self, context) -> float:
        if not self._estimate.HasValue(context):
            return 0.0
        est = self._estimate.Eval(context)
        seen = np.asarray(est.last_seen_s, float)
        seen = seen[np.isfinite(seen)]
        return context.get_time() - float(seen.max()) if len(seen) else math.inf

    def _update(self, context, state):
        s = self._get(context)
        new = self._step(context, s)
        if new is not s:
            state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def _step(self, context, s: _State) -> _State:
        now = self._now(context)
        tm = float(self._time_measured.Eval(context)[0]) if self._time_measured.HasValue(context) else math.nan
        clock_s = s.status_clock_s
        if math.isfinite(tm) and tm != s.time_measured and (tm != 0.0 or math.isfinite(s.time_measured)):
            clock_s = now  # a new IIWA_STATUS (the receiver gives time 0 before the first one)
        age = now - clock_s if math.isfinite(clock_s) else math.inf
        st = replace(s.status, status_age_s=age)
        s = replace(s, time_measured=tm, status_clock_s=clock_s, status=st)
        push_in = self._push_in.Eval(context) if self._push_in.HasValue(context) else PushStatus()
        q_d = tuple(float(v) for v in self._desired.Eval(context))
        if st.mode == "stopped":
            return s
        if st.mode == "waiting":
            if not math.isfinite(age):
                return s
            q_m = np.asarray(self._measured.Eval(context), float)
            problem = self.check(None, q_m)
            if problem:
                return replace(s, q_sent=tuple(q_m), status=replace(st, mode="stopped",
                                                                     reason=f"the measured position: {problem}"))
            s = replace(s, q_sent=tuple(q_m), status=replace(st, mode="passing"))
            st = s.status
        last = s.queue[-1] if s.queue else s.q_sent
        queue = s.queue
        if push_in.mode == "busy" or max(abs(a - b) for a, b in zip(q_d, last)) > 1e-12:
            queue = queue + (q_d,)
        hold = ""
        if age > self.status_stale_s:
            hold = f"no new IIWA_STATUS for {age:.2f} s"
        else:
            est_age = self._estimate_age(context)
            if est_age > self.estimate_stale_s and (queue or push_in.mode == "busy"):
                hold = f"no block seen for {est_age:.2f} s"
        q_sent = s.q_sent
        refused = st.refused
        if hold:  # (an episode counts when it holds back a motion)
            mode, reason = "holding", hold
            holds = st.holds + (st.mode != "holding" and bool(queue or push_in.mode == "busy"))
        else:
            mode, reason, holds = "passing", "", st.holds
            if queue:
                problem = self.check(q_sent, queue[0])
                if problem:
                    q_hold = self._hold_position(context, s)
                    return replace(s, q_sent=tuple(q_hold), queue=(), status=replace(
                        st, mode="stopped", reason=f"refused a command: {problem}", refused=refused + 1))
                q_sent, queue = queue[0], queue[1:]
        delay = len(queue) * self.period_s
        status = replace(st, mode=mode, reason=reason, holds=holds, delay_s=delay)
        if delay > self.max_delay_s:
            status = replace(status, mode="stopped", reason=f"the commands fell {delay:.1f} s behind the controller")
            queue = ()
        push_out = push_in if not queue else s.push_status
        return replace(s, q_sent=q_sent, queue=queue, status=status, push_status=push_out)


__all__ = ["CommandGuard", "GUARD_MODES", "GuardLimits", "GuardStatus"]
