"""The rearrangement station: the simulated tabletop (or the LCM interface to the real arm).

``MakeRearrangementStation(scenario)`` returns a Diagram with the same arm ports in simulation
and on hardware (see the contract, ``/work/notes/contract.md``):

- inputs ``iiwa.position`` (7, rad) and ``iiwa.feedforward_torque`` (7, N m);
- outputs ``iiwa.position_commanded``, ``iiwa.position_measured``, ``iiwa.velocity_estimated``
  (rad/s), ``iiwa.torque_commanded``, ``iiwa.torque_measured``, ``iiwa.torque_external``
  (N m), 7 each.

Simulation only: ``block_poses`` (3n: x_m, y_m, yaw_rad per block in id order, ground truth),
``estimated_poses`` (abstract ``EstimatedPoses`` from the estimator chosen by
``scenario.estimator``, when :mod:`rearrange_drake.robot.perception` provides ``AddPoseEstimator``),
``contact_results``, ``query_object``, ``body_poses``, ``iiwa.state_estimated`` (14: q, v),
and per camera ``<name>.rgb_image`` / ``<name>.depth_image_32f``.

In simulation the plant (named ``plant``) holds the table (a rigid hydroelastic half space for
contact, a visual slab that cameras do not render), one compliant
hydroelastic block per problem block (model and body ``block_k``) and the arm (model ``iiwa``,
:mod:`rearrange_drake.robot.arm_model`) under Drake's simulated iiwa driver (inverse dynamics
position control plus feed-forward torque, the iiwa's "position_and_torque" mode).
On hardware there is no plant: the inputs go out as ``lcmt_iiwa_command`` on ``IIWA_COMMAND``
and the outputs come from ``lcmt_iiwa_status`` on ``IIWA_STATUS`` (``scenario.lcm_buses``'s
``default`` bus, or the ``lcm`` argument).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.data_paths import models_dir
from ..core.errors import InputError

IIWA_COMMAND_CHANNEL = "IIWA_COMMAND"
IIWA_STATUS_CHANNEL = "IIWA_STATUS"
IIWA_OUTPUTS = ("position_commanded", "position_measured", "velocity_estimated", "torque_commanded",
                "torque_measured", "torque_external")
IIWA_LCM_PERIOD_S = 0.005


def AddRearrangementPackage(package_map) -> None:
    """Register package ``rearrange_drake`` (``models_dir()``) with a Drake PackageMap.

    (The station itself builds its models through the plant API, see
    :mod:`rearrange_drake.robot.block_models`; this is for parsing ``package://rearrange_drake/...``.)
    """
    if not package_map.Contains("rearrange_drake"):
        package_map.AddPackageXml(str(models_dir() / "package.xml"))


def block_specs(scenario, problem=None):
    """BlockSpec per problem block (SI), from the scenario's block physics and the problem."""
    from .block_models import BlockSpec, hex_to_rgb
    from .scenario import problem_to_world, scenario_problem

    problem = problem if problem is not None else scenario_problem(scenario)
    mpu = problem_to_world(scenario, problem)
    bp = scenario.block
    specs = []
    for b in problem.blocks:
        sx, sy = (bp.size_m, bp.size_m) if bp.size_m is not None else (b.size[0] * mpu, b.size[1] * mpu)
        sz = bp.height_m if bp.height_m is not None else min(sx, sy)
        mu_s = bp.static_friction if bp.static_friction is not None else problem.surrogate.block_friction
        mu_d = bp.dynamic_friction if bp.dynamic_friction is not None else mu_s
        if mu_d > mu_s:
            raise InputError(scenario.source or "<scenario>", "block.dynamic_friction",
                             f"must be <= static friction ({mu_s}), got {mu_d}")
        try:
            color = hex_to_rgb(b.color)
        except ValueError:
            color = (0.6, 0.6, 0.6)
        specs.append(BlockSpec(block_id=b.id, size_m=(float(sx), float(sy), float(sz)), color_rgb=color,
                               mass_kg=bp.mass_kg, static_friction=float(mu_s), dynamic_friction=float(mu_d),
                               hydroelastic_modulus_pa=bp.hydroelastic_modulus_pa,
                               hunt_crossley_dissipation_s_per_m=bp.hunt_crossley_dissipation_s_per_m,
                               relaxation_time_s=bp.relaxation_time_s, collision_shape=bp.collision_shape,
                               collision_height_trim_m=bp.collision_height_trim_m))
    return specs


def initial_block_poses_world(scenario, task, specs) -> np.ndarray:
    """(n, 3) x_m, y_m, yaw_rad of the task's initial state in the world."""
    from .scenario import problem_to_world

    mpu = problem_to_world(scenario, task.problem)
    s = np.asarray(task.initial_state, dtype=np.float64)
    if s.shape != (len(specs), 3):
        raise ValueError(f"task has {s.shape[0]} blocks, the scenario's problem {len(specs)}")
    return np.column_stack([s[:, 0] * mpu, s[:, 1] * mpu, s[:, 2]])


def _leaf_block_poses(n_bodies_indices):
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import BasicVector, LeafSystem

    class BlockPoses(LeafSystem):
        """Input ``body_poses`` (the plant's); output ``block_poses`` (3n: x_m, y_m, yaw_rad)."""

        def __init__(self, body_indices):
            super().__init__()
            self._idx = [int(i) for i in body_indices]
            self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
            self.DeclareVectorOutputPort("block_poses", BasicVector(3 * len(self._idx)), self._calc)

        def _calc(self, context, output):
            poses = self.get_input_port(0).Eval(context)
            out = np.empty(3 * len(self._idx))
            for k, i in enumerate(self._idx):
                X = poses[i]
                R = X.rotation().matrix()
                p = X.translation()
                out[3 * k:3 * k + 3] = (p[0], p[1], np.arctan2(R[1, 0], R[0, 0]))
            output.SetFromVector(out)

    return BlockPoses(n_bodies_indices)


def _add_table(plant, scenario):
    """The table: a visual slab (illustration only, so cameras see through it) whose top face
    is the world's z = 0 plane, and its contact geometry on the world body: a rigid hydroelastic
    half space z <= 0 (default) or the slab as a rigid hydroelastic box (``table.contact_shape``).
    ``models/table.sdf`` describes the same table."""
    from pydrake.geometry import (AddContactMaterial, AddRigidHydroelasticProperties, Box, GeometryInstance,
                                  HalfSpace, IllustrationProperties, ProximityProperties, Rgba)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    t = scenario.table
    sx, sy, sz = (float(v) for v in t.size_m)
    visual = GeometryInstance(RigidTransform([0.0, 0.0, -sz / 2]), Box(sx, sy, sz), "table_top_visual")
    illustration = IllustrationProperties()
    illustration.AddProperty("phong", "diffuse", Rgba(*[float(c) for c in t.color_rgba]))
    visual.set_illustration_properties(illustration)  # no perception role: cameras see through it
    plant.RegisterVisualGeometry(plant.world_body(), visual)
    props = ProximityProperties()
    AddRigidHydroelasticProperties(properties=props)
    mu = float(t.friction)
    AddContactMaterial(friction=CoulombFriction(mu, mu), properties=props)
    if t.contact_shape == "box":
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -sz / 2]), Box(sx, sy, sz),
                                        "table_top", props)
    else:
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(), "table_top", props)


class _DropDrakeMessage:
    """A logging filter on the ``drake`` logger that drops records containing ``text``."""

    def __init__(self, text: str):
        self.text = text

    def filter(self, record) -> bool:
        return self.text not in record.getMessage()

    def install(self) -> None:
        import logging

        logger = logging.getLogger("drake")
        if self not in logger.filters:
            logger.addFilter(self)


_HALF_SPACE_WARNING = _DropDrakeMessage("half spaces are not currently supported for deformable contact")


def _add_blocks(plant, scenario, task, specs, cache_dir):
    from pydrake.math import RigidTransform, RotationMatrix

    from .block_models import AddBlock

    poses = initial_block_poses_world(scenario, task, specs)
    bodies = []
    for spec, pose in zip(specs, poses):
        body = AddBlock(plant, spec, cache_dir)
        z = spec.collision_size_m[2] / 2
        plant.SetDefaultFloatingBaseBodyPose(
            body, RigidTransform(RotationMatrix.MakeZRotation(float(pose[2])), [float(pose[0]), float(pose[1]), z]))
        bodies.append(body)
    return bodies


def _add_sim_driver(builder, plant, iiwa, scenario):
    from pydrake.manipulation import IiwaDriver, SimIiwaDriver
    from pydrake.multibody.plant import MultibodyPlant

    from .arm_model import AddArm

    controller_plant = MultibodyPlant(time_step=scenario.plant_config.time_step)
    AddArm(controller_plant, scenario=scenario)
    controller_plant.Finalize()
    config = IiwaDriver(control_mode="position_and_torque", ext_joint_filter_tau=scenario.arm.ext_joint_filter_tau_s,
                        lcm_status_period=IIWA_LCM_PERIOD_S)
    if scenario.arm.kp_gains is not None:
        config.desired_kp_gains = np.asarray(scenario.arm.kp_gains, dtype=float)
    driver = SimIiwaDriver.AddToBuilder(builder=builder, plant=plant, iiwa_instance=iiwa, driver_config=config,
                                        controller_plant=controller_plant)
    driver.set_name("iiwa_driver")
    return driver, controller_plant


def _add_cameras(builder, plant, scene_graph, scenario, lcm_buses):
    from pydrake.systems.sensors import ApplyCameraConfig

    from .scenario import camera_configs

    cameras = []
    for name, config in camera_configs(scenario).items():
        if not config.renderer_class:
            config.renderer_class = "RenderEngineVtk"
        try:
            ApplyCameraConfig(config=config, builder=builder, lcm_buses=lcm_buses, plant=plant, scene_graph=scene_graph)
        except Exception as exc:
            raise InputError(scenario.source or "<scenario>", f"cameras.{name}", " ".join(str(exc).split())) from None
        sensor = builder.GetSubsystemByName(f"rgbd_sensor_{name}")
        if not scenario.publish_camera_images_lcm:
            # ApplyCameraConfig always adds an image publisher, which renders at fps even when no
            # one reads the images; the station exports the sensor's ports instead.
            for system in list(builder.GetSystems()):
                if system.get_name() in (f"image_to_lcm_{name}", f"LcmPublisherSystem(DRAKE_RGBD_CAMERA_IMAGES_{name})"):
                    builder.RemoveSystem(system)
        cameras.append((name, config, sensor))
    return cameras


def _add_estimator(builder, scenario, specs, block_poses_port, cameras):
    """``estimated_poses`` from P's AddPoseEstimator, or None when it is not available."""
    try:
        from .perception.wiring import AddPoseEstimator
    except ImportError:
        return None
    rgb = [(name, config, sensor.GetOutputPort("color_image")) for name, config, sensor in cameras]
    try:
        return AddPoseEstimator(builder, scenario=scenario, block_ids=[s.block_id for s in specs],
                                block_size_m=specs[0].size_m if specs else 0.0254,
                                block_poses_port=block_poses_port, cameras=rgb)
    except ValueError as exc:
        raise InputError(scenario.source or "<scenario>", "estimator", " ".join(str(exc).split())) from None


def MakeRearrangementStation(scenario, *, meshcat=None, hardware: bool = False, task=None, lcm=None,
                             block_cache_dir=None, problem=None):
    """Build the station Diagram for ``scenario`` (a Scenario; see the module docstring for ports).

    - ``meshcat``: a ``pydrake.geometry.Meshcat`` to visualize the simulation in (sim only).
    - ``hardware``: build the LCM interface to the real arm instead of the simulation.
    - ``task``: the Task whose initial state places the blocks (default ``scenario_task``); its
      problem defines the blocks (normally the scenario's problem).
    - ``lcm``: a DrakeLcmInterface for the hardware station (default: a DrakeLcm on
      ``scenario.lcm_buses["default"]``).
    - ``block_cache_dir``: where block models are generated (default
      :func:`rearrange_drake.robot.block_models.default_cache_dir`).
    - ``problem``: the scenario's Problem if already loaded.
    """
    if hardware:
        return _make_hardware_station(scenario, lcm=lcm)
    # Drake warns (when a context is made) that a rigid half space gets no *deformable* contact;
    # the station has no deformable bodies, so that one message is dropped from the drake logger.
    _HALF_SPACE_WARNING.install()
    return _make_sim_station(scenario, meshcat=meshcat, task=task, block_cache_dir=block_cache_dir,
                             problem=problem)


def _make_sim_station(scenario, *, meshcat, task, block_cache_dir, problem):
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import ApplyLcmBusConfig
    from pydrake.visualization import ApplyVisualizationConfig

    from .arm_model import AddArm
    from .scenario import scenario_problem, scenario_task

    problem = problem if problem is not None else (task.problem if task is not None else scenario_problem(scenario))
    task = task if task is not None else scenario_task(scenario, problem)
    specs = block_specs(scenario, problem)

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    _add_table(plant, scenario)
    bodies = _add_blocks(plant, scenario, task, specs, block_cache_dir)
    iiwa = AddArm(plant, scenario=scenario)
    plant.Finalize()

    driver, controller_plant = _add_sim_driver(builder, plant, iiwa, scenario)
    builder.ExportInput(driver.GetInputPort("position"), "iiwa.position")
    builder.ExportInput(driver.GetInputPort("torque"), "iiwa.feedforward_torque")
    for name in IIWA_OUTPUTS:
        builder.ExportOutput(driver.GetOutputPort(name), f"iiwa.{name}")
    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state_estimated")

    poses = builder.AddSystem(_leaf_block_poses([b.index() for b in bodies]))
    poses.set_name("block_poses")
    builder.Connect(plant.get_body_poses_output_port(), poses.get_input_port(0))
    builder.ExportOutput(poses.get_output_port(0), "block_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")

    lcm_buses = ApplyLcmBusConfig(lcm_buses=scenario.lcm_buses, builder=builder) if (scenario.cameras or meshcat) else None
    cameras = _add_cameras(builder, plant, scene_graph, scenario, lcm_buses)
    for name, config, sensor in cameras:
        builder.ExportOutput(sensor.GetOutputPort("color_image"), f"{name}.rgb_image")
        builder.ExportOutput(sensor.GetOutputPort("depth_image_32f"), f"{name}.depth_image_32f")
    estimated = _add_estimator(builder, scenario, specs, poses.get_output_port(0), cameras)
    if estimated is not None:
        builder.ExportOutput(estimated, "estimated_poses")
    if meshcat is not None:
        ApplyVisualizationConfig(config=scenario.visualization, builder=builder, lcm_buses=lcm_buses, plant=plant,
                                 scene_graph=scene_graph, meshcat=meshcat)
    diagram = builder.Build()
    diagram.set_name("rearrangement_station")
    diagram._controller_plant = controller_plant  # the driver keeps a reference; keep it alive
    return diagram


def _make_hardware_station(scenario, *, lcm=None):
    from drake import lcmt_iiwa_command, lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm
    from pydrake.manipulation import IiwaCommandSender, IiwaControlMode, IiwaStatusReceiver
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem

    if lcm is None:
        if "default" not in scenario.lcm_buses:
            raise InputError(scenario.source or "<scenario>", "lcm_buses", "the hardware station needs a bus named 'default'")
        lcm = DrakeLcm(scenario.lcm_buses["default"])
    builder = DiagramBuilder()
    interface = builder.AddSystem(LcmInterfaceSystem(lcm))
    interface.set_name("lcm")
    sender = builder.AddSystem(IiwaCommandSender(7, IiwaControlMode.kPositionAndTorque))
    sender.set_name("iiwa_command_sender")
    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        channel=IIWA_COMMAND_CHANNEL, lcm_type=lcmt_iiwa_command, lcm=lcm, publish_period=IIWA_LCM_PERIOD_S,
        use_cpp_serializer=True))
    publisher.set_name("iiwa_command_publisher")
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make(
        channel=IIWA_STATUS_CHANNEL, lcm_type=lcmt_iiwa_status, lcm=interface, use_cpp_serializer=True))
    subscriber.set_name("iiwa_status_subscriber")
    receiver = builder.AddSystem(IiwaStatusReceiver(7))
    receiver.set_name("iiwa_status_receiver")
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    builder.ExportInput(sender.GetInputPort("position"), "iiwa.position")
    builder.ExportInput(sender.GetInputPort("torque"), "iiwa.feedforward_torque")
    for name in IIWA_OUTPUTS:
        builder.ExportOutput(receiver.GetOutputPort(name), f"iiwa.{name}")
    builder.ExportOutput(receiver.GetOutputPort("time_measured"), "iiwa.time_measured")
    diagram = builder.Build()
    diagram.set_name("rearrangement_station_hardware")
    diagram._lcm = lcm  # keep the LCM alive as long as the diagram
    return diagram


__all__ = ["AddRearrangementPackage", "IIWA_COMMAND_CHANNEL", "IIWA_OUTPUTS", "IIWA_STATUS_CHANNEL",
           "MakeRearrangementStation", "block_specs", "initial_block_poses_world"]
