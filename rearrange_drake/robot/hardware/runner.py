"""Running the closed-loop diagram on hardware (``MakeRearrangementDiagram(hardware=True)``):
the wait for the arm's first ``IIWA_STATUS``, the run with its safety stops, and the dry run.

The diagram's subsystems used: ``station``, ``planner``, ``push_controller`` and
``command_guard``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ...core.errors import InputError
from ..station import IIWA_STATUS_CHANNEL


def WaitForIiwaStatus(diagram, lcm, timeout_s: float) -> float:
    """Handle ``lcm`` (the DrakeLcm the diagram's station was built with) until the station's
    first ``lcmt_iiwa_status`` arrives; returns the wall seconds waited. Raises InputError (one
    line naming the URL, ``IIWA_STATUS`` and the timeout) when none comes within ``timeout_s``
    wall seconds: nothing has been sent to the arm then."""
    url = lcm.get_lcm_url()
    received = []
    # (this handler stays subscribed: pydrake gives no way to unsubscribe; it only counts)
    lcm.Subscribe(channel=IIWA_STATUS_CHANNEL, handler=lambda data: received.append(1) if not received else None)
    t0 = time.monotonic()
    while not received:
        waited = time.monotonic() - t0
        if waited >= timeout_s:
            raise InputError(url, IIWA_STATUS_CHANNEL,
                             f"no lcmt_iiwa_status in {timeout_s:g} s: is the arm's driver (or `rearrange "
                             f"hardware-sim`) running on this LCM URL? (nothing was sent to the arm)")
        lcm.HandleSubscriptions(int(min(50.0, max(1.0, (timeout_s - waited) * 1e3))))
    return time.monotonic() - t0


def LatchIiwaStatus(diagram, context) -> None:
    """Copy the latest ``IIWA_STATUS`` the station's subscriber has received into ``context``
    (the root context), so that the systems initialized next (the controller's held posture, the
    guard) start from the measured position rather than the receiver's zeros."""
    sub = diagram.GetSubsystemByName("station").GetSubsystemByName("iiwa_status_subscriber")
    sub.ExecuteForcedEvents(sub.GetMyMutableContextFromRoot(context))


@dataclass
class HardwareRun:
    """How a run on hardware ended: the RunOutcome, why it was stopped ('' when the planner
    finished), the guard's last status, and the pacing figures (:meth:`RealTimePacer.stats`)."""

    outcome: object
    stop_reason: str
    guard: object
    pacing: dict


class RealTimePacer:
    """Advances a Simulator no faster than real time, in steps to the multiples of ``step_s``
    simulated seconds (the control period).

    Before each step it sleeps until the step's end is due on ``clock`` (wall seconds). When the
    simulation has fallen more than ``max_lag_s`` behind (its process was starved of CPU, or a
    system blocked it, e.g. the planner planning), it does not catch up: it re-anchors its origin
    to now, so simulated time, and the commanded motion with it, resumes from where it stood at
    real time. Over any interval, simulated time thus advances at most the wall time elapsed
    plus ``max_lag_s``. (Drake's ``Simulator.set_target_realtime_rate`` catches up at full speed
    instead: the arm would receive the motion of the lost time in a burst.) The simulator's own
    target real-time rate is set to 0. ``resets``: the re-anchorings; ``lost_s``: the wall
    seconds given up by them; ``max_lag_s_seen``: the most simulated time was found late (s).
    """

    def __init__(self, simulator, *, step_s: float = 0.005, max_lag_s: float = 0.01,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        if not (step_s > 0 and max_lag_s >= 0):
            raise ValueError(f"step_s must be > 0 and max_lag_s >= 0, got {step_s}, {max_lag_s}")
        self.simulator = simulator
        self.step_s = float(step_s)
        self.max_lag_s = float(max_lag_s)
        self._clock = clock
        self._sleep = sleep
        self._origin = None  # (wall s, simulated s) at which the two clocks were anchored
        self.resets = 0
        self.lost_s = 0.0
        self.max_lag_s_seen = 0.0
        simulator.set_target_realtime_rate(0.0)

    def restart(self) -> None:
        """Anchor the clocks now (the next step is due ``step_s`` from now)."""
        self._origin = (self._clock(), self.simulator.get_context().get_time())

    def advance_to(self, t_end: float) -> None:
        """Advance the simulator to ``t_end`` simulated seconds, paced as described above."""
        context = self.simulator.get_context()
        if self._origin is None:
            self.restart()
        n = t_end / self.step_s
        if abs(n - round(n)) < 1e-6:
            t_end = round(n) * self.step_s  # exactly on the grid, as the periodic events' times are
        while context.get_time() < t_end:
            t = context.get_time()
            # the next multiple of step_s (the periodic events' grid), or t_end
            t_next = min((math.floor(t / self.step_s + 1e-6) + 1) * self.step_s, t_end)
            wall0, sim0 = self._origin
            ahead = wall0 + (t_next - sim0) - self._clock()
            if ahead > 0:
                self._sleep(ahead)
            else:
                lag = (t_next - t) - ahead  # how late simulated time is now (>= the step)
                self.max_lag_s_seen = max(self.max_lag_s_seen, lag)
                if lag > self.max_lag_s:
                    self.resets += 1
                    self.lost_s += lag
                    self.restart()
                    continue  # the step is due step_s from now
            self.simulator.AdvanceTo(t_next)

    def stats(self) -> dict:
        """The pacing figures for a run log: resets, lost_s, largest_lag_s (s)."""
        return {"resets": self.resets, "lost_s": round(self.lost_s, 3),
                "largest_lag_s": round(self.max_lag_s_seen, 3)}


def _hold(pacer: RealTimePacer, seconds: float) -> None:
    """Keep simulating (the guard sending its hold command) for ``seconds``; a second Ctrl-C cuts it short."""
    if seconds <= 0:
        return
    simulator = pacer.simulator
    try:
        try:
            pacer.advance_to(simulator.get_context().get_time() + seconds)
        except RuntimeError:
            # Ctrl-C arrived inside a step (in a Python system's callback): the simulator refuses
            # to go on until it is initialized again; the stopped guard keeps holding through it
            simulator.Initialize()
            pacer.restart()
            pacer.advance_to(simulator.get_context().get_time() + seconds)
    except KeyboardInterrupt:
        pass


def RunOnHardware(diagram, simulator, hardware_config, *, max_sim_s: float | None = None,
                  on_push: Callable | None = None, on_progress: Callable | None = None,
                  chunk_s: float = 0.1, pacer: RealTimePacer | None = None) -> HardwareRun:
    """Advance ``simulator`` in real time (``pacer``; default a :class:`RealTimePacer` with the
    guard's period as its step: never faster than real time) until the planner finishes, the guard
    stops (a refused command), ``IIWA_STATUS`` is lost for ``hardware_config.status_timeout_s``
    wall seconds, ``max_sim_s``, or Ctrl-C. On a stop or Ctrl-C the guard holds the arm at its
    measured position for ``hold_on_exit_s`` before returning. Call :func:`WaitForIiwaStatus`
    first."""
    from ..execution import RunOutcome

    planner = diagram.GetSubsystemByName("planner")
    guard = diagram.GetSubsystemByName("command_guard")
    context = simulator.get_mutable_context()
    pctx = planner.GetMyContextFromRoot(context)
    gctx = guard.GetMyMutableContextFromRoot(context)
    pacer = pacer if pacer is not None else RealTimePacer(simulator, step_s=guard.period_s)
    wall0 = time.perf_counter()
    reported = 0
    interrupted = False
    stop = ""
    try:
        LatchIiwaStatus(diagram, context)
        simulator.Initialize()
        while True:
            loop = planner.get_loop_state(pctx)
            done = sum(1 for r in loop.records if r.finished)
            if on_push is not None and done > reported:
                reported = done
                on_push(loop)
            t = context.get_time()
            if on_progress is not None:
                on_progress(loop.status, t, time.perf_counter() - wall0)
            gs = guard.get_guard_status(gctx)
            if gs.mode == "stopped":
                stop = gs.reason
                break
            if gs.status_age_s > hardware_config.status_timeout_s and gs.mode != "waiting":
                stop = f"IIWA_STATUS lost for {gs.status_age_s:.1f} s (hardware.status_timeout_s " \
                       f"{hardware_config.status_timeout_s:g} s)"
                guard.Stop(gctx, stop)
                break
            if loop.status.finished or (max_sim_s is not None and t >= max_sim_s - 1e-9):
                break
            pacer.advance_to(t + chunk_s if max_sim_s is None else min(t + chunk_s, max_sim_s))
    except KeyboardInterrupt:
        interrupted = True
        guard.Stop(gctx, "interrupted")
    if stop or interrupted:
        _hold(pacer, hardware_config.hold_on_exit_s)
    loop = planner.get_loop_state(pctx)
    outcome = RunOutcome(loop.status, loop, None, context.get_time(), time.perf_counter() - wall0, interrupted)
    return HardwareRun(outcome, stop, guard.get_guard_status(gctx), pacer.stats())


@dataclass
class DryRunResult:
    """The dry run's answer: the planner's status and state, the next push (a PushRecord, None
    when the planner finished first), the planned arm motion's duration (s) and phases, why the
    motion would be refused ('' when every command passes the guard's checks), and the pusher
    tip's path (k, 3) in metres."""

    status: object
    loop: object
    record: object
    motion_s: float
    phases: tuple
    problem: str
    tip_path_m: np.ndarray


def DryRun(diagram, simulator, *, timeout_s: float, chunk_s: float = 0.1) -> DryRunResult:
    """Simulate the diagram (built with ``send_commands=False``) until the planner decides its
    first push (or finishes, or ``timeout_s`` simulated seconds), then plan that push's arm motion
    from the measured position and check every command of it with the guard's limits."""
    from ..systems.push_motion import PushPlanError

    planner = diagram.GetSubsystemByName("planner")
    guard = diagram.GetSubsystemByName("command_guard")
    ctrl = diagram.GetSubsystemByName("push_controller")
    context = simulator.get_mutable_context()
    pctx = planner.GetMyContextFromRoot(context)
    LatchIiwaStatus(diagram, context)
    simulator.Initialize()
    while True:
        loop = planner.get_loop_state(pctx)
        t = context.get_time()
        if loop.status.finished or loop.command.id >= 0 or t >= timeout_s:
            break
        simulator.AdvanceTo(t + chunk_s)
    loop = planner.get_loop_state(pctx)
    if loop.command.id < 0:
        problem = "" if loop.status.finished else f"no push decided in {timeout_s:g} s"
        return DryRunResult(loop.status, loop, None, 0.0, (), problem, np.zeros((0, 3)))
    record = loop.records[-1]
    cmd = record.command
    q_now = np.asarray(diagram.GetSubsystemByName("station").GetOutputPort("iiwa.position_measured").Eval(
        diagram.GetSubsystemByName("station").GetMyContextFromRoot(context)), float)
    d = np.asarray(cmd.direction, float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    try:
        ctrl.planner.check_table(np.asarray(cmd.start_xy_m, float), d, cmd.distance_m)
        traj = ctrl.planner.plan_push(0.0, q_now, np.asarray(cmd.start_xy_m, float), d, cmd.distance_m)
    except PushPlanError as exc:
        return DryRunResult(loop.status, loop, record, 0.0, (), f"the push cannot be planned ({exc.fault}): "
                            f"{exc.detail}", np.zeros((0, 3)))
    times = np.arange(0.0, traj.end_time_s + 1e-9, guard.period_s)
    problem = guard.check(None, q_now)
    prev = q_now
    path = []
    for k, tk in enumerate(times):
        q = traj.value(float(tk))
        if not problem:
            why = guard.check(prev, q)
            if why:
                problem = f"at {tk:.2f} s into the motion ({traj.phase(float(tk))}): {why}"
        prev = q
        if k % 4 == 0:
            path.append(ctrl.tip_pose(q).translation().copy())
    phases = []
    for tk in times:
        ph = traj.phase(float(tk))
        if not phases or phases[-1] != ph:
            phases.append(ph)
    return DryRunResult(loop.status, loop, record, float(traj.end_time_s), tuple(phases), problem, np.array(path))


def DrawDryRun(meshcat, spec, result: DryRunResult, *, prefix: str = "dry_run") -> None:
    """Draw in Meshcat the estimated blocks (boxes at their observed poses), the goals, and the
    next push: the pusher tip's planned path (a line) and the fence at the push's start and end."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    from ..execution import AddGoalMarkers

    AddGoalMarkers(meshcat, spec.task, spec.meters_per_unit, prefix=f"{prefix}/goals")
    mpu = spec.meters_per_unit
    observed = result.loop.observed
    if observed is not None:
        for k, block in enumerate(spec.blocks):
            x, y, yaw = observed[k]
            sx, sy, sz = block.collision_size_m
            meshcat.SetObject(f"{prefix}/blocks/{k}", Box(sx, sy, sz), Rgba(0.2, 0.5, 0.9, 0.8))
            meshcat.SetTransform(f"{prefix}/blocks/{k}", RigidTransform(
                RotationMatrix.MakeZRotation(float(yaw)), [float(x) * mpu, float(y) * mpu, sz / 2]))
    if result.record is None:
        return
    if len(result.tip_path_m) >= 2:
        meshcat.SetLine(f"{prefix}/tip_path", result.tip_path_m.T, 2.0, Rgba(1.0, 0.5, 0.0, 1.0))
    cmd = result.record.command
    d = np.asarray(cmd.direction, float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    yaw = math.atan2(d[1], d[0])
    width = spec.scenario.pusher.width_m or 0.019
    for name, along, rgba in (("start", 0.0, Rgba(0.1, 0.8, 0.1, 0.9)), ("end", cmd.distance_m, Rgba(0.9, 0.1, 0.1, 0.9))):
        p = np.asarray(cmd.start_xy_m, float) + along * d
        meshcat.SetObject(f"{prefix}/fence_{name}", Box(0.006, float(width), 0.03), rgba)
        meshcat.SetTransform(f"{prefix}/fence_{name}", RigidTransform(
            RotationMatrix.MakeZRotation(yaw), [float(p[0]), float(p[1]), 0.018]))


__all__ = ["DrawDryRun", "DryRun", "DryRunResult", "HardwareRun", "LatchIiwaStatus", "RealTimePacer",
           "RunOnHardware", "WaitForIiwaStatus"]
