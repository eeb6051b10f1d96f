"""The push-by-push loop shared by the planner system and the plan player.

A :class:`PushLoop` LeafSystem sends one :class:`PushCommand` at a time to the PushController,
waits for the controller to report it done or aborted, then for an estimate newer than the end
of the push by ``settle_s``, checks the observation (blocks never seen, unseen too long, off the
table), and asks its subclass for the next push (:meth:`PushLoop.decide`). Deciding happens
inside a discrete update, so simulated time stands still while it plans. With ``confirm_s``
an observation within the goals' tolerances is confirmed before the run is called solved: the
estimates of the next ``confirm_s`` seconds (the blocks at rest) are averaged, and the run is
solved only if the average is TERMINAL for the goals the run must reach (``done_goals``: the
planner's tolerances less its goal margin); otherwise the loop goes on from the average. (A
single frame whose noise is comparable to that margin is almost never inside the tightened
tolerances for every block at once; the average is.) The loop never raises
out of the simulation: an error inside it ends the run as failed, with the error as the reason.

The loop's abstract state (:class:`LoopState`) holds where the run is: its phase, the command
in flight, the decider's memory (the plan and where execution is in it), counters and one
record per push (:class:`PushRecord`) for run logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from ...core.goals import Goals
from ...core.planning.forbidden import pose_errors
from ..perception.estimates import EstimatedPoses
from .push_controller import NO_COMMAND, PushCommand, PushStatus

MODES = ("planning", "executing", "solved", "failed")


@dataclass(frozen=True)
class RunSoFar:
    """What a resumed run did before this diagram started (:mod:`rearrange_drake.robot.resume`):
    pushes sent, simulated seconds, replans and repairs. The caps count them; the replan and
    repair counters (and so the plans' seeds) go on from them."""

    pushes_sent: int = 0
    sim_time_s: float = 0.0
    replans: int = 0
    repairs: int = 0


@dataclass(frozen=True)
class PlannerStatus:
    """What the loop reports (``planner_status``).

    ``mode``: planning (before the first push, or deciding), executing (a push in flight or
    settling), solved, failed (``reason`` says why, in one line; also a run that hit a cap).
    ``objects_at_goal`` of ``num_objects`` and ``cost`` of the latest observation;
    ``pushes_sent`` / ``pushes_done`` / ``pushes_aborted``; ``replans`` and ``repairs``;
    ``last_replan_wall_s``: wall seconds the last decision took; ``unconfirmed``: observations
    within the goals' tolerances that the average of the following estimates did not confirm
    (``confirm_s``);
    ``time_s``: when the status last changed (simulated seconds).
    """

    mode: str = "planning"
    objects_at_goal: int = 0
    num_objects: int = 0
    cost: float = math.nan
    pushes_sent: int = 0
    pushes_done: int = 0
    pushes_aborted: int = 0
    replans: int = 0
    repairs: int = 0
    last_replan_wall_s: float = 0.0
    unconfirmed: int = 0
    reason: str = ""
    time_s: float = 0.0

    @property
    def finished(self) -> bool:
        return self.mode in ("solved", "failed")


@dataclass(frozen=True)
class PushRecord:
    """One push of a run (problem units unless named otherwise).

    ``index``, ``kind`` (follow | repair | replan | plan), the ``command`` (SI) and the plan
    push (``start`` [x, y, theta], ``direction``, ``distance``, ``greedy``: steered towards the
    goal rather than a random push), ``planning_wall_s`` spent
    deciding it, ``predicted`` (n, 3) state after it; filled in when the push ends: ``fault``
    ('' or the controller's fault), ``detail``, ``retries``, ``observed`` (n, 3),
    ``error_mean_m`` / ``error_max_m`` / ``yaw_error_mean_rad`` / ``yaw_error_max_rad``
    (observed against predicted), ``objects_at_goal``, ``t_sent_s`` / ``t_end_s``; ``before``
    (n, 3): the observation the push was decided from; ``lost`` / ``gained``: ids of the blocks
    the push took out of / brought within their goals' tolerance (``before`` against
    ``observed``), and ``lost_unpredicted``: those of ``lost`` that ``predicted`` still had at
    goal (:func:`goal_changes`); ``planned_by``: the algorithm of the plan the push came from
    ('' where the loop does not say, e.g. a replayed plan).
    """

    index: int
    kind: str
    command: PushCommand
    start: tuple
    direction: tuple
    distance: float
    planning_wall_s: float
    predicted: np.ndarray | None
    t_sent_s: float
    greedy: bool = True
    fault: str = ""
    detail: str = ""
    retries: int = 0
    finished: bool = False
    observed: np.ndarray | None = None
    error_mean_m: float = math.nan
    error_max_m: float = math.nan
    yaw_error_mean_rad: float = math.nan
    yaw_error_max_rad: float = math.nan
    objects_at_goal: int = -1
    t_end_s: float = math.nan
    before: np.ndarray | None = None
    lost: tuple = ()
    gained: tuple = ()
    lost_unpredicted: tuple = ()
    planned_by: str = ""


def goal_changes(goals: Goals, block_ids, before: np.ndarray, observed: np.ndarray,
                 predicted: np.ndarray | None = None) -> tuple[tuple, tuple, tuple]:
    """(lost, gained, lost_unpredicted): ids (``block_ids[k]`` for state row k) of the blocks at
    goal in ``before`` and not in ``observed``, not at goal before and at goal after, and those
    of the lost ones that ``predicted`` (the surrogate's state after the push; None: none) still
    had at goal. Goal status as ``goals.status`` gives it (problem units)."""
    was, _ = goals.status(np.asarray(before, dtype=np.float64))
    now, _ = goals.status(np.asarray(observed, dtype=np.float64))
    lost = was & ~now
    unpredicted = np.zeros_like(lost)
    if predicted is not None:
        kept, _ = goals.status(np.asarray(predicted, dtype=np.float64))
        unpredicted = lost & kept
    def ids(mask):
        return tuple(int(block_ids[k]) for k in np.flatnonzero(mask))

    return ids(lost), ids(~was & now), ids(unpredicted)


@dataclass(frozen=True)
class LoopState:
    """The loop's abstract state. ``phase``: waiting (for the first full estimate), executing,
    settling, observing (averaging the estimates after a push, ``observe_s``), confirming
    (averaging the estimates after an observation within the goals' tolerances), solved, failed.
    ``confirm``: while observing or confirming, (start time s, sum of x, y, cos yaw, sin yaw
    per block (n, 4), frames averaged, time of the last frame s)."""

    phase: str = "waiting"
    command: PushCommand = NO_COMMAND
    memory: object = None
    status: PlannerStatus = PlannerStatus()
    records: tuple = ()
    t_push_end: float = math.nan
    observed: np.ndarray | None = None
    confirm: tuple | None = None

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        # Immutable by contract (frozen, arrays never written): Drake copies abstract state on
        # every update, and a deep copy would cost time growing with the run's records.
        return self


class PushLoop(LeafSystem):
    """Base of the planner system and the plan player (see the module docstring).

    ``task``: the run's task (goals resolved once); ``meters_per_unit``: problem units to
    metres; ``table_xy_bounds_m``: (xmin, xmax, ymin, ymax) of the table top (a block estimated
    outside fails the run); ``settle_s``, ``first_estimate_timeout_s``, ``max_unseen_s``,
    ``max_pushes``, ``max_sim_time_s``, ``period_s``, ``observe_s`` (0: decide from one estimate),
    ``confirm_s`` (0: a single TERMINAL observation ends the run): see :class:`~rearrange_drake.robot.closed_loop_config.ClosedLoopConfig`.
    ``so_far``: a resumed run's :class:`RunSoFar` (the caps on pushes and simulated time count it).

    Subclasses implement :meth:`start` and :meth:`decide`.
    """

    def __init__(self, *, task, meters_per_unit: float, table_xy_bounds_m, settle_s: float = 0.2,
                 first_estimate_timeout_s: float = 5.0, max_unseen_s: float = 30.0, max_pushes: int = 2000,
                 max_sim_time_s: float = 1800.0, period_s: float = 0.05, confirm_s: float = 0.0,
                 observe_s: float = 0.0, so_far: RunSoFar = RunSoFar()):
        super().__init__()
        self.so_far = so_far
        self.task = task
        self.goals = Goals(task)
        self.done_goals = self.goals  # the goals the run must reach (a subclass may tighten them)
        self.mpu = float(meters_per_unit)
        self.table = tuple(float(v) for v in table_xy_bounds_m)
        self.settle_s = float(settle_s)
        self.first_estimate_timeout_s = float(first_estimate_timeout_s)
        self.max_unseen_s = float(max_unseen_s)
        self.max_pushes = int(max_pushes)
        self.max_sim_time_s = float(max_sim_time_s)
        self.confirm_s = float(confirm_s)
        self.observe_s = float(observe_s)
        self.block_ids = [b.id for b in task.problem.blocks]
        self._est = self.DeclareAbstractInputPort(
            "estimated_poses", AbstractValue.Make(EstimatedPoses.never_seen(self.block_ids)))
        self._push_status = self.DeclareAbstractInputPort("push_status", AbstractValue.Make(PushStatus()))
        initial = LoopState(status=PlannerStatus(num_objects=self.goals.num_constrained))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("push_command", lambda: AbstractValue.Make(NO_COMMAND),
                                       self._calc_command, ticket)
        self.DeclareAbstractOutputPort("planner_status", lambda: AbstractValue.Make(PlannerStatus()),
                                       self._calc_status, ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period_s), 0.0, self._update)

    # ------------------------------------------------------------------ for subclasses
    def start(self, observed: np.ndarray, t: float):
        """The first decision: returns (kind, PlanStep or None, memory, planning_wall_s, reason)."""
        raise NotImplementedError

    def decide(self, observed: np.ndarray, memory, aborted: bool, t: float):
        """The next decision after a push; same return as :meth:`start`. Kind ``solved`` /
        ``failed`` (with a reason) ends the run."""
        raise NotImplementedError

    def counters(self, memory) -> tuple[int, int]:
        """(replans, repairs) so far, for the status."""
        return 0, 0

    def planned_by(self, memory) -> str:
        """The algorithm of the plan the push just decided comes from, for its record ('': none said)."""
        return ""

    def _over_time(self, t: float) -> bool:
        return t + self.so_far.sim_time_s > self.max_sim_time_s

    # ------------------------------------------------------------------ outputs
    def _calc_command(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().command)

    def _calc_status(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().status)

    def get_loop_state(self, context) -> LoopState:
        """The loop's state in ``context`` (this system's context)."""
        return context.get_abstract_state(self._state).get_value()

    # ------------------------------------------------------------------ update
    def _update(self, context, state):
        s: LoopState = context.get_abstract_state(self._state).get_value()
        if s.phase in ("solved", "failed"):
            return EventStatus.Succeeded()
        t = context.get_time()
        try:
            new = self._step(context, s, t)
        except Exception as exc:  # noqa: BLE001 - reported in the status, never raised into the simulator
            new = self._finish(s, t, "failed", f"internal error: {type(exc).__name__}: {' '.join(str(exc).split())}")
        if new is not s:
            state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def _step(self, context, s: LoopState, t: float) -> LoopState:
        est: EstimatedPoses = self._est.Eval(context) if self._est.HasValue(context) else None
        if s.phase == "waiting":
            return self._wait_first(s, est, t)
        if s.phase == "executing":
            st: PushStatus = self._push_status.Eval(context) if self._push_status.HasValue(context) else PushStatus()
            if st.last_push_id == s.command.id and st.mode in ("done", "aborted"):
                records = list(s.records)
                records[-1] = replace(records[-1], fault=st.fault if st.mode == "aborted" else "",
                                      detail=st.detail, retries=st.retries, t_end_s=t)
                status = replace(s.status, pushes_done=st.pushes_done, pushes_aborted=st.pushes_aborted, time_s=t)
                return replace(s, phase="settling", t_push_end=t, records=tuple(records), status=status)
            if self._over_time(t):
                return self._finish(s, t, "failed", f"simulated time cap reached ({self.max_sim_time_s:.0f} s) "
                                                    f"during push {s.command.id + self.so_far.pushes_sent}")
            return s
        if s.phase == "settling":
            if est is None or not (est.time_s >= s.t_push_end + self.settle_s - 1e-9):
                if t > s.t_push_end + self.settle_s + self.max_unseen_s:
                    return self._finish(s, t, "failed", f"no estimate newer than the end of push {s.command.id + self.so_far.pushes_sent} "
                                                        f"in {t - s.t_push_end:.1f} s (the estimator stopped?)")
                if self._over_time(t):
                    return self._finish(s, t, "failed", f"simulated time cap reached ({self.max_sim_time_s:.0f} s)")
                return s
            x, problem = self._observe(est, t)
            if problem:
                return self._finish(self._close_record(s, x), t, "failed", problem)
            if self.observe_s > 0:
                return replace(s, phase="observing", confirm=(t, _frame(x), 1, est.time_s))
            return self._after_push(s, x, t, est.time_s)
        if s.phase == "observing":
            return self._average_observation(s, est, t)
        if s.phase == "confirming":
            return self._confirm(s, est, t)
        return s

    def _after_push(self, s: LoopState, x: np.ndarray, t: float, est_time_s: float) -> LoopState:
        """The push's observation ``x`` (one estimate or an average): close its record, then
        confirm, solved, or the next decision."""
        s = self._close_record(s, x)
        if self.confirm_s > 0 and self.goals.is_terminal(x):
            return replace(s, phase="confirming", observed=x, confirm=(t, _frame(x), 1, est_time_s))
        if self.done_goals.is_terminal(x):
            return self._finish(replace(s, observed=x), t, "solved", "")
        return self._continue(s, x, t)

    def _accumulate(self, s: LoopState, est: EstimatedPoses | None, t: float):
        """Add a newer estimate to the running average in ``s.confirm``; returns (state, failure
        reason or '')."""
        t0, total, n, last = s.confirm
        if est is not None and est.time_s > last + 1e-9:
            x, problem = self._observe(est, t)
            if problem:
                return s, problem
            s = replace(s, confirm=(t0, total + _frame(x), n + 1, est.time_s))
        return s, ""

    def _average_observation(self, s: LoopState, est: EstimatedPoses | None, t: float) -> LoopState:
        """Average the estimates for ``observe_s`` after a push has settled, then go on from the average."""
        s, problem = self._accumulate(s, est, t)
        if problem:
            return self._finish(self._close_record(replace(s, confirm=None), _mean_frame(s.confirm)), t, "failed",
                                problem)
        t0, total, n, last = s.confirm
        if t < t0 + self.observe_s - 1e-9:
            return s
        return self._after_push(replace(s, phase="settling", confirm=None), _mean_frame(s.confirm), t, last)

    def _continue(self, s: LoopState, x: np.ndarray, t: float) -> LoopState:
        """After a push (observation ``x``, not TERMINAL): the caps, then the next decision."""
        if s.status.pushes_sent + self.so_far.pushes_sent >= self.max_pushes:
            return self._finish(replace(s, observed=x), t, "failed", f"push cap reached ({self.max_pushes} pushes)")
        if self._over_time(t):
            return self._finish(replace(s, observed=x), t, "failed",
                                f"simulated time cap reached ({self.max_sim_time_s:.0f} s)")
        aborted = bool(s.records and s.records[-1].fault)
        return self._apply(s, x, t, *self.decide(x, s.memory, aborted, t))

    def _confirm(self, s: LoopState, est: EstimatedPoses | None, t: float) -> LoopState:
        """Average the estimates for ``confirm_s`` after an observation within the goals' tolerances;
        then solved, or go on from the average."""
        s, problem = self._accumulate(s, est, t)
        if problem:
            return self._finish(replace(s, confirm=None), t, "failed", problem)
        t0 = s.confirm[0]
        if t < t0 + self.confirm_s - 1e-9:
            return s
        xa = _mean_frame(s.confirm)
        s = replace(s, phase="settling", confirm=None, observed=xa)
        if self.done_goals.is_terminal(xa):
            return self._finish(s, t, "solved", "")
        s = replace(s, status=replace(s.status, unconfirmed=s.status.unconfirmed + 1))
        if s.memory is None and not s.records:  # the first observation: the first plan
            return self._apply(s, xa, t, *self.start(xa, t))
        return self._continue(s, xa, t)

    def _wait_first(self, s: LoopState, est: EstimatedPoses | None, t: float) -> LoopState:
        seen = est.ever_seen if est is not None else np.zeros(len(self.block_ids), bool)
        if est is None or not seen.all():
            if t >= self.first_estimate_timeout_s:
                missing = [self.block_ids[k] for k in np.flatnonzero(~seen)]
                names = ", ".join(map(str, missing[:8])) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
                return self._finish(s, t, "failed", f"block{'s' if len(missing) > 1 else ''} {names} never seen "
                                                    f"in {self.first_estimate_timeout_s:.1f} s of estimates")
            return s
        x, problem = self._observe(est, t)
        if problem:
            return self._finish(s, t, "failed", problem)
        if self.confirm_s > 0 and self.goals.is_terminal(x):
            return replace(s, phase="confirming", observed=x, confirm=(t, _frame(x), 1, est.time_s))
        if self.done_goals.is_terminal(x):
            return self._finish(replace(s, observed=x), t, "solved", "")
        return self._apply(s, x, t, *self.start(x, t))

    def _observe(self, est: EstimatedPoses, t: float):
        """(n, 3) problem-unit state from the estimate, and a failure reason ('' if none)."""
        rows = [est.index(b) for b in self.block_ids]
        poses = np.asarray(est.poses, float)[rows]
        last = np.asarray(est.last_seen_s, float)[rows]
        x = np.column_stack([poses[:, 0] / self.mpu, poses[:, 1] / self.mpu, poses[:, 2]])
        never = [self.block_ids[k] for k in np.flatnonzero(~np.isfinite(last))]
        if never:
            return x, f"block {never[0]} has no estimate"
        age = est.time_s - last
        old = np.flatnonzero(age > self.max_unseen_s)
        if len(old):
            k = int(old[0])
            return x, (f"block {self.block_ids[k]} not seen for {age[k]:.1f} s (last at x={poses[k, 0]:.3f}, "
                       f"y={poses[k, 1]:.3f} m): tipped over, lifted or out of the cameras' view")
        x0, x1, y0, y1 = self.table
        off = np.flatnonzero((poses[:, 0] < x0) | (poses[:, 0] > x1) | (poses[:, 1] < y0) | (poses[:, 1] > y1))
        if len(off):
            k = int(off[0])
            return x, f"block {self.block_ids[k]} left the table (x={poses[k, 0]:.3f}, y={poses[k, 1]:.3f} m)"
        return x, ""

    def _close_record(self, s: LoopState, x: np.ndarray) -> LoopState:
        if not s.records or s.records[-1].finished:
            return replace(s, observed=x)
        r = s.records[-1]
        at_goal = int(self.goals.num_at_goal(x))
        kw = dict(finished=True, observed=x, objects_at_goal=at_goal)
        if r.before is not None:
            kw["lost"], kw["gained"], kw["lost_unpredicted"] = goal_changes(self.goals, self.block_ids, r.before, x,
                                                                            r.predicted)
        if r.predicted is not None:
            pos, yaw = pose_errors(self.task, x, r.predicted)
            kw.update(error_mean_m=float(pos.mean() * self.mpu), error_max_m=float(pos.max() * self.mpu),
                      yaw_error_mean_rad=float(yaw.mean()), yaw_error_max_rad=float(yaw.max()))
        records = s.records[:-1] + (replace(r, **kw),)
        status = replace(s.status, objects_at_goal=at_goal, cost=float(self.goals.cost(x)))
        return replace(s, records=records, observed=x, status=status)

    def _apply(self, s: LoopState, x: np.ndarray, t: float, kind: str, step, memory, wall_s: float,
               reason: str) -> LoopState:
        replans, repairs = self.counters(memory)
        status = replace(s.status, objects_at_goal=int(self.goals.num_at_goal(x)), cost=float(self.goals.cost(x)),
                         replans=replans, repairs=repairs, last_replan_wall_s=float(wall_s), time_s=t)
        s = replace(s, memory=memory, status=status, observed=x)
        if kind in ("solved", "failed"):
            return self._finish(s, t, kind, reason)
        push = step.push
        cmd = PushCommand(id=s.command.id + 1 if s.command.id >= 0 else 0,
                          start_xy_m=(push.start[0] * self.mpu, push.start[1] * self.mpu),
                          direction=(float(push.direction[0]), float(push.direction[1])),
                          distance_m=float(step.distance) * self.mpu)
        record = PushRecord(index=cmd.id, kind=kind, command=cmd, start=tuple(float(v) for v in push.start),
                            direction=tuple(float(v) for v in push.direction), distance=float(step.distance),
                            planning_wall_s=float(wall_s), predicted=step.state, t_sent_s=t,
                            greedy=bool(push.greedy), before=np.array(x, dtype=np.float64),
                            planned_by=self.planned_by(memory))
        status = replace(status, mode="executing", pushes_sent=status.pushes_sent + 1, reason=reason)
        return replace(s, phase="executing", command=cmd, status=status, records=s.records + (record,))

    def _finish(self, s: LoopState, t: float, mode: str, reason: str) -> LoopState:
        return replace(s, phase=mode, status=replace(s.status, mode=mode, reason=reason, time_s=t))


def _frame(x: np.ndarray) -> np.ndarray:
    """One observation (n, 3) as summable rows (x, y, cos yaw, sin yaw)."""
    return np.column_stack([x[:, 0], x[:, 1], np.cos(x[:, 2]), np.sin(x[:, 2])])


def _mean_frame(average: tuple) -> np.ndarray:
    """The (n, 3) mean of a running average (start, sum of frames, count, last time): x and y
    averaged, yaw the circular mean."""
    _, total, n, _ = average
    mean = total / n
    return np.column_stack([mean[:, 0], mean[:, 1], np.arctan2(mean[:, 3], mean[:, 2])])


__all__ = ["LoopState", "MODES", "PlannerStatus", "PushLoop", "PushRecord", "RunSoFar"]
