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
open loop), ``push_controller``, and with a Meshcat a ``meshcat_visualizer``.

Exported ports: outputs ``planner_status``, ``push_command``, ``push_status``; in simulation also
``block_poses`` (ground truth, 3n: x_m, y_m, yaw_rad). On hardware (``hardware=True``) the
station is the LCM interface to the arm and the planner's ``estimated_poses`` is exported as an
input of the diagram, for the hardware cameras' estimator to drive.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from .closed_loop_config import closed_loop_errors
from .station_spec import ResolveStationSpec, StationSpec


def MakeRearrangementDiagram(scenario, *, meshcat=None, hardware: bool = False, plan: dict | None = None,
                             spec: StationSpec | None = None, lcm=None, controller: dict | None = None):
    """Build the closed-loop (or, with ``plan``, the plan-replay) diagram for ``scenario``.

    - ``meshcat``: a ``pydrake.geometry.Meshcat`` to draw the simulation in (simulation only).
    - ``hardware``: the LCM station instead of the simulated plant.
    - ``plan``: a plan read with :func:`rearrange_drake.core.plan_io.read_plan`, replayed open loop.
    - ``spec``: the scenario already resolved (:func:`ResolveStationSpec`; e.g. with the plan's task).
    - ``lcm``: the hardware station's DrakeLcmInterface (default: ``scenario.lcm_buses["default"]``).
    - ``controller``: overrides of :class:`PushControllerParams` fields.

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
    station = builder.AddNamedSystem("station", MakeRearrangementStation(
        scenario, meshcat=None, hardware=hardware, spec=spec, lcm=lcm))

    fence_ids = ()
    if not hardware:
        plant = station.GetSubsystemByName("plant")
        fence_ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(am.PUSHER_BODY))
    params = PushControllerParams.from_spec(spec, **dict(controller or {}))
    ctrl = builder.AddNamedSystem("push_controller", PushController(MakeArmControllerPlant(spec), params,
                                                                   fence_geometry_ids=fence_ids))
    loop_kwargs = dict(task=spec.task, meters_per_unit=spec.meters_per_unit, table_xy_bounds_m=spec.table_xy_bounds_m)
    if plan is not None:
        loop = PlanPlayer(steps_from_plan(plan), settle_s=config.settle_s,
                          first_estimate_timeout_s=config.first_estimate_timeout_s, max_unseen_s=config.max_unseen_s,
                          max_pushes=config.max_pushes, max_sim_time_s=config.max_sim_time_s,
                          period_s=config.period_s, **loop_kwargs)
    else:
        loop = RearrangementPlanner(config=config, seed=scenario.seed, **loop_kwargs)
    builder.AddNamedSystem("planner", loop)

    builder.Connect(ctrl.GetOutputPort("position"), station.GetInputPort("iiwa.position"))
    builder.Connect(station.GetOutputPort("iiwa.position_measured"), ctrl.GetInputPort("position_measured"))
    zero = builder.AddNamedSystem("zero_feedforward_torque", ConstantVectorSource(np.zeros(7)))
    builder.Connect(zero.get_output_port(), station.GetInputPort("iiwa.feedforward_torque"))
    builder.Connect(loop.GetOutputPort("push_command"), ctrl.GetInputPort("push_command"))
    builder.Connect(ctrl.GetOutputPort("push_status"), loop.GetInputPort("push_status"))
    if hardware:
        builder.ExportInput(loop.GetInputPort("estimated_poses"), "estimated_poses")
    else:
        builder.Connect(station.GetOutputPort("contact_results"), ctrl.GetInputPort("contact_results"))
        builder.Connect(station.GetOutputPort("estimated_poses"), loop.GetInputPort("estimated_poses"))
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


__all__ = ["MakeRearrangementDiagram"]
