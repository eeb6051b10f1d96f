"""PlanarPushWorld: a planar push simulator standing in for the robot and its cameras.

It has the ports of the PushController and the estimator together (``push_command`` in;
``push_status`` and ``estimated_poses`` out), so the planner system can close the loop on it
without the arm or the Drake plant: each new command is rolled out in full on a push engine
(the quasi-static surrogate or Box2D; with ``engine="box2d"`` the surrogate plans and Box2D
executes), takes ``push_duration_s`` of simulated time, and the blocks are observed every
``period_s`` with Gaussian noise. Blocks may go anywhere on the table (the planner's region
rules do not bind the world). Faults for tests: pushes ``unreachable(command)`` says the arm
cannot do are aborted; blocks in ``hidden`` are not observed (never, or during given time
intervals); ``teleport`` moves blocks at a given time (e.g. off the table); after
``observe_until_s`` no new estimate is published (a stopped estimator).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from ...core.planning.planner import set_regions
from ...core.surrogate.base import RolloutStatus
from ...core.surrogate.registry import make_engine
from ..perception.estimates import EstimatedPoses
from .push_controller import NO_COMMAND, PushCommand, PushStatus


@dataclass(frozen=True)
class _World:
    state: np.ndarray
    status: PushStatus = PushStatus()
    busy_until: float = -math.inf
    pending: PushStatus | None = None
    estimate: EstimatedPoses | None = None
    frame: int = 0
    teleported: bool = False

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):  # immutable by contract: no copy on every update
        return self


class PlanarPushWorld(LeafSystem):
    """The planar world (see the module docstring).

    .. pydrake_system::

        name: PlanarPushWorld
        input_ports:
        - push_command
        output_ports:
        - push_status
        - estimated_poses

    ``task``: the world starts at ``task.initial_state`` (problem units); ``meters_per_unit``
    converts commands (SI) and estimates (SI); ``table_xy_bounds_m`` bounds where blocks and
    pusher may go; ``noise_m`` / ``noise_rad``: standard deviation of the observation noise;
    ``seed`` seeds the noise (frame k uses ``[seed, k]``).

    Fault injection: ``unreachable(command) -> bool``: the push is aborted (fault
    ``unreachable``) without moving anything. ``hidden``: block ids that are never observed
    (an iterable), or a mapping block id -> ``(t_start, t_end)`` (or a list of such intervals;
    ``t_end`` may be ``math.inf``) of simulated seconds during which the block is not observed
    (its estimate keeps the last observed pose). ``teleport``: ``(t, {block id: [x, y, theta]})``
    moves the blocks (problem units) once, at the first update at or after ``t``.
    ``observe_until_s``: no estimate is published after this simulated time.
    """

    def __init__(self, *, task, meters_per_unit: float, table_xy_bounds_m, engine: str = "quasistatic",
                 push_duration_s: float = 1.0, period_s: float = 0.1, noise_m: float = 0.0, noise_rad: float = 0.0,
                 seed: int = 0, unreachable: Callable[[PushCommand], bool] | None = None, hidden=(),
                 teleport: tuple[float, dict] | None = None, observe_until_s: float = math.inf):
        super().__init__()
        self.task = task
        self.mpu = float(meters_per_unit)
        table = np.asarray(table_xy_bounds_m, dtype=np.float64) / self.mpu
        self.engine = make_engine(engine, task, block_region="workspace")
        set_regions(self.engine, pusher_bounds=table, block_bounds=table)
        self.push_duration_s = float(push_duration_s)
        self.noise = (float(noise_m) / self.mpu, float(noise_rad))
        self.seed = int(seed)
        self.unreachable = unreachable
        self.hidden = _hidden_intervals(hidden)
        self.teleport = teleport
        self.observe_until_s = float(observe_until_s)
        self.ids = np.array([b.id for b in task.problem.blocks], dtype=int)
        self._cmd = self.DeclareAbstractInputPort("push_command", AbstractValue.Make(NO_COMMAND))
        initial = _World(state=np.array(task.initial_state, dtype=np.float64),
                         estimate=EstimatedPoses.never_seen(self.ids))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("push_status", lambda: AbstractValue.Make(PushStatus()),
                                       lambda c, o: o.set_value(self._get(c).status), ticket)
        self.DeclareAbstractOutputPort("estimated_poses", lambda: AbstractValue.Make(initial.estimate),
                                       lambda c, o: o.set_value(self._get(c).estimate), ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period_s), 0.0, self._update)

    def _get(self, context) -> _World:
        return context.get_abstract_state(self._state).get_value()

    def true_state(self, context) -> np.ndarray:
        """(n, 3) the world's block poses in problem units (ground truth)."""
        return self._get(context).state.copy()

    def warmup(self) -> float:
        return self.engine.warmup()

    def is_hidden(self, block_id: int, t: float) -> bool:
        """Block ``block_id`` is not observed at simulated time ``t`` (see ``hidden``)."""
        return any(t0 <= t < t1 for t0, t1 in self.hidden.get(int(block_id), ()))

    def _update(self, context, state):
        w = self._get(context)
        t = context.get_time()
        if self.teleport is not None and not w.teleported and t >= self.teleport[0]:
            x = w.state.copy()
            for block, pose in self.teleport[1].items():
                x[int(block)] = pose
            w = replace(w, state=x, teleported=True)
        if w.pending is not None and t >= w.busy_until:
            w = replace(w, status=w.pending, pending=None)
        cmd = self._cmd.Eval(context) if self._cmd.HasValue(context) else NO_COMMAND
        if w.pending is None and cmd.id >= 0 and cmd.id != w.status.last_push_id:
            w = self._execute(w, cmd, t)
        if t <= self.observe_until_s:  # after it the estimator has stopped: its last estimate stays
            w = replace(w, estimate=self._observe(w, t), frame=w.frame + 1)
        state.get_mutable_abstract_state(self._state).set_value(w)
        return EventStatus.Succeeded()

    def _execute(self, w: _World, cmd: PushCommand, t: float) -> _World:
        st = w.status
        busy = replace(st, mode="busy", last_push_id=cmd.id, fault="", detail="", retries=0)
        if self.unreachable is not None and self.unreachable(cmd):
            done = replace(st, mode="aborted", last_push_id=cmd.id, fault="unreachable", detail="test fault",
                           pushes_aborted=st.pushes_aborted + 1)
            return replace(w, status=busy, pending=done, busy_until=t + 0.1 * self.push_duration_s)
        d = np.asarray(cmd.direction, dtype=np.float64)
        d = d / np.hypot(*d)
        start = (cmd.start_xy_m[0] / self.mpu, cmd.start_xy_m[1] / self.mpu)
        r = self.engine.push(w.state, start, d, cmd.distance_m / self.mpu, greedy=False)
        if r.status == RolloutStatus.START_IN_COLLISION:  # the fence would start on a block
            done = replace(st, mode="aborted", last_push_id=cmd.id, fault="fence_on_block",
                           detail="the pusher's start overlaps a block", pushes_aborted=st.pushes_aborted + 1)
            return replace(w, status=busy, pending=done, busy_until=t + 0.2 * self.push_duration_s)
        done = replace(st, mode="done", last_push_id=cmd.id, fault="", detail="", pushes_done=st.pushes_done + 1)
        return replace(w, state=r.state.copy(), status=busy, pending=done, busy_until=t + self.push_duration_s)

    def _observe(self, w: _World, t: float) -> EstimatedPoses:
        prev = w.estimate
        rng = np.random.default_rng([self.seed, w.frame])
        noisy = w.state + np.column_stack([rng.normal(0, self.noise[0], (len(w.state), 2)),
                                           rng.normal(0, self.noise[1], len(w.state))]) if any(self.noise) else w.state
        seen = np.array([not self.is_hidden(int(b), t) for b in self.ids])
        poses = np.where(seen[:, None], np.column_stack([noisy[:, :2] * self.mpu, noisy[:, 2]]), prev.poses)
        last = np.where(seen, t, prev.last_seen_s)
        return EstimatedPoses(ids=self.ids, poses=poses, last_seen_s=last, seen_now=seen, time_s=t)


def _hidden_intervals(hidden) -> dict[int, tuple[tuple[float, float], ...]]:
    """``hidden`` as block id -> intervals [t_start, t_end) of simulated seconds."""
    if not isinstance(hidden, dict):
        return {int(b): ((-math.inf, math.inf),) for b in hidden}
    out = {}
    for block, spans in hidden.items():
        spans = list(spans)
        if len(spans) == 2 and all(isinstance(v, numbers.Real) for v in spans):
            spans = [spans]  # one (t_start, t_end) pair
        intervals = []
        for span in spans:
            t0, t1 = (float(v) for v in span)
            if not t0 <= t1:
                raise ValueError(f"hidden interval of block {block} must have t_start <= t_end, got {span!r}")
            intervals.append((t0, t1))
        out[int(block)] = tuple(intervals)
    return out


def RunPlanarLoop(loop, world: PlanarPushWorld, *, max_sim_s: float = 1e9, chunk_s: float = 1.0):
    """Connect ``loop`` (a RearrangementPlanner or PlanPlayer) to ``world``, simulate until the
    loop finishes or ``max_sim_s`` simulated seconds pass, and return (PlannerStatus, the loop's
    LoopState, the world's true final state in problem units, simulated seconds)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    builder.AddNamedSystem("planner", loop)
    builder.AddNamedSystem("world", world)
    builder.Connect(loop.GetOutputPort("push_command"), world.GetInputPort("push_command"))
    builder.Connect(world.GetOutputPort("push_status"), loop.GetInputPort("push_status"))
    builder.Connect(world.GetOutputPort("estimated_poses"), loop.GetInputPort("estimated_poses"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    loop_ctx = loop.GetMyContextFromRoot(context)
    simulator.Initialize()
    while True:
        status = loop.GetOutputPort("planner_status").Eval(loop_ctx)
        if status.finished or context.get_time() >= max_sim_s:
            break
        simulator.AdvanceTo(min(context.get_time() + chunk_s, max_sim_s))
    return (status, loop.get_loop_state(loop_ctx), world.true_state(world.GetMyContextFromRoot(context)),
            context.get_time())


__all__ = ["PlanarPushWorld", "RunPlanarLoop"]
