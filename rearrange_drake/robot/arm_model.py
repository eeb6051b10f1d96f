"""An iiwa14-style 7-DoF arm with a flat fence pusher, authored from primitives.

The kinematics are those of the KUKA LBR iiwa 14 R820 (Drake's ``iiwa14`` SDFormat
models): at the zero posture every link frame is aligned with the base frame and the
joints sit on the base z axis at heights 0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18 and
1.261 m, with axes z, y, z, -y, z, y, z. Joint position, velocity and effort limits are
the iiwa 14's; masses and inertias are those of Drake's iiwa14 model, rounded. Only the
fence has proximity geometry (rigid hydroelastic); the links carry visuals only.

The end effector is a rod of ``tool_length_m`` along link 7's +z from the flange
(0.045 m beyond the link 7 frame), ending in a flat fence: a box ``fence_thickness_m``
along link 7's x (the push direction), ``fence_width_m`` along its y (across the push)
and ``fence_height_m`` along its z. The frame ``pusher_tip`` sits at the centre of the
fence's far (bottom) edge on its pushing face (+x side); its x axis is the push
direction and its z axis is link 7's -z, so it points up when the tool points down.

This module imports pydrake only inside its functions; :func:`arm_sdf` is plain text.
"""

from __future__ import annotations

import math
from typing import Sequence

ARM_MODEL_NAME = "iiwa"
BASE_LINK = "iiwa_link_0"
JOINT_NAMES = tuple(f"iiwa_joint_{i}" for i in range(1, 8))
PUSHER_TIP_FRAME = "pusher_tip"
PUSHER_BODY = "iiwa_pusher"

# Joint data, iiwa 14 R820 (KUKA spec sheet; Drake's iiwa14 model).
JOINT_AXES = ((0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1))
LINK_Z_M = (0.0, 0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18, 1.261)
"""Height of each link frame (link 0..7) above the base at the zero posture."""
FLANGE_OFFSET_M = 0.045
"""Flange (tool mounting face) along link 7's z from the link 7 frame."""
POSITION_LIMITS_RAD = tuple(math.radians(d) for d in (170, 120, 170, 120, 170, 120, 175))
VELOCITY_LIMITS_RAD_PER_S = tuple(math.radians(d) for d in (85, 85, 100, 75, 130, 135, 135))
"""1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36 rad/s (KUKA's iiwa 14 R820 data sheet)."""
ACCELERATION_LIMITS_RAD_PER_S2 = (8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72)
"""The iiwa's joint acceleration limits (rad/s^2) as Drake's own iiwa model states them
(``manipulation/models/iiwa_description/README.md`` in Drake: the averages of the experimental
results in C. Larsen's 2019 Chalmers thesis, Table 4, that it cites; KUKA publishes none).
The push planner's transits, descents and lifts stay within
``PushControllerParams.joint_accel_fraction`` (0.9) of them, as within 0.9 of the velocity
limits: each joint then reaches 0.9 of its rated velocity in 0.12-0.20 s. Gravity plus every
joint at 0.9 of its limit at once, in every sign combination, needs at most 37 % of the effort
limits in the postures checked (home and five reachable points over the table); the earlier
limits (6, 6, 7.5, 5, 10, 10, 10, used in full) needed 32 %."""
EFFORT_LIMITS_NM = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
LINK_MASSES_KG = (5.0, 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2)
LINK_COM_Z_M = (0.07, 0.13, 0.07, 0.13, 0.07, 0.12, 0.006, 0.015)
"""Centre of mass of each link along its own z axis (approximate)."""
LINK_INERTIAS_KG_M2 = (
    (0.05, 0.06, 0.03), (0.033, 0.0333, 0.0123), (0.0305, 0.0304, 0.011),
    (0.025, 0.0238, 0.0076), (0.017, 0.0164, 0.006), (0.01, 0.0087, 0.00449),
    (0.0049, 0.0047, 0.0036), (0.001, 0.001, 0.001))
"""Principal moments (ixx, iyy, izz) about each link's centre of mass."""
JOINT_DAMPING_NMS = 0.5
"""Viscous joint damping, N m s / rad."""
LINK_RADII_M = (0.1, 0.075, 0.075, 0.07, 0.07, 0.065, 0.06, 0.045)

DEFAULT_FENCE_WIDTH_M = 0.01905
DEFAULT_FENCE_THICKNESS_M = 0.006
DEFAULT_FENCE_HEIGHT_M = 0.03
DEFAULT_TOOL_LENGTH_M = 0.12
"""Rod from the flange to the top of the fence."""
DEFAULT_FENCE_FRICTION = 0.4
FENCE_MOUNT_YAW_RAD = math.pi / 4
"""Yaw of the fence (and ``pusher_tip``) about the tool axis relative to link 7, chosen so
the four axis-aligned push directions need joint 7 near +-45 or +-135 degrees, away from
its +-175 degree limits."""

DEFAULT_BASE_XYZ_M = (0.0, -0.55, -0.3)
"""Arm base (``iiwa_link_0``) in the world: on a pedestal 0.3 m below the table top, 0.55 m
beyond the centre of the workspace's -y edge (outside the table), centred in x. Reaches the sorting-32 / word-icra workspace (420 x 310 mm
centred at the origin, plus the 20 mm out-of-bounds margin) at push height with the fence
vertical, for any push direction (tests/test_arm_model.py)."""
DEFAULT_BASE_YAW_RAD = math.pi / 2
"""Base yaw: the arm's +x axis points along world +y, towards the workspace."""
DEFAULT_HOME_POSITIONS_RAD = (0.0, 0.1, 0.0, -1.45, 0.0, 1.59, 0.0)
"""Home posture: tool pointing straight down, ``pusher_tip`` about 0.21 m above the table
at (0, -0.11) m, the near half of the workspace (joint 2 - joint 4 + joint 6 = pi, so link
7's z axis is -z_W)."""

IK_SEEDS_JOINT_7_RAD = (0.0, 1.5, -1.5, 3.0, -3.0)


def SolvePusherIK(plant, tip_xyz_W_m: Sequence[float], push_yaw_rad: float, *,
                  q_nominal: Sequence[float], q_seed: Sequence[float] | None = None,
                  context=None, model_instance=None, orientation_tolerance_rad: float = 1e-3):
    """Joint positions (7,) putting ``pusher_tip`` at ``tip_xyz_W_m`` with its x axis along
    the push direction ``push_yaw_rad`` (about world z) and its z axis up, or None if
    InverseKinematics finds no solution within the joint limits.

    ``plant`` is a finalized MultibodyPlant holding only the arm (e.g. a controller plant);
    ``q_nominal`` is the posture the solution is drawn towards; ``q_seed`` the first initial
    guess (default ``q_nominal``), then joint 7 seeds from ``IK_SEEDS_JOINT_7_RAD`` with
    joint 1 turned towards the target.
    """
    import numpy as np
    from pydrake.math import RollPitchYaw, RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    context = context if context is not None else plant.CreateDefaultContext()
    tip = (plant.GetFrameByName(PUSHER_TIP_FRAME, model_instance) if model_instance is not None
           else plant.GetFrameByName(PUSHER_TIP_FRAME))
    p = np.asarray(tip_xyz_W_m, float).reshape(3)
    ik = InverseKinematics(plant, context)
    ik.AddPositionConstraint(tip, np.zeros(3), plant.world_frame(), p, p)
    ik.AddOrientationConstraint(tip, RotationMatrix(), plant.world_frame(),
                                RotationMatrix(RollPitchYaw(0.0, 0.0, float(push_yaw_rad))),
                                orientation_tolerance_rad)
    prog = ik.get_mutable_prog()
    q_nom = np.asarray(q_nominal, float)
    prog.AddQuadraticErrorCost(0.1 * np.eye(len(q_nom)), q_nom, ik.q())
    base = (plant.GetFrameByName(BASE_LINK, model_instance) if model_instance is not None
            else plant.GetFrameByName(BASE_LINK)).CalcPoseInWorld(context)
    d_B = base.rotation().inverse().multiply(p - base.translation())
    j1 = math.atan2(d_B[1], d_B[0])
    seeds = [np.asarray(q_seed if q_seed is not None else q_nom, float)]
    for j7 in IK_SEEDS_JOINT_7_RAD:
        s = q_nom.copy()
        s[0] = j1
        s[6] = j7
        seeds.append(s)
    for s in seeds:
        prog.SetInitialGuess(ik.q(), s)
        result = Solve(prog)
        if result.is_success():
            return result.GetSolution(ik.q())
    return None


def _inertial(mass: float, com_z: float, moments: Sequence[float]) -> str:
    ixx, iyy, izz = moments
    return (f"<inertial><pose>0 0 {com_z:.6g} 0 0 0</pose><mass>{mass:.6g}</mass>"
            f"<inertia><ixx>{ixx:.6g}</ixx><ixy>0</ixy><ixz>0</ixz><iyy>{iyy:.6g}</iyy>"
            f"<iyz>0</iyz><izz>{izz:.6g}</izz></inertia></inertial>")


def _cylinder_visual(name: str, radius: float, length: float, z: float, rgba: str) -> str:
    return (f"<visual name='{name}'><pose>0 0 {z:.6g} 0 0 0</pose><geometry><cylinder>"
            f"<radius>{radius:.6g}</radius><length>{length:.6g}</length></cylinder></geometry>"
            f"<material><diffuse>{rgba}</diffuse></material></visual>")


def _sphere_visual(name: str, radius: float, z: float, rgba: str) -> str:
    return (f"<visual name='{name}'><pose>0 0 {z:.6g} 0 0 0</pose><geometry><sphere>"
            f"<radius>{radius:.6g}</radius></sphere></geometry>"
            f"<material><diffuse>{rgba}</diffuse></material></visual>")


def arm_sdf(*, fence_width_m: float = DEFAULT_FENCE_WIDTH_M,
            fence_thickness_m: float = DEFAULT_FENCE_THICKNESS_M,
            fence_height_m: float = DEFAULT_FENCE_HEIGHT_M,
            tool_length_m: float = DEFAULT_TOOL_LENGTH_M,
            fence_friction: float = DEFAULT_FENCE_FRICTION,
            model_name: str = ARM_MODEL_NAME) -> str:
    """SDFormat 1.9 text of the arm model (see the module docstring).

    Dimensions in metres; ``fence_friction`` is the fence's static and dynamic Coulomb
    friction coefficient. Raises ``ValueError`` for non-positive dimensions.
    """
    for key, v in (("fence_width_m", fence_width_m), ("fence_thickness_m", fence_thickness_m),
                   ("fence_height_m", fence_height_m), ("tool_length_m", tool_length_m)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{key} must be a positive number of metres, got {v!r}")
    if not (math.isfinite(fence_friction) and fence_friction >= 0):
        raise ValueError(f"fence_friction must be >= 0, got {fence_friction!r}")
    orange, grey = "1 0.45 0.05 1", "0.7 0.7 0.7 1"
    parts = [f"<?xml version='1.0'?><sdf version='1.9' xmlns:drake='http://drake.mit.edu'>"
             f"<model name='{model_name}'>"]
    for i in range(8):
        seg = (LINK_Z_M[i + 1] if i < 7 else LINK_Z_M[7] + FLANGE_OFFSET_M) - LINK_Z_M[i]
        r = LINK_RADII_M[i]
        rgba = grey if i in (0, 7) else orange
        vis = _cylinder_visual(f"iiwa_link_{i}_body", r, seg, seg / 2, rgba)
        if 0 < i < 7:
            vis += _sphere_visual(f"iiwa_link_{i}_joint", r * 1.05, 0.0, grey)
        parts.append(f"<link name='iiwa_link_{i}'><pose>0 0 {LINK_Z_M[i]:.6g} 0 0 0</pose>"
                     f"{_inertial(LINK_MASSES_KG[i], LINK_COM_Z_M[i], LINK_INERTIAS_KG_M2[i])}"
                     f"{vis}</link>")
    for i in range(7):
        ax = " ".join(str(a) for a in JOINT_AXES[i])
        lim = POSITION_LIMITS_RAD[i]
        parts.append(
            f"<joint name='{JOINT_NAMES[i]}' type='revolute'><parent>iiwa_link_{i}</parent>"
            f"<child>iiwa_link_{i + 1}</child><axis><xyz expressed_in='__model__'>{ax}</xyz>"
            f"<limit><lower>{-lim:.9g}</lower><upper>{lim:.9g}</upper>"
            f"<effort>{EFFORT_LIMITS_NM[i]:.6g}</effort>"
            f"<velocity>{VELOCITY_LIMITS_RAD_PER_S[i]:.9g}</velocity></limit>"
            f"<dynamics><damping>{JOINT_DAMPING_NMS}</damping></dynamics></axis></joint>")
    # Tool: rod plus fence, a separate body welded to link 7 at the flange.
    z7 = LINK_Z_M[7]
    flange = z7 + FLANGE_OFFSET_M
    fence_c = tool_length_m + fence_height_m / 2
    tool_mass = 0.3
    phi = FENCE_MOUNT_YAW_RAD
    tip_x, tip_y = fence_thickness_m / 2 * math.cos(phi), fence_thickness_m / 2 * math.sin(phi)
    parts.append(
        f"<link name='{PUSHER_BODY}'><pose>0 0 {flange:.6g} 0 0 0</pose>"
        f"{_inertial(tool_mass, (tool_length_m + fence_height_m) / 2, (2e-4, 2e-4, 2e-5))}"
        f"{_cylinder_visual('rod', 0.01, tool_length_m, tool_length_m / 2, grey)}"
        f"<visual name='fence'><pose>0 0 {fence_c:.6g} 0 0 {phi:.9g}</pose><geometry><box><size>"
        f"{fence_thickness_m:.6g} {fence_width_m:.6g} {fence_height_m:.6g}</size></box>"
        f"</geometry><material><diffuse>0.15 0.15 0.15 1</diffuse></material></visual>"
        f"<collision name='fence'><pose>0 0 {fence_c:.6g} 0 0 {phi:.9g}</pose><geometry><box><size>"
        f"{fence_thickness_m:.6g} {fence_width_m:.6g} {fence_height_m:.6g}</size></box>"
        f"</geometry><drake:proximity_properties><drake:rigid_hydroelastic/>"
        f"<drake:mu_dynamic>{fence_friction:.6g}</drake:mu_dynamic>"
        f"<drake:mu_static>{fence_friction:.6g}</drake:mu_static>"
        f"</drake:proximity_properties></collision></link>"
        f"<joint name='iiwa_pusher_weld' type='fixed'><parent>iiwa_link_7</parent>"
        f"<child>{PUSHER_BODY}</child></joint>"
        f"<frame name='{PUSHER_TIP_FRAME}' attached_to='{PUSHER_BODY}'>"
        f"<pose relative_to='{PUSHER_BODY}'>{tip_x:.9g} {tip_y:.9g} "
        f"{tool_length_m + fence_height_m:.6g} {math.pi:.9g} 0 {phi:.9g}</pose></frame>")
    parts.append("</model></sdf>")
    return "".join(parts)


def _build_arm(plant, *, model_name, fence_width_m, fence_thickness_m, fence_height_m,
               tool_length_m, fence_friction):
    """Add the arm's bodies, joints, actuators and geometry to ``plant`` (see arm_sdf)."""
    import numpy as np
    from pydrake.geometry import (AddContactMaterial, AddRigidHydroelasticProperties, Box,
                                  Cylinder, ProximityProperties, Sphere)
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import (FixedOffsetFrame, RevoluteJoint, RotationalInertia,
                                        SpatialInertia)

    instance = plant.AddModelInstance(model_name)
    geometry = plant.geometry_source_is_registered()  # False for a plant without SceneGraph
    orange, grey = np.array([1, 0.45, 0.05, 1.0]), np.array([0.7, 0.7, 0.7, 1.0])
    links = []
    for i in range(8):
        M = SpatialInertia.MakeFromCentralInertia(
            LINK_MASSES_KG[i], [0, 0, LINK_COM_Z_M[i]], RotationalInertia(*LINK_INERTIAS_KG_M2[i]))
        body = plant.AddRigidBody(f"iiwa_link_{i}", instance, M)
        seg = (LINK_Z_M[i + 1] if i < 7 else LINK_Z_M[7] + FLANGE_OFFSET_M) - LINK_Z_M[i]
        r = LINK_RADII_M[i]
        rgba = grey if i in (0, 7) else orange
        if geometry:
            plant.RegisterVisualGeometry(body, RigidTransform([0, 0, seg / 2]), Cylinder(r, seg),
                                         f"iiwa_link_{i}_body", rgba)
        if geometry and 0 < i < 7:
            plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(r * 1.05),
                                         f"iiwa_link_{i}_joint", grey)
        links.append(body)
    for i in range(7):
        parent, child = links[i], links[i + 1]
        jp = plant.AddFrame(FixedOffsetFrame(f"{JOINT_NAMES[i]}_parent", parent.body_frame(),
                                             RigidTransform([0, 0, LINK_Z_M[i + 1] - LINK_Z_M[i]])))
        lim = POSITION_LIMITS_RAD[i]
        joint = plant.AddJoint(RevoluteJoint(JOINT_NAMES[i], jp, child.body_frame(),
                                             np.array(JOINT_AXES[i], float), -lim, lim, JOINT_DAMPING_NMS))
        v = VELOCITY_LIMITS_RAD_PER_S[i]
        joint.set_velocity_limits([-v], [v])
        plant.AddJointActuator(f"{JOINT_NAMES[i]}_actuator", joint, EFFORT_LIMITS_NM[i])
    phi = FENCE_MOUNT_YAW_RAD
    tool = plant.AddRigidBody(PUSHER_BODY, instance, SpatialInertia.MakeFromCentralInertia(
        0.3, [0, 0, (tool_length_m + fence_height_m) / 2], RotationalInertia(2e-4, 2e-4, 2e-5)))
    plant.WeldFrames(links[7].body_frame(), tool.body_frame(), RigidTransform([0, 0, FLANGE_OFFSET_M]))
    X_fence = RigidTransform(RollPitchYaw(0, 0, phi), [0, 0, tool_length_m + fence_height_m / 2])
    fence = Box(fence_thickness_m, fence_width_m, fence_height_m)
    if geometry:
        plant.RegisterVisualGeometry(tool, RigidTransform([0, 0, tool_length_m / 2]),
                                     Cylinder(0.01, tool_length_m), "rod", grey)
        plant.RegisterVisualGeometry(tool, X_fence, fence, "fence", np.array([0.15, 0.15, 0.15, 1.0]))
        props = ProximityProperties()
        AddContactMaterial(friction=CoulombFriction(fence_friction, fence_friction), properties=props)
        AddRigidHydroelasticProperties(properties=props)
        plant.RegisterCollisionGeometry(tool, X_fence, fence, "fence", props)
    plant.AddFrame(FixedOffsetFrame(PUSHER_TIP_FRAME, tool.body_frame(), RigidTransform(
        RollPitchYaw(math.pi, 0, phi),
        [fence_thickness_m / 2 * math.cos(phi), fence_thickness_m / 2 * math.sin(phi),
         tool_length_m + fence_height_m])))
    return instance


def AddArm(plant, *, base_xyz_m: Sequence[float] = DEFAULT_BASE_XYZ_M,
           base_yaw_rad: float = DEFAULT_BASE_YAW_RAD,
           home_positions_rad: Sequence[float] = DEFAULT_HOME_POSITIONS_RAD,
           fence_width_m: float = DEFAULT_FENCE_WIDTH_M, fence_thickness_m: float = DEFAULT_FENCE_THICKNESS_M,
           fence_height_m: float = DEFAULT_FENCE_HEIGHT_M, tool_length_m: float = DEFAULT_TOOL_LENGTH_M,
           fence_friction: float = DEFAULT_FENCE_FRICTION, model_name: str = ARM_MODEL_NAME):
    """Add the arm to ``plant`` (before ``plant.Finalize()``), weld ``iiwa_link_0`` at the base
    pose (``base_xyz_m`` in the world, m; ``base_yaw_rad`` about world z), set the home posture
    (7, rad) as the joints' default angles, and return the ModelInstanceIndex.

    Fence and tool dimensions are in metres (see the module docstring); a station's values come
    from its :class:`~rearrange_drake.robot.station_spec.StationSpec` (``spec.arm_kwargs``).

    The model is built with the MultibodyPlant API, not parsed from :func:`arm_sdf`: in
    Drake 1.51 constructing a ``Parser`` raises when ``DRAKE_ALLOW_NETWORK=none`` (its
    default PackageMap registers the remote ``drake_models`` package). Both describe the
    same model (tests/test_arm_model.py compares them).
    """
    from pydrake.math import RigidTransform, RollPitchYaw

    xyz = [float(v) for v in base_xyz_m]
    home = [float(v) for v in home_positions_rad]
    if len(xyz) != 3 or len(home) != 7:
        raise ValueError(f"base_xyz_m needs 3 values and home_positions_rad 7, got {xyz}, {home}")
    instance = _build_arm(plant, model_name=model_name, fence_width_m=float(fence_width_m),
                          fence_thickness_m=float(fence_thickness_m), fence_height_m=float(fence_height_m),
                          tool_length_m=float(tool_length_m), fence_friction=float(fence_friction))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(BASE_LINK, instance),
                     RigidTransform(RollPitchYaw(0.0, 0.0, float(base_yaw_rad)), xyz))
    for name, q in zip(JOINT_NAMES, home):
        plant.GetJointByName(name, instance).set_default_angle(float(q))
    return instance
