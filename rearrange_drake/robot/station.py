"""The rearrangement station: the simulated tabletop (or the LCM interface to the real arm).

``MakeRearrangementStation(scenario)`` returns a Diagram with the same arm ports in simulation
and on hardware, so a controller built against one runs against the other:

- inputs ``iiwa.position`` (7, rad) and ``iiwa.feedforward_torque`` (7, N m);
- outputs ``iiwa.position_commanded``, ``iiwa.position_measured``, ``iiwa.velocity_estimated``
  (rad/s), ``iiwa.torque_commanded``, ``iiwa.torque_measured``, ``iiwa.torque_external``
  (N m), 7 each.

Simulation only: ``block_poses`` (3n: x_m, y_m, yaw_rad per block in id order, ground truth),
``block_tilts`` (n, deg off lying flat on any face),
``estimated_poses`` (abstract ``EstimatedPoses`` from the estimator chosen by
``scenario.estimator``, :func:`rearrange_drake.robot.perception.wiring.AddPoseEstimator`),
``contact_results``, ``query_object``, ``body_poses``, ``iiwa.state_estimated`` (14: q, v),
and per camera ``<name>.rgb_image`` / ``<name>.depth_image_32f``; with the ``apriltag``
estimator, input ``estimation_enabled`` (1; unconnected: the estimator runs at every period,
else only while it is > 0.5). Hardware only: output
``iiwa.time_measured`` (s, the robot's clock) and input ``iiwa.command_enabled`` (1; no command
is sent while it is <= 0.5).

In simulation the plant (named ``plant``) holds the table (a rigid hydroelastic half space for
contact, a visual slab that cameras do not render), one compliant hydroelastic block per
problem block (model and body ``block_k``) and the arm (model ``iiwa``,
:mod:`rearrange_drake.robot.arm_model`) under Drake's simulated iiwa driver (inverse dynamics
position control plus feed-forward torque, the iiwa's "position_and_torque" mode, configured
by ``scenario.arm.driver``). Every number comes from a
:class:`~rearrange_drake.robot.station_spec.StationSpec`, resolved once.
On hardware there is no plant: the inputs go out as ``lcmt_iiwa_command`` on ``IIWA_COMMAND``
and the outputs come from ``lcmt_iiwa_status`` on ``IIWA_STATUS`` (the bus
``scenario.arm.driver.lcm_bus`` of ``scenario.lcm_buses``, or the ``lcm`` argument).
"""

from __future__ import annotations

import numpy as np

from ..core.data_paths import models_dir
from ..core.errors import InputError

IIWA_COMMAND_CHANNEL = "IIWA_COMMAND"
IIWA_STATUS_CHANNEL = "IIWA_STATUS"
IIWA_OUTPUTS = ("position_commanded", "position_measured", "velocity_estimated", "torque_commanded",
                "torque_measured", "torque_external")
IIWA_LCM_PERIOD_S = 0.005
"""Period of the hardware station's ``lcmt_iiwa_command`` messages (s)."""


def AddRearrangementPackage(package_map) -> None:
    """Register package ``rearrange_drake`` (``models_dir()``) with a Drake PackageMap.

    (The station itself builds its models through the plant API, see
    :mod:`rearrange_drake.robot.block_models`; this is for parsing ``package://rearrange_drake/...``.)
    """
    if not package_map.Contains("rearrange_drake"):
        package_map.AddPackageXml(str(models_dir() / "package.xml"))


def _add_table(plant, spec):
    """The table: a visual slab (illustration only, so cameras see through it) whose top face
    is the world's z = 0 plane, and its contact geometry on the world body: a rigid hydroelastic
    half space z <= 0 (default) or the slab as a rigid hydroelastic box (``table.contact_shape``).
    ``models/table.sdf`` describes the same table."""
    from pydrake.geometry import (AddContactMaterial, AddRigidHydroelasticProperties, Box, GeometryInstance,
                                  HalfSpace, IllustrationProperties, ProximityProperties, Rgba)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    t = spec.scenario.table
    sx, sy, sz = spec.table_size_m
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


def _add_blocks(plant, spec, cache_dir):
    """One block per BlockSpec at its initial pose (resting flat, or the full pose of
    ``spec.initial_block_transforms_m``); returns the bodies."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.math import RigidTransform, RotationMatrix

    from .block_models import AddBlock

    full = spec.initial_block_transforms_m
    bodies = []
    for k, (block, (x, y, yaw)) in enumerate(zip(spec.blocks, spec.initial_block_poses_m)):
        body = AddBlock(plant, block, cache_dir)
        if full is not None:
            q = np.asarray(full[k][3:7], dtype=float)
            X = RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(full[k][:3], dtype=float))
        else:
            X = RigidTransform(RotationMatrix.MakeZRotation(float(yaw)),
                               [float(x), float(y), block.collision_size_m[2] / 2])
        plant.SetDefaultFloatingBaseBodyPose(body, X)
        bodies.append(body)
    return bodies


def _add_sim_driver(builder, plant, iiwa, spec):
    """Drake's SimIiwaDriver for the arm, configured by ``scenario.arm.driver`` (an IiwaDriver);
    its controller plant (the arm alone) is owned by the diagram through a SharedPointerSystem.

    (Drake's ``ApplyDriverConfig`` for an IiwaDriver builds the LCM-commanded simulation of
    ``examples/hardware_sim``; the station exports the driver's ports instead.)
    """
    from pydrake.manipulation import SimIiwaDriver
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.primitives import SharedPointerSystem

    from .arm_model import AddArm

    controller_plant = MultibodyPlant(time_step=spec.scenario.plant_config.time_step)
    AddArm(controller_plant, **spec.arm_kwargs)
    controller_plant.Finalize()
    # SimIiwaDriver keeps only a reference to the controller plant: the diagram owns it.
    builder.AddNamedSystem("iiwa_controller_plant", SharedPointerSystem(controller_plant))
    driver = SimIiwaDriver.AddToBuilder(builder=builder, plant=plant, iiwa_instance=iiwa,
                                        driver_config=spec.scenario.arm.driver, controller_plant=controller_plant)
    driver.set_name("iiwa_driver")
    return driver


def _add_cameras(builder, plant, scene_graph, scenario, lcm_buses):
    """One RgbdSensor per scenario camera, by ApplyCameraConfig; returns (name, config, sensor).

    Without ``scenario.publish_camera_images_lcm`` the cameras get Drake's LCM opt-out bus
    (``memq://null``), for which ApplyCameraConfig adds no image publisher: a publisher renders
    at the camera's fps even when nothing reads the images, while the station's image ports
    render only on demand. The sensor is the system ApplyCameraConfig names
    ``rgbd_sensor_<name>``.
    """
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.lcm import LcmBuses
    from pydrake.systems.sensors import ApplyCameraConfig

    from .scenario import camera_configs

    no_lcm = None if scenario.publish_camera_images_lcm else DrakeLcm(LcmBuses.kLcmUrlMemqNull)
    cameras = []
    for name, config in camera_configs(scenario).items():
        if not config.renderer_class:
            config.renderer_class = "RenderEngineVtk"
        try:
            ApplyCameraConfig(config=config, builder=builder, lcm_buses=lcm_buses, plant=plant, scene_graph=scene_graph,
                              lcm=no_lcm)
        except Exception as exc:
            raise InputError(scenario.source or "<scenario>", f"cameras.{name}", " ".join(str(exc).split())) from None
        cameras.append((name, config, builder.GetSubsystemByName(f"rgbd_sensor_{name}")))
    return cameras


def _add_estimator(builder, spec, block_poses_port, block_tilts_port, cameras):
    """The scenario's pose estimator (AddPoseEstimator); returns its ``estimated_poses`` port."""
    from .perception.wiring import AddPoseEstimator

    rgb = [(name, config, sensor.GetOutputPort("color_image")) for name, config, sensor in cameras]
    try:
        return AddPoseEstimator(builder, scenario=spec.scenario, block_ids=spec.block_ids,
                                block_size_m=spec.blocks[0].size_m if spec.blocks else 0.0254,
                                block_poses_port=block_poses_port, block_tilts_port=block_tilts_port,
                                cameras=rgb)
    except ValueError as exc:
        raise InputError(spec.source, "estimator", " ".join(str(exc).split())) from None


def MakeRearrangementStation(scenario, *, meshcat=None, hardware: bool = False, spec=None, lcm=None,
                             block_cache_dir=None, send_commands: bool = True):
    """Build the station Diagram for ``scenario`` (a Scenario; see the module docstring for ports).

    - ``meshcat``: a ``pydrake.geometry.Meshcat`` to visualize the simulation in
      (``scenario.visualization``; sim only).
    - ``hardware``: build the LCM interface to the real arm instead of the simulation.
    - ``spec``: the StationSpec to build the simulation from, resolved from this same
      ``scenario`` (default ``ResolveStationSpec(scenario)``; to place the blocks at another
      task's initial state pass ``ResolveStationSpec(scenario, task=task)``). Not used on hardware.
    - ``lcm``: a DrakeLcmInterface for the hardware station (default: the bus
      ``scenario.arm.driver.lcm_bus`` of ``scenario.lcm_buses``).
    - ``block_cache_dir``: where block models are generated (default
      :func:`rearrange_drake.robot.block_models.default_cache_dir`).
    - ``send_commands``: hardware only; False builds the station without its ``IIWA_COMMAND``
      publisher (a dry run: nothing can move the arm).
    """
    if hardware:
        return _make_hardware_station(scenario, lcm=lcm, send_commands=send_commands)
    from .station_spec import ResolveStationSpec

    if spec is None:
        spec = ResolveStationSpec(scenario)
    elif spec.scenario is not scenario:
        raise ValueError("spec was resolved from a different Scenario object than the one given")
    # Drake warns (when a context is made) that a rigid half space gets no *deformable* contact;
    # the station has no deformable bodies, so that one message is dropped from the drake logger.
    _HALF_SPACE_WARNING.install()
    return _make_sim_station(spec, meshcat=meshcat, block_cache_dir=block_cache_dir)


def _make_sim_station(spec, *, meshcat, block_cache_dir):
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import ApplyLcmBusConfig
    from pydrake.visualization import ApplyVisualizationConfig

    from .arm_model import AddArm
    from .systems.block_poses import BlockPoses

    scenario = spec.scenario
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    _add_table(plant, spec)
    bodies = _add_blocks(plant, spec, block_cache_dir)
    iiwa = AddArm(plant, **spec.arm_kwargs)
    plant.Finalize()

    driver = _add_sim_driver(builder, plant, iiwa, spec)
    builder.ExportInput(driver.GetInputPort("position"), "iiwa.position")
    builder.ExportInput(driver.GetInputPort("torque"), "iiwa.feedforward_torque")
    for name in IIWA_OUTPUTS:
        builder.ExportOutput(driver.GetOutputPort(name), f"iiwa.{name}")
    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state_estimated")

    poses = builder.AddNamedSystem("block_poses", BlockPoses([b.index() for b in bodies]))
    builder.Connect(plant.get_body_poses_output_port(), poses.GetInputPort("body_poses"))
    builder.ExportOutput(poses.GetOutputPort("block_poses"), "block_poses")
    builder.ExportOutput(poses.GetOutputPort("block_tilts"), "block_tilts")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")

    publish_images = bool(scenario.cameras) and scenario.publish_camera_images_lcm
    lcm_buses = (ApplyLcmBusConfig(lcm_buses=scenario.lcm_buses, builder=builder)
                 if (publish_images or meshcat is not None) else None)
    cameras = _add_cameras(builder, plant, scene_graph, scenario, lcm_buses)
    for name, config, sensor in cameras:
        builder.ExportOutput(sensor.GetOutputPort("color_image"), f"{name}.rgb_image")
        builder.ExportOutput(sensor.GetOutputPort("depth_image_32f"), f"{name}.depth_image_32f")
    estimated = _add_estimator(builder, spec, poses.GetOutputPort("block_poses"), poses.GetOutputPort("block_tilts"),
                               cameras)
    builder.ExportOutput(estimated, "estimated_poses")
    if estimated.get_system().HasInputPort("enabled"):
        builder.ExportInput(estimated.get_system().GetInputPort("enabled"), "estimation_enabled")
    if meshcat is not None:
        ApplyVisualizationConfig(config=scenario.visualization, builder=builder, lcm_buses=lcm_buses, plant=plant,
                                 scene_graph=scene_graph, meshcat=meshcat)
    diagram = builder.Build()
    diagram.set_name("rearrangement_station")
    return diagram


def _make_hardware_station(scenario, *, lcm=None, send_commands: bool = True):
    """The arm's ports over LCM: ``iiwa.position`` / ``iiwa.feedforward_torque`` ->
    :class:`~rearrange_drake.robot.hardware.iiwa_lcm.IiwaCommandPublisher` -> ``IIWA_COMMAND``
    (every :data:`IIWA_LCM_PERIOD_S`, only while the input ``iiwa.command_enabled`` (1) is > 0.5
    or unconnected), and ``IIWA_STATUS`` -> IiwaStatusReceiver -> the ``iiwa.*`` outputs.

    ``send_commands=False`` (a dry run): no publisher at all, the inputs go nowhere.
    The bus's DrakeLcm is kept by the diagram (system ``lcm_holder``); an LcmInterfaceSystem
    (``lcm``) handles its subscriptions while simulating.
    """
    from drake import lcmt_iiwa_status
    from pydrake.lcm import DrakeLcm
    from pydrake.manipulation import IiwaStatusReceiver
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem, LcmSubscriberSystem
    from pydrake.systems.primitives import PassThrough, SharedPointerSystem

    from .hardware.iiwa_lcm import IiwaCommandPublisher

    builder = DiagramBuilder()
    if lcm is None:
        bus = scenario.arm.driver.lcm_bus
        if bus not in scenario.lcm_buses:
            raise InputError(scenario.source or "<scenario>", "lcm_buses",
                             f"the hardware station needs the bus {bus!r} (arm.driver.lcm_bus)")
        lcm = DrakeLcm(scenario.lcm_buses[bus])
    builder.AddNamedSystem("lcm_holder", SharedPointerSystem(lcm))  # the diagram keeps the LCM alive
    interface = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    if send_commands:
        publisher = builder.AddNamedSystem("iiwa_command_publisher", IiwaCommandPublisher(
            lcm, IIWA_COMMAND_CHANNEL, IIWA_LCM_PERIOD_S))
        builder.ExportInput(publisher.GetInputPort("position"), "iiwa.position")
        builder.ExportInput(publisher.GetInputPort("torque"), "iiwa.feedforward_torque")
        builder.ExportInput(publisher.GetInputPort("enabled"), "iiwa.command_enabled")
    else:
        for name in ("iiwa.position", "iiwa.feedforward_torque"):
            sink = builder.AddNamedSystem(f"{name}_unsent", PassThrough(7))
            builder.ExportInput(sink.get_input_port(), name)
        sink = builder.AddNamedSystem("iiwa.command_enabled_unsent", PassThrough(1))
        builder.ExportInput(sink.get_input_port(), "iiwa.command_enabled")
    subscriber = builder.AddNamedSystem("iiwa_status_subscriber", LcmSubscriberSystem.Make(
        channel=IIWA_STATUS_CHANNEL, lcm_type=lcmt_iiwa_status, lcm=interface, use_cpp_serializer=True))
    receiver = builder.AddNamedSystem("iiwa_status_receiver", IiwaStatusReceiver(7))
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    for name in IIWA_OUTPUTS:
        builder.ExportOutput(receiver.GetOutputPort(name), f"iiwa.{name}")
    builder.ExportOutput(receiver.GetOutputPort("time_measured"), "iiwa.time_measured")
    diagram = builder.Build()
    diagram.set_name("rearrangement_station_hardware")
    return diagram


__all__ = ["AddRearrangementPackage", "IIWA_COMMAND_CHANNEL", "IIWA_LCM_PERIOD_S", "IIWA_OUTPUTS",
           "IIWA_STATUS_CHANNEL", "MakeRearrangementStation"]
