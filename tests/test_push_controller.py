"""PushController on a small hydroelastic plant: a push moves a block by the commanded
distance; faults (unreachable, off-table, fence landing on a block) are handled and reported.
Also the controller's ports, its settings from a StationSpec, and the push motion
(:mod:`rearrange_drake.robot.systems.push_motion`) on its own.

The plant here is built in the test (table half space, a few compliant blocks, the arm with
joint PD actuators and gravity off, as the iiwa compensates gravity itself), so these tests
do not depend on the station module."""

import math

import numpy as np
import pytest
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial,
                              AddRigidHydroelasticProperties, Box, HalfSpace, ProximityProperties)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig)
from pydrake.multibody.tree import PdControllerGains, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, StateInterpolatorWithDiscreteDerivative

from rearrange_drake.robot import arm_model as am
from rearrange_drake.robot.systems.push_controller import (MakeArmControllerPlant, PushCommand, PushController,
                                                           PushControllerParams)
from rearrange_drake.robot.systems.push_motion import PushMotionPlanner

SIDE = 0.0254
TABLE = (-0.5, 0.5, -0.4, 0.4)
KP = (4000, 4000, 2000, 2000, 1000, 500, 500)
KD = (200, 200, 100, 100, 40, 20, 20)


def build(blocks_xy, *, contact=True, params=None):
    """Diagram with input push_command, outputs status and block_xy (via plant)."""
    b = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=2e-3, discrete_contact_approximation="lagged"), b)
    props = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(0.4, 0.4), properties=props)
    AddRigidHydroelasticProperties(properties=props)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(), "table", props)
    bodies = []
    for k, (x, y) in enumerate(blocks_xy):
        body = plant.AddRigidBody(f"block_{k}", plant.AddModelInstance(f"block_{k}"),
                                  SpatialInertia.SolidBoxWithMass(0.03, SIDE, SIDE, SIDE))
        pr = ProximityProperties()
        AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.4, 0.4), properties=pr)
        AddCompliantHydroelasticProperties(resolution_hint=0.01, hydroelastic_modulus=5e6, properties=pr)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Box(SIDE, SIDE + 1e-4, SIDE), "c", pr)
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform([x, y, SIDE / 2]))
        bodies.append(body)
    arm = am.AddArm(plant)
    plant.mutable_gravity_field().set_enabled(arm, False)
    for i, name in enumerate(am.JOINT_NAMES):
        plant.GetJointActuatorByName(f"{name}_actuator", arm).set_controller_gains(PdControllerGains(p=KP[i], d=KD[i]))
    plant.Finalize()
    fence_ids = plant.GetCollisionGeometriesForBody(plant.GetBodyByName(am.PUSHER_BODY)) if contact else ()
    ctrl = b.AddSystem(PushController(MakeArmControllerPlant(),
                                      params or PushControllerParams(table_xy_bounds_m=TABLE),
                                      fence_geometry_ids=fence_ids))
    interp = b.AddSystem(StateInterpolatorWithDiscreteDerivative(7, 2e-3, suppress_initial_transient=True))
    b.Connect(ctrl.GetOutputPort("position"), interp.get_input_port())
    b.Connect(interp.get_output_port(), plant.get_desired_state_input_port(arm))
    demux = b.AddSystem(Demultiplexer([7, 7]))
    b.Connect(plant.get_state_output_port(arm), demux.get_input_port())
    b.Connect(demux.get_output_port(0), ctrl.GetInputPort("position_measured"))
    if contact:
        b.Connect(plant.get_contact_results_output_port(), ctrl.GetInputPort("contact_results"))
    b.ExportInput(ctrl.GetInputPort("push_command"), "push_command")
    b.ExportOutput(ctrl.GetOutputPort("push_status"), "push_status")
    b.ExportOutput(ctrl.GetOutputPort("position"), "position")
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    diagram.GetInputPort("push_command").FixValue(ctx, PushCommand())
    sim.Initialize()
    return diagram, sim, plant, bodies


def poses(plant, sim, bodies):
    pctx = plant.GetMyContextFromRoot(sim.get_context())
    out = []
    for body in bodies:
        X = plant.EvalBodyPoseInWorld(pctx, body)
        out.append([X.translation()[0], X.translation()[1], RollPitchYaw(X.rotation()).yaw_angle(),
                    X.translation()[2]])
    return np.array(out)


def execute(diagram, sim, cmd, t_max=12.0):
    ctx = sim.get_mutable_context()
    diagram.GetInputPort("push_command").FixValue(ctx, cmd)
    t0 = ctx.get_time()
    while ctx.get_time() - t0 < t_max:
        sim.AdvanceTo(ctx.get_time() + 0.05)
        st = diagram.GetOutputPort("push_status").Eval(ctx)
        if st.last_push_id == cmd.id and st.mode in ("done", "aborted"):
            return st
    raise AssertionError(f"push {cmd.id} did not finish within {t_max} s: {st}")


def test_push_moves_block_by_commanded_distance_after_an_unreachable_one():
    """An unreachable push is aborted without moving the arm; the next push moves block 0 by
    the commanded distance (minus the 10 mm gap) and leaves block 1 where it was."""
    diagram, sim, plant, bodies = build([(0.0, 0.05), (0.12, 0.1)])
    p0 = poses(plant, sim, bodies)
    q0 = diagram.GetOutputPort("position").Eval(sim.get_context()).copy()
    st = execute(diagram, sim, PushCommand(id=7, start_xy_m=(0.0, 0.39), direction=(0.0, 1.0), distance_m=0.0))
    assert (st.mode, st.fault, st.pushes_aborted, st.pushes_done) == ("aborted", "unreachable", 1, 0)
    assert "IK" in st.detail
    assert np.allclose(diagram.GetOutputPort("position").Eval(sim.get_context()), q0)
    gap, travel = 0.010, 0.050
    start_y = 0.05 - SIDE / 2 - am.DEFAULT_FENCE_THICKNESS_M / 2 - gap
    st = execute(diagram, sim, PushCommand(id=8, start_xy_m=(0.0, start_y), direction=(0.0, 1.0),
                                           distance_m=travel))
    assert (st.mode, st.fault, st.pushes_done, st.last_push_id) == ("done", "", 1, 8)
    p1 = poses(plant, sim, bodies)
    moved = p1[0, :2] - p0[0, :2]
    assert moved[1] == pytest.approx(travel - gap, abs=0.003)
    assert abs(moved[0]) < 0.003 and abs(p1[0, 2]) < math.radians(3)
    assert np.linalg.norm(p1[1, :2] - p0[1, :2]) < 2e-4
    assert np.all(np.abs(p1[:, 3] - SIDE / 2) < 1e-3)  # nothing tipped over


def test_off_table_push_is_rejected_without_motion():
    diagram, sim, plant, bodies = build([(0.0, 0.05)])
    q0 = diagram.GetOutputPort("position").Eval(sim.get_context()).copy()
    st = execute(diagram, sim, PushCommand(id=1, start_xy_m=(0.45, 0.0), direction=(1.0, 0.0), distance_m=0.1))
    assert (st.mode, st.fault) == ("aborted", "off_table")
    assert "table" in st.detail
    sim.AdvanceTo(sim.get_context().get_time() + 0.1)
    assert np.allclose(diagram.GetOutputPort("position").Eval(sim.get_context()), q0)


def test_fence_on_block_backs_off_and_retries():
    """A block 2 mm under the fence's footprint: the first descent touches it (contact
    results); one back-off of 3 mm clears it and the push completes (retries == 1)."""
    face0 = 0.0 + am.DEFAULT_FENCE_THICKNESS_M / 2
    by = face0 - 0.002 + SIDE / 2  # block's back face 2 mm behind the fence's pushing face
    diagram, sim, plant, bodies = build([(0.0, by)], contact=True)
    st = execute(diagram, sim, PushCommand(id=0, start_xy_m=(0.0, 0.0), direction=(0.0, 1.0), distance_m=0.03))
    assert (st.mode, st.retries, st.pushes_done) == ("done", 1, 1)
    p1 = poses(plant, sim, bodies)
    # the push keeps its end point: the face ends at 0.03 m beyond the original start face
    assert p1[0, 1] == pytest.approx(face0 + 0.03 + SIDE / 2, abs=0.003)
    assert abs(p1[0, 3] - SIDE / 2) < 1e-3


@pytest.mark.parametrize("contact", [True, False], ids=["contact_results", "tracking_error"])
def test_fence_on_block_gives_up_after_three_retries(contact):
    """The fence lands squarely on a block: 3 back-offs of 3 mm do not clear its 12.7 mm
    half side, so the push is aborted after the fourth landing and the arm goes home.
    Detected from contact results, or without them (as on hardware) from the fence's height
    tracking error."""
    # return_home is no longer the default (issue 11); this test covers the way home after an abort
    diagram, sim, plant, bodies = build([(0.0, 0.0)], contact=contact,
                                        params=PushControllerParams(table_xy_bounds_m=TABLE, return_home=True))
    st = execute(diagram, sim, PushCommand(id=0, start_xy_m=(0.0, 0.0), direction=(0.0, 1.0), distance_m=0.03))
    assert (st.mode, st.fault, st.retries, st.pushes_done, st.pushes_aborted) == \
        ("aborted", "fence_on_block", 3, 0, 1)
    p1 = poses(plant, sim, bodies)
    assert np.linalg.norm(p1[0, :2]) < 0.003 and abs(p1[0, 3] - SIDE / 2) < 1e-3
    # back at home, the arm takes the next push
    q = diagram.GetOutputPort("position").Eval(sim.get_context())
    assert np.allclose(q, am.DEFAULT_HOME_POSITIONS_RAD, atol=1e-6)


def test_a_descent_that_lags_its_command_is_no_landing():
    """With nothing under the fence, the PD-tracked descent lags its command by about 4-6 mm;
    with the landing threshold at 3 mm and no contact results, only the height tracking error
    can tell, and the fence is still coming down, so the push is done without a back-off (a
    detector reading the lag alone would abort it after three)."""
    params = PushControllerParams(table_xy_bounds_m=TABLE, landing_threshold_m=0.003)
    diagram, sim, plant, bodies = build([(0.0, 0.05)], contact=False, params=params)
    start_y = 0.05 - SIDE / 2 - am.DEFAULT_FENCE_THICKNESS_M / 2 - 0.010
    st = execute(diagram, sim, PushCommand(id=1, start_xy_m=(0.0, start_y), direction=(0.0, 1.0), distance_m=0.03))
    assert (st.mode, st.fault, st.retries, st.pushes_done) == ("done", "", 0, 1)
    assert poses(plant, sim, bodies)[0, 1] == pytest.approx(0.05 + 0.02, abs=0.003)


def test_ports_and_no_direct_feedthrough():
    """Plain port names; the commanded position depends on the state and time only."""
    ctrl = PushController(MakeArmControllerPlant())
    inputs = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    outputs = [ctrl.get_output_port(i).get_name() for i in range(ctrl.num_output_ports())]
    assert inputs == ["push_command", "position_measured", "contact_results"]
    assert outputs == ["position", "push_status"]
    assert not ctrl.HasAnyDirectFeedthrough()


def test_push_motion_follows_the_line_and_returns_home():
    """The planned push: phases in order and contiguous; the fence tip on the push line
    (within 1 mm) at the push height during the push; home at the end, held after it."""
    params = PushControllerParams(return_home=True)  # the default is now False (issue 11): ask for home
    planner = PushMotionPlanner(MakeArmControllerPlant(), params)
    home = np.asarray(params.home_positions_rad)
    traj = planner.plan_push(1.0, home, (0.02, 0.0), (0.0, 1.0), 0.05)
    assert [n for n, *_ in traj.phases] == ["approach", "descend", "dwell", "push", "settle", "lift", "home"]
    assert traj.start_time_s == 1.0 and traj.phases[-1][2] == traj.end_time_s
    assert all(a[2] == b[1] for a, b in zip(traj.phases, traj.phases[1:]))
    t0, t1 = traj.phase_interval("push")
    face_x = 0.02  # pushing along +y: the tip (on the pushing face) stays at the start's x
    for t in np.linspace(t0, t1, 50):
        p = planner.tip_pose(traj.value(t)).translation()
        assert abs(p[0] - face_x) < 1e-3 and abs(p[2] - params.push_height_m) < 1e-3
    # pusher centre 0.05 m on; the tip frame is on whichever fence face the planner took
    y_end = planner.tip_pose(traj.value(t1)).translation()[1]
    assert abs(y_end - 0.05) == pytest.approx(params.fence_thickness_m / 2, abs=1e-3)
    assert np.allclose(traj.end_positions_rad, home, atol=1e-9)
    assert np.array_equal(traj.value(traj.end_time_s + 5.0), traj.value(traj.end_time_s))
    assert np.array_equal(traj.value(0.0), home) and traj.phase(0.0) == "" and traj.phase(1e3) == "end"


def test_back_off_retry_keeps_the_end_point():
    params = PushControllerParams(return_home=False)
    planner = PushMotionPlanner(MakeArmControllerPlant(), params)
    first = planner.plan_push(0.0, np.asarray(params.home_positions_rad), (0.0, 0.0), (0.0, 1.0), 0.03)
    t = float(np.mean(first.phase_interval("descend")))
    start, distance, traj = planner.plan_back_off_retry(t, first.value(t), (0.0, 0.0), (0.0, 1.0), 0.03)
    assert np.allclose(start, (0.0, -params.back_off_m)) and distance == pytest.approx(0.03 + params.back_off_m)
    assert [n for n, *_ in traj.phases] == ["lift", "approach", "descend", "dwell", "push", "settle", "lift"]
    assert traj.start_time_s == t and np.allclose(traj.value(t), first.value(t))
    end_first = planner.tip_pose(first.end_positions_rad).translation()
    assert np.allclose(planner.tip_pose(traj.end_positions_rad).translation(), end_first, atol=1e-3)


def test_params_and_controller_plant_from_spec():
    """Fence, home posture and table bounds from the StationSpec; speeds and heights from
    the scenario's pusher; the controller plant's arm at the spec's base pose."""
    from rearrange_drake.robot.scenario import LoadScenario, resolve_scenario_path
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    spec = ResolveStationSpec(LoadScenario(filename=resolve_scenario_path("smoke")))
    p = PushControllerParams.from_spec(spec, return_home=False)
    pusher = spec.scenario.pusher
    assert (p.fence_width_m, p.fence_thickness_m) == (spec.fence_width_m, spec.fence_thickness_m)
    assert p.home_positions_rad == spec.home_positions_rad and p.table_xy_bounds_m == spec.table_xy_bounds_m
    assert (p.speed_m_per_s, p.transit_speed_m_per_s, p.push_height_m, p.safe_height_m) == \
        (pusher.speed_m_per_s, pusher.transit_speed_m_per_s, pusher.push_height_m, spec.safe_height_m)
    # the smoke scenario leaves the safe height to the spec: the tallest block plus 9.6 mm
    assert pusher.safe_height_m is None and spec.safe_height_m == pytest.approx(0.0254 + 0.0096)
    assert p.return_home is False
    plant = MakeArmControllerPlant(spec)
    X = plant.GetFrameByName(am.BASE_LINK).CalcPoseInWorld(plant.CreateDefaultContext())
    assert np.allclose(X.translation(), spec.arm_base_xyz_m)
    assert RollPitchYaw(X.rotation()).yaw_angle() == pytest.approx(spec.arm_base_yaw_rad)
    assert np.allclose(plant.GetDefaultPositions(), spec.home_positions_rad)


def test_zero_length_lines_plan_without_crashing():
    # A zero-length push and a lift from the safe height used to divide 0 by 0 and hand IK a
    # NaN target, which aborts the process inside Drake.
    from rearrange_drake.robot.systems.push_motion import PushMotionPlanner

    params = PushControllerParams()
    planner = PushMotionPlanner(MakeArmControllerPlant(), params)
    q = np.array(params.home_positions_rad)
    traj = planner.plan_push(0.0, q, (0.0, 0.0), (1.0, 0.0), 0.0)
    t0, t1 = traj.phase_interval("push")
    tip0 = planner.tip_pose(traj.value(t0)).translation()
    tip1 = planner.tip_pose(traj.value(t1)).translation()
    assert np.linalg.norm(tip1 - tip0) < 1e-3  # no travel
    assert np.all(np.isfinite(traj.end_positions_rad))
    lift = planner.plan_lift_and_home(0.0, traj.end_positions_rad, False)
    assert np.allclose(lift.end_positions_rad, traj.end_positions_rad)
