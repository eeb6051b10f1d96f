"""ArmPushSim: the simulated station with a PushController, one push at a time.

Used by ``rearrange sim`` and ``benchmarks/surrogate_vs_drake.py``. The diagram is the
station (:func:`rearrange_drake.robot.station.MakeRearrangementStation`, simulation) with the
PushController commanding ``iiwa.position`` from ``iiwa.position_measured`` and
``contact_results`` (fence contact detection), zero feed-forward torque, and optionally a
MeshcatVisualizer on the station's ``query_object`` (so a caller can record it).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from .. import arm_model as am
from .push_controller import (MakeArmControllerPlant, PushCommand, PushController, PushControllerParams,
                              PushStatus)


class ArmPushSim:
    """The station plus a PushController, simulated push by push.

    ``scenario``: a Scenario; ``task``: the Task whose initial state places the blocks
    (default the scenario's); ``meshcat``: a Meshcat to visualize in (a MeshcatVisualizer
    is added on ``query_object``; ``self.visualizer``); ``controller``: overrides of
    :class:`PushControllerParams` fields.
    """

    def __init__(self, scenario, task=None, *, meshcat=None, controller: dict | None = None,
                 realtime_rate: float = 0.0):
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantVectorSource

        from ..station import MakeRearrangementStation
        from ..station_spec import ResolveStationSpec

        self.scenario = scenario
        self.spec = ResolveStationSpec(scenario, task=task)
        self.problem, self.task, self.mpu = self.spec.problem, self.spec.task, self.spec.meters_per_unit
        builder = DiagramBuilder()
        station = builder.AddSystem(MakeRearrangementStation(scenario, meshcat=None, spec=self.spec))
        station.set_name("station")
        self.station = station
        plant = station.GetSubsystemByName("plant")
        self.plant = plant
        fence_ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(am.PUSHER_BODY))
        self.params = PushControllerParams.from_spec(self.spec, **(controller or {}))
        ctrl = builder.AddSystem(PushController(MakeArmControllerPlant(self.spec), self.params,
                                                fence_geometry_ids=fence_ids))
        ctrl.set_name("push_controller")
        self.controller = ctrl
        builder.Connect(ctrl.GetOutputPort("position"), station.GetInputPort("iiwa.position"))
        builder.Connect(station.GetOutputPort("iiwa.position_measured"), ctrl.GetInputPort("position_measured"))
        builder.Connect(station.GetOutputPort("contact_results"), ctrl.GetInputPort("contact_results"))
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), station.GetInputPort("iiwa.feedforward_torque"))
        builder.ExportInput(ctrl.GetInputPort("push_command"), "push_command")
        self.visualizer = None
        if meshcat is not None:
            from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

            self.visualizer = MeshcatVisualizer.AddToBuilder(
                builder, station.GetOutputPort("query_object"), meshcat, MeshcatVisualizerParams())
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.simulator.set_target_realtime_rate(float(realtime_rate))
        self.context = self.simulator.get_mutable_context()
        self._cmd_port = self.diagram.GetInputPort("push_command")
        self._cmd_port.FixValue(self.context, PushCommand())
        self.simulator.Initialize()
        self.wall_s = 0.0

    # ------------------------------------------------------------------ state
    @property
    def time_s(self) -> float:
        return self.context.get_time()

    def block_poses_world(self) -> np.ndarray:
        """(n, 3) ground-truth x_m, y_m, yaw_rad in block-id order."""
        st_ctx = self.station.GetMyContextFromRoot(self.context)
        return np.asarray(self.station.GetOutputPort("block_poses").Eval(st_ctx), float).reshape(-1, 3).copy()

    def block_state(self) -> np.ndarray:
        """(n, 3) block poses in problem units (x, y / metres per unit, yaw rad)."""
        p = self.block_poses_world()
        return np.column_stack([p[:, 0] / self.mpu, p[:, 1] / self.mpu, p[:, 2]])

    def block_heights_m(self) -> np.ndarray:
        """(n,) height of each block's centre above the table (tipped or lifted blocks show)."""
        pctx = self.plant.GetMyContextFromRoot(self.context)
        return np.array([self.plant.EvalBodyPoseInWorld(pctx, self.plant.GetBodyByName(f"block_{b.id}"))
                         .translation()[2] for b in self.problem.blocks])

    def status(self) -> PushStatus:
        return self.controller.GetOutputPort("push_status").Eval(self.controller.GetMyContextFromRoot(self.context))

    # ------------------------------------------------------------------ pushes
    def command_from_plan(self, push_id: int, push: dict) -> PushCommand:
        """A plan push (problem units) as a PushCommand (SI)."""
        s, d = push["start"], push["direction"]
        return PushCommand(id=int(push_id), start_xy_m=(s[0] * self.mpu, s[1] * self.mpu),
                           direction=(float(d[0]), float(d[1])), distance_m=float(push["distance"]) * self.mpu)

    def execute(self, cmd: PushCommand, *, t_max_s: float = 60.0, chunk_s: float = 0.05,
                progress: Callable[[Any], None] | None = None) -> PushStatus:
        """Run until the controller reports the push ``cmd`` done or aborted (or ``t_max_s``
        of simulated time pass: then the returned status is still busy)."""
        self._cmd_port.FixValue(self.context, cmd)
        t0 = self.time_s
        w0 = time.perf_counter()
        st = self.status()
        try:
            while self.time_s - t0 < t_max_s:
                self.simulator.AdvanceTo(self.time_s + chunk_s)
                st = self.status()
                if progress is not None:
                    progress(st)
                if st.last_push_id == cmd.id and st.mode in ("done", "aborted"):
                    break
        finally:
            self.wall_s += time.perf_counter() - w0
        return st

    def settle(self, duration_s: float = 0.2) -> None:
        """Simulate ``duration_s`` with no new command (the arm holds its posture)."""
        w0 = time.perf_counter()
        self.simulator.AdvanceTo(self.time_s + duration_s)
        self.wall_s += time.perf_counter() - w0


def angle_error(a, b, period: float) -> np.ndarray:
    """|a - b| wrapped to [0, period / 2] (a square block's period is pi / 2)."""
    d = np.mod(np.asarray(a, float) - np.asarray(b, float) + period / 2, period) - period / 2
    return np.abs(d)


def block_periods(problem) -> np.ndarray:
    """Rotational symmetry period (rad) of each block (2 pi / symmetry)."""
    return np.array([2 * math.pi / max(1, int(getattr(b, "symmetry", 1))) for b in problem.blocks])
