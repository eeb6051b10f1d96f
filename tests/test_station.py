"""The simulated station: ports, resting blocks, joint-level arm control, camera, estimator."""

import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pydrake.systems.analysis import Simulator

from rearrange_drake.robot.scenario import LoadScenario
from rearrange_drake.robot.station import IIWA_OUTPUTS, MakeRearrangementStation
from rearrange_drake.robot.station_spec import ResolveStationSpec


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("blocks")


@pytest.fixture(scope="module")
def smoke():
    return LoadScenario(filename="smoke")


def _start(station, q=None):
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    q0 = station.GetOutputPort("iiwa.position_measured").Eval(context).copy()
    station.GetInputPort("iiwa.position").FixValue(context, q0 if q is None else q)
    station.GetInputPort("iiwa.feedforward_torque").FixValue(context, np.zeros(7))
    simulator.Initialize()
    return simulator, context, q0


def test_ports_names_and_sizes(smoke, cache_dir):
    station = MakeRearrangementStation(smoke, block_cache_dir=cache_dir)
    inputs = {station.get_input_port(i).get_name(): station.get_input_port(i).size()
              for i in range(station.num_input_ports())}
    assert inputs == {"iiwa.position": 7, "iiwa.feedforward_torque": 7}
    outputs = {station.get_output_port(i).get_name(): station.get_output_port(i)
               for i in range(station.num_output_ports())}
    for name in IIWA_OUTPUTS:
        assert outputs[f"iiwa.{name}"].size() == 7
    assert outputs["iiwa.state_estimated"].size() == 14
    assert outputs["block_poses"].size() == 3 * 4
    assert outputs["block_tilts"].size() == 4
    for name in ("contact_results", "query_object", "body_poses", "under_table.rgb_image",
                 "under_table.depth_image_32f", "estimated_poses"):
        assert name in outputs, name
    plant = station.GetSubsystemByName("plant")
    assert plant.HasModelInstanceNamed("iiwa")
    assert all(plant.HasBodyNamed(f"block_{k}") for k in range(4))
    assert plant.time_step() == 0.004

    systems = {s.get_name() for s in station.GetSystems()}
    assert not any("LcmPublisher" in name or "image_to_lcm" in name for name in systems)  # images on demand only

    context = station.CreateDefaultContext()
    task = ResolveStationSpec(smoke).task
    expected = task.initial_state * np.array([0.001, 0.001, 1.0])
    np.testing.assert_allclose(station.GetOutputPort("block_poses").Eval(context).reshape(-1, 3), expected,
                               atol=1e-12)


def test_the_ground_truth_estimator_reads_the_stations_tilts(smoke, cache_dir):
    from dataclasses import replace

    from pydrake.math import RigidTransform, RollPitchYaw

    scenario = replace(smoke, estimator="ground_truth")
    station = MakeRearrangementStation(scenario, block_cache_dir=cache_dir)
    context = station.CreateDefaultContext()
    assert np.allclose(station.GetOutputPort("block_tilts").Eval(context), 0.0, atol=1e-9)
    plant = station.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(context)
    body = plant.GetBodyByName("block_2")
    X = plant.EvalBodyPoseInWorld(plant_context, body)
    tipped = RigidTransform(RollPitchYaw(np.radians(30.0), 0.0, 0.0), X.translation() + [0.0, 0.0, 0.005])
    plant.SetFreeBodyPose(plant_context, body, tipped)
    tilts = station.GetOutputPort("block_tilts").Eval(context)
    assert tilts[2] == pytest.approx(30.0) and np.allclose(np.delete(tilts, 2), 0.0, atol=1e-9)
    est = station.GetOutputPort("estimated_poses").Eval(context)
    assert est.seen_now.tolist() == [True, True, False, True]  # the tipped block is not seen


def test_blocks_resting_stay_put_and_the_arm_holds(smoke, cache_dir):
    station = MakeRearrangementStation(smoke, block_cache_dir=cache_dir)
    simulator, context, q0 = _start(station)
    plant = station.GetSubsystemByName("plant")
    start = station.GetOutputPort("block_poses").Eval(context).copy()
    simulator.AdvanceTo(0.6)
    end = station.GetOutputPort("block_poses").Eval(context)
    moved = (end - start).reshape(-1, 3)
    assert np.abs(moved[:, :2]).max() < 1e-5  # < 0.01 mm
    assert np.abs(moved[:, 2]).max() < 1e-4  # rad
    plant_context = plant.GetMyContextFromRoot(context)
    for k in range(4):  # no rattle (drake#22213): resting blocks are still
        v = plant.GetBodyByName(f"block_{k}").EvalSpatialVelocityInWorld(plant_context)
        assert np.linalg.norm(v.translational()) < 1e-4 and np.linalg.norm(v.rotational()) < 1e-2
        z = plant.GetBodyByName(f"block_{k}").EvalPoseInWorld(plant_context).translation()[2]
        assert abs(z - 0.0127) < 2e-4  # resting on the table top (z = 0)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.position_measured").Eval(context), q0, atol=1e-3)
    contacts = station.GetOutputPort("contact_results").Eval(context)
    assert contacts.num_hydroelastic_contacts() == 4  # each block on the table, nothing else
    assert np.all(np.isfinite(station.GetOutputPort("iiwa.torque_measured").Eval(context)))


def test_arm_follows_a_joint_position_command(smoke, cache_dir):
    station = MakeRearrangementStation(smoke, block_cache_dir=cache_dir)
    simulator, context, q0 = _start(station)
    target = q0 + np.array([0.15, -0.1, 0.0, 0.1, 0.0, -0.1, 0.2])
    station.GetInputPort("iiwa.position").FixValue(context, target)
    simulator.AdvanceTo(1.5)
    q = station.GetOutputPort("iiwa.position_measured").Eval(context)
    np.testing.assert_allclose(q, target, atol=5e-3)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.position_commanded").Eval(context), target)
    assert np.abs(station.GetOutputPort("iiwa.velocity_estimated").Eval(context)).max() < 0.05


def test_under_table_camera_sees_bottom_tags_and_estimator_reports_poses(smoke, cache_dir):
    station = MakeRearrangementStation(smoke, block_cache_dir=cache_dir)
    simulator, context, _ = _start(station)
    image = station.GetOutputPort("under_table.rgb_image").Eval(context)
    assert (image.height(), image.width()) == (480, 640)
    gray = cv2.cvtColor(np.ascontiguousarray(image.data[:, :, :3]), cv2.COLOR_RGB2GRAY)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    _, ids, _ = detector.detectMarkers(gray)
    assert ids is not None and sorted(int(i) for i in ids.ravel()) == [0, 1, 2, 3]  # table not rendered
    estimate = station.GetOutputPort("estimated_poses").Eval(context)
    truth = station.GetOutputPort("block_poses").Eval(context).reshape(-1, 3)
    np.testing.assert_array_equal(estimate.ids, [0, 1, 2, 3])
    np.testing.assert_allclose(estimate.poses, truth, atol=1e-9)


def test_spec_argument_places_the_blocks(smoke, cache_dir):
    task = ResolveStationSpec(smoke).task
    state = task.initial_state.copy()
    state[0] = [-100.0, -20.0, 0.3]
    moved = task.problem.make_task(0, initial_state=state)
    station = MakeRearrangementStation(smoke, spec=ResolveStationSpec(smoke, task=moved), block_cache_dir=cache_dir)
    context = station.CreateDefaultContext()
    np.testing.assert_allclose(station.GetOutputPort("block_poses").Eval(context)[:3], [-0.1, -0.02, 0.3])
    import dataclasses

    broken = dataclasses.replace(moved, initial_state=state[:3])
    with pytest.raises(ValueError, match="blocks"):
        ResolveStationSpec(smoke, task=broken)
    with pytest.raises(ValueError, match="different Scenario"):
        MakeRearrangementStation(LoadScenario(filename="smoke"), spec=ResolveStationSpec(smoke))


def test_station_owns_its_controller_plant_and_applies_the_driver_config(cache_dir):
    import gc

    scenario = LoadScenario(filename="smoke")
    scenario.arm.driver.desired_kp_gains = np.full(7, 50.0)
    scenario.cameras = {}
    station = MakeRearrangementStation(scenario, block_cache_dir=cache_dir)
    gc.collect()  # nothing but the diagram refers to the driver's controller plant
    simulator, context, q0 = _start(station)
    target = q0 + np.array([0.15, -0.1, 0.0, 0.1, 0.0, -0.1, 0.2])
    station.GetInputPort("iiwa.position").FixValue(context, target)
    simulator.AdvanceTo(0.1)
    soft = station.GetOutputPort("iiwa.position_measured").Eval(context).copy()
    stiff = LoadScenario(filename="smoke")
    stiff.cameras = {}
    stiff_station = MakeRearrangementStation(stiff, block_cache_dir=cache_dir)
    stiff_sim, stiff_context, _ = _start(stiff_station)
    stiff_station.GetInputPort("iiwa.position").FixValue(stiff_context, target)
    stiff_sim.AdvanceTo(0.1)
    stiff = stiff_station.GetOutputPort("iiwa.position_measured").Eval(stiff_context)
    assert np.abs(soft - q0).max() < np.abs(stiff - q0).max()  # lower gains: slower towards the target


_MESHCAT_SCRIPT = r"""
import sys
import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from rearrange_drake.robot.scenario import LoadScenario
from rearrange_drake.robot.station import MakeRearrangementStation
meshcat = Meshcat()
scenario = LoadScenario(filename="smoke")
scenario.cameras = {}
station = MakeRearrangementStation(scenario, meshcat=meshcat, block_cache_dir=sys.argv[1])
simulator = Simulator(station)
context = simulator.get_mutable_context()
station.GetInputPort("iiwa.position").FixValue(context, station.GetOutputPort("iiwa.position_measured").Eval(context))
station.GetInputPort("iiwa.feedforward_torque").FixValue(context, np.zeros(7))
simulator.AdvanceTo(0.05)
print(meshcat.HasPath("/drake/illustration"), meshcat.HasPath("/drake/illustration/block_0"))
"""


def test_meshcat_visualization(cache_dir):
    """With a Meshcat the station adds Drake's visualizers (a subprocess: the tests' DRAKE_ALLOW_NETWORK=none
    disables Meshcat's local web server, so this one allows only "meshcat")."""
    env = dict(os.environ, DRAKE_ALLOW_NETWORK="meshcat")
    run = subprocess.run([sys.executable, "-c", _MESHCAT_SCRIPT, str(cache_dir)], env=env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[-2:] == ["True", "True"]


def test_apriltag_estimator_wired_to_the_under_table_camera(cache_dir):
    scenario = LoadScenario(filename="smoke")
    scenario.estimator = "apriltag"
    station = MakeRearrangementStation(scenario, block_cache_dir=cache_dir)
    simulator, context, _ = _start(station)
    estimate = station.GetOutputPort("estimated_poses").Eval(context)
    truth = station.GetOutputPort("block_poses").Eval(context).reshape(-1, 3)
    assert estimate.seen_now.all()
    np.testing.assert_allclose(estimate.poses[:, :2], truth[:, :2], atol=1.5e-3)  # from the bottom tags
    yaw_error = np.angle(np.exp(4j * (estimate.poses[:, 2] - truth[:, 2]))) / 4  # square: modulo 90 deg
    assert np.abs(yaw_error).max() < np.radians(2)

    no_camera = LoadScenario(filename="smoke")
    no_camera.estimator, no_camera.cameras = "apriltag", {}
    from rearrange_drake.core.errors import InputError

    with pytest.raises(InputError, match="estimator"):
        MakeRearrangementStation(no_camera, block_cache_dir=cache_dir)


def test_safe_height_below_the_blocks_clearance_is_bad_input():
    """A safe height that does not clear the 25.4 mm blocks by 8 mm would drag the fence
    through the blocks in every transit: refused naming the key; the shipped 35 mm passes."""
    from rearrange_drake.core.errors import InputError

    with pytest.raises(InputError) as e:
        ResolveStationSpec(LoadScenario(data="problem: sorting-32\npusher: {safe_height_m: 0.03}\n"))
    assert e.value.key == "pusher.safe_height_m" and "tallest block" in str(e.value)
    assert ResolveStationSpec(LoadScenario(filename="sorting-32")).scenario.pusher.safe_height_m == 0.035
