"""MakeRearrangementDiagram: station -> estimator -> planner -> PushController -> station.

One diagram for the whole job, simulated or on hardware::

    scenario = LoadScenario(filename="smoke")
    diagram = MakeRearrangementDiagram(scenario)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    planner = diagram.GetSubsystemByName("planner")
    planner.warmup()
    ...  # AdvanceTo until diagram output "planner_status" is solved or failed

Subsystems: ``station`` (:func:`~rearrange_drake.robot.station.MakeRearrangementStation`, whose
``estimated_poses`` come from the scenario's estimator), ``planner`` (a
:class:`~rearrange_drake.robot.systems.rearrangement_planner.RearrangementPlanner`, or with
``plan=`` a :class:`~rearrange_drake.robot.systems.plan_player.PlanPlayer` replaying the plan
open loop), ``push_controller``, with a Meshcat a ``meshcat_visualizer``, and in simulation with
the ``apriltag`` estimator an ``estimation_gate``
(:class:`~rearrange_drake.robot.systems.estimation_gate.EstimationGate`: no renders while a push
executes, unless ``closed_loop.estimate_while_pushing``).

Exported ports: outputs ``planner_status``, ``push_command``, ``push_status``; in simulation also
``block_poses`` (ground truth, 3n: x_m, y_m, yaw_rad). On hardware (``hardware=True``) the
station is the LCM interface to the arm, a ``command_guard``
(:class:`~rearrange_drake.robot.hardware.command_guard.CommandGuard`: limit checks, holds on
stale ``IIWA_STATUS`` or estimates) stands between the controller and the station, and with the
``apriltag`` estimator a ``pose_estimator`` reads the hardware cameras
(:func:`~rearrange_drake.robot.hardware.cameras.AddScenarioHardwareCameras`: camera files,
images over LCM or from OpenCV VideoCapture); with ``ground_truth`` the planner's
``estimated_poses`` is exported as an input of the diagram instead, for an outside estimator.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from .closed_loop_config import closed_loop_errors
from .station_spec import ResolveStationSpec, StationSpec


def MakeRearrangementDiagram(scenario, *, meshcat=None, hardware: bool = False, plan: dict | None = None,
                             spec: StationSpec | None = None, lcm=None, controller: dict | None = None,
                             send_commands: bool = True, video: dict | None = None, clock="wall", so_far=None):
    """Build the closed-loop (or, with ``plan``, the plan-replay) diagram for ``scenario``.

    - ``meshcat``: a ``pydrake.geometry.Meshcat`` to draw the simulation in (simulation only).
    - ``hardware``: the LCM station instead of the simulated plant.
    - ``plan``: a plan read with :func:`rearrange_drake.core.plan_io.read_plan`, replayed open loop.
    - ``spec``: the scenario already resolved (:func:`ResolveStationSpec`; e.g. with the plan's task,
      or :func:`~rearrange_drake.robot.resume.ResumedSpec` for a resumed run).
    - ``so_far``: a resumed run's :class:`~rearrange_drake.robot.systems.push_loop.RunSoFar`
      (closed loop only): the planner's caps and counters go on from it.
    - ``lcm``: the hardware station's DrakeLcmInterface (default: ``scenario.lcm_buses["default"]``).
    - ``controller``: overrides of :class:`PushControllerParams` fields (on hardware over
      :data:`~rearrange_drake.robot.hardware.config.HARDWARE_CONTROLLER_DEFAULTS`).
    - hardware only: ``send_commands`` False builds no ``IIWA_COMMAND`` publisher (a dry run);
      ``video``: camera name -> VideoCapture source, overriding ``scenario.hardware.cameras``;
      ``clock``: the CommandGuard's clock for ``IIWA_STATUS`` freshness (``"wall"``, or None
      for the simulated time).

    Raises InputError naming the scenario field for invalid closed-loop settings.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from . import arm_model as am
    from .station import MakeRearrangementStation
    from .systems.plan_player import PlanPlayer, steps_from_plan
    from .systems.push_controller import MakeArmControllerPlant, PushController, PushControllerParams
    from .systems.rearrangement_planner import RearrangementPlanner

    config = scenario.closed_loop
    for key, message in closed_loop_errors(config):
        raise InputError(scenario.source or "<scenario>", f"closed_loop.{key}", message)
    spec = spec if spec is not None else ResolveStationSpec(scenario)
    builder = DiagramBuilder()
    if hardware and lcm is None:
        lcm = _bus_lcm(scenario, scenario.arm.driver.lcm_bus, "arm.driver.lcm_bus")
    station = builder.AddNamedSystem("station", MakeRearrangementStation(
        scenario, meshcat=None, hardware=hardware, spec=spec, lcm=lcm, send_commands=send_commands))

    fence_ids = ()
    if not hardware:
        plant = station.GetSubsystemByName("plant")
        fence_ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(am.PUSHER_BODY))
    if hardware:
        from .hardware.config import HARDWARE_CONTROLLER_DEFAULTS

        controller = {**HARDWARE_CONTROLLER_DEFAULTS, **dict(controller or {})}
    params = PushControllerParams.from_spec(spec, **dict(controller or {}))
    ctrl = builder.AddNamedSystem("push_controller", PushController(MakeArmControllerPlant(spec), params,
                                                                   fence_geometry_ids=fence_ids))
    loop_kwargs = dict(task=spec.task, meters_per_unit=spec.meters_per_unit, table_xy_bounds_m=spec.table_xy_bounds_m)
    if plan is not None and so_far is not None:
        raise ValueError("so_far resumes the closed loop; a replayed plan cannot be resumed")
    if plan is not None:
        loop = PlanPlayer(steps_from_plan(plan), settle_s=config.settle_s,
                          first_estimate_timeout_s=config.first_estimate_timeout_s, max_unseen_s=config.max_unseen_s,
                          max_pushes=config.max_pushes, max_sim_time_s=config.max_sim_time_s,
                          period_s=config.period_s, **loop_kwargs)
    else:
        extra = {} if so_far is None else {"so_far": so_far}
        loop = RearrangementPlanner(config=config, seed=scenario.seed, hardware=hardware, **extra, **loop_kwargs)
    builder.AddNamedSystem("planner", loop)

    if not hardware:
        builder.Connect(station.GetOutputPort("iiwa.position_measured"), ctrl.GetInputPort("position_measured"))
    zero = builder.AddNamedSystem("zero_feedforward_torque", ConstantVectorSource(np.zeros(7)))
    builder.Connect(zero.get_output_port(), station.GetInputPort("iiwa.feedforward_torque"))
    builder.Connect(loop.GetOutputPort("push_command"), ctrl.GetInputPort("push_command"))
    if hardware:
        _add_hardware_loop(builder, scenario, spec, station, ctrl, loop, lcm, video=video, clock=clock)
    else:
        builder.Connect(ctrl.GetOutputPort("position"), station.GetInputPort("iiwa.position"))
        builder.Connect(ctrl.GetOutputPort("push_status"), loop.GetInputPort("push_status"))
        builder.Connect(station.GetOutputPort("contact_results"), ctrl.GetInputPort("contact_results"))
        builder.Connect(station.GetOutputPort("estimated_poses"), loop.GetInputPort("estimated_poses"))
        if station.HasInputPort("estimation_enabled") and not config.estimate_while_pushing:
            from .systems.estimation_gate import EstimationGate

            gate = builder.AddNamedSystem("estimation_gate", EstimationGate())
            builder.Connect(ctrl.GetOutputPort("push_status"), gate.GetInputPort("push_status"))
            builder.Connect(gate.GetOutputPort("estimation_enabled"), station.GetInputPort("estimation_enabled"))
        builder.ExportOutput(station.GetOutputPort("block_poses"), "block_poses")
        if meshcat is not None:
            from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

            viz = MeshcatVisualizer.AddToBuilder(builder, station.GetOutputPort("query_object"), meshcat,
                                                 MeshcatVisualizerParams())
            viz.set_name("meshcat_visualizer")
    builder.ExportOutput(loop.GetOutputPort("planner_status"), "planner_status")
    builder.ExportOutput(loop.GetOutputPort("push_command"), "push_command")
    builder.ExportOutput(ctrl.GetOutputPort("push_status"), "push_status")
    diagram = builder.Build()
    diagram.set_name("rearrangement_diagram")
    return diagram


def _bus_lcm(scenario, bus: str, key: str):
    """A DrakeLcm for the bus ``bus`` of ``scenario.lcm_buses``; InputError naming ``key``."""
    from pydrake.lcm import DrakeLcm

    if bus not in scenario.lcm_buses:
        raise InputError(scenario.source or "<scenario>", key,
                         f"no bus {bus!r} in lcm_buses (buses: {', '.join(scenario.lcm_buses) or 'none'})")
    return DrakeLcm(scenario.lcm_buses[bus])


def _add_hardware_loop(builder, scenario, spec, station, ctrl, loop, lcm, *, video, clock):
    """The hardware side: the cameras and the estimator (apriltag; with ground_truth the planner's
    ``estimated_poses`` stays an input of the diagram, for an outside estimator) and the
    CommandGuard between the controller and the LCM station."""
    import time

    from pydrake.systems.primitives import SharedPointerSystem

    from .hardware.cameras import AddScenarioHardwareCameras
    from .hardware.command_guard import CommandGuard, GuardLimits
    from .perception.wiring import AddPoseEstimator

    arm_bus = scenario.arm.driver.lcm_bus
    buses = {arm_bus: lcm}

    def lcm_for_bus(bus):
        if bus not in buses:
            buses[bus] = _bus_lcm(scenario, bus, "lcm_buses")
            builder.AddNamedSystem(f"lcm_holder_{bus}", SharedPointerSystem(buses[bus]))
            from pydrake.systems.lcm import LcmInterfaceSystem

            builder.AddNamedSystem(f"lcm_{bus}", LcmInterfaceSystem(buses[bus]))
        return buses[bus]

    estimate = None
    if scenario.estimator == "apriltag":
        cameras = AddScenarioHardwareCameras(builder, scenario, lcm_for_bus=lcm_for_bus, video=video)
        try:
            estimate = AddPoseEstimator(builder, scenario=scenario, block_ids=spec.block_ids,
                                        block_size_m=spec.blocks[0].size_m if spec.blocks else 0.0254,
                                        cameras=cameras)
        except ValueError as exc:
            raise InputError(spec.source, "estimator", " ".join(str(exc).split())) from None
        builder.Connect(estimate, loop.GetInputPort("estimated_poses"))
    else:
        builder.ExportInput(loop.GetInputPort("estimated_poses"), "estimated_poses")
    hw = scenario.hardware
    guard = builder.AddNamedSystem("command_guard", CommandGuard(
        ctrl, GuardLimits.from_scenario(spec), period_s=ctrl.params.control_period_s,
        status_stale_s=hw.status_stale_s, estimate_stale_s=hw.estimate_stale_s, max_delay_s=hw.max_delay_s,
        clock=time.monotonic if clock == "wall" else clock, block_ids=spec.block_ids))
    builder.Connect(ctrl.GetOutputPort("position"), guard.GetInputPort("position_desired"))
    builder.Connect(ctrl.GetOutputPort("push_status"), guard.GetInputPort("push_status_desired"))
    builder.Connect(guard.GetOutputPort("push_status"), loop.GetInputPort("push_status"))
    builder.Connect(station.GetOutputPort("iiwa.position_measured"), guard.GetInputPort("position_measured"))
    builder.Connect(station.GetOutputPort("iiwa.time_measured"), guard.GetInputPort("time_measured"))
    builder.Connect(station.GetOutputPort("iiwa.position_commanded"), guard.GetInputPort("position_commanded"))
    builder.Connect(guard.GetOutputPort("position_measured_compensated"), ctrl.GetInputPort("position_measured"))
    builder.Connect(guard.GetOutputPort("position"), station.GetInputPort("iiwa.position"))
    builder.Connect(guard.GetOutputPort("command_enabled"), station.GetInputPort("iiwa.command_enabled"))
    if estimate is not None:
        builder.Connect(estimate, guard.GetInputPort("estimated_poses"))


__all__ = ["MakeRearrangementDiagram"]
