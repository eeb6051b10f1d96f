"""The AprilTag estimator in the station on rendered images (Drake's VTK renderer, headless):
a few blocks at chosen poses, the default under-table camera, checked against ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rearrange_drake.robot.perception.cameras import overhead_camera, under_table_camera


def _station(tmp_path, *, estimator, cameras, yaw_deg=(10.0, -35.0, 62.0, 171.0)):
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station import MakeRearrangementStation
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    scenario = LoadScenario(filename="smoke")
    scenario.estimator = estimator
    scenario.cameras = cameras
    task = ResolveStationSpec(scenario).task
    state = np.array(task.initial_state, dtype=float)
    state[:, 2] = np.radians(yaw_deg[: len(state)])  # off-grid yaws (problem angles are radians)
    task = dataclasses.replace(task, initial_state=state)
    diagram = MakeRearrangementStation(scenario, spec=ResolveStationSpec(scenario, task=task),
                                       block_cache_dir=tmp_path / "blocks")
    return diagram


def _simulate(diagram, t_s):
    from pydrake.systems.analysis import Simulator

    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    diagram.GetInputPort("iiwa.feedforward_torque").FixValue(ctx, np.zeros(7))
    diagram.GetInputPort("iiwa.position").FixValue(ctx, np.zeros(7))
    diagram.GetInputPort("iiwa.position").FixValue(ctx, diagram.GetOutputPort("iiwa.position_measured").Eval(ctx))
    sim.Initialize()
    first = diagram.GetOutputPort("estimated_poses").Eval(ctx)
    if t_s > 0:
        sim.AdvanceTo(t_s)
    return ctx, first


def _errors(est, truth):
    pos = np.hypot(*(est.poses[:, :2] - truth[:, :2]).T)
    yaw = np.degrees(np.abs((est.poses[:, 2] - truth[:, 2] + math.pi) % (2 * math.pi) - math.pi))
    return pos, yaw


@pytest.mark.parametrize("camera", ["under_table", "overhead"])
def test_rendered_tags_match_ground_truth(tmp_path, camera):
    config = under_table_camera() if camera == "under_table" else overhead_camera()
    diagram = _station(tmp_path, estimator="apriltag", cameras={camera: config})
    ctx, first = _simulate(diagram, 0.25)  # updates at 0, 0.1, 0.2
    est = diagram.GetOutputPort("estimated_poses").Eval(ctx)
    truth = diagram.GetOutputPort("block_poses").Eval(ctx).reshape(-1, 3)
    n = len(truth)
    assert first.time_s == 0.0 and first.seen_now.all()  # valid right after Initialize
    assert est.time_s == pytest.approx(0.2) and est.seen_now.all() and len(est.ids) == n == 4
    pos, yaw = _errors(est, truth)
    assert pos.max() < 1.0e-3, pos
    assert yaw.max() < 2.0, yaw
    assert sum(est.rejected.values()) == 0


def test_ground_truth_estimator_in_the_station(tmp_path):
    diagram = _station(tmp_path, estimator="ground_truth", cameras={})
    ctx, first = _simulate(diagram, 0.0)
    truth = diagram.GetOutputPort("block_poses").Eval(ctx).reshape(-1, 3)
    np.testing.assert_allclose(first.poses[:, :2], truth[:, :2])
    np.testing.assert_allclose(first.poses[:, 2], (truth[:, 2] + math.pi) % (2 * math.pi) - math.pi, atol=1e-12)
    assert first.seen_now.all()


@pytest.mark.parametrize("camera", ["under_table", "overhead"])
def test_cube_rolled_onto_a_side_in_a_packed_cluster_is_seen(tmp_path, camera):
    """Sorting-32 seed 3 lost a block that had rolled onto a side face (true height 12.7 mm = half
    the side, against 12.65 mm, half the trimmed collision height, for a block on its bottom face;
    "tilt" 0) in a packed cluster: a cube's sides carry its tag, so all four of a 2 x 2 cluster are
    seen, whichever face is down: bottom, -y side (rolled about x), -x side (about y), top."""
    from pydrake.math import RigidTransform, RotationMatrix

    from rearrange_drake.robot.block_models import RATTLE_ASYMMETRY_M

    side = 0.0254
    config = under_table_camera() if camera == "under_table" else overhead_camera()
    diagram = _station(tmp_path, estimator="apriltag", cameras={camera: config})
    ctx = diagram.CreateDefaultContext()
    plant = diagram.GetSubsystemByName("plant")
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    yaw, c, d = 0.33, np.array([0.083, -0.0625]), side + 5e-5  # touching, at the green goal
    u, w = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    flat_z, side_z = (side - RATTLE_ASYMMETRY_M) / 2, side / 2
    # (rotation after the yaw, height, image-right axis of the face seen from below, from above)
    rolls = [(RotationMatrix(), flat_z, (1, 0, 0), (1, 0, 0)),
             (RotationMatrix.MakeXRotation(math.pi / 2), side_z, (1, 0, 0), (1, 0, 0)),
             (RotationMatrix.MakeYRotation(-math.pi / 2), side_z, (0, 0, -1), (0, 0, 1)),
             (RotationMatrix.MakeXRotation(math.pi), flat_z, (1, 0, 0), (1, 0, 0))]
    expected = {}
    for k, (R0, z, right_below, right_above) in enumerate(rolls):
        xy = c + (k % 2 - 0.5) * d * u + (k // 2 - 0.5) * d * w
        R = RotationMatrix.MakeZRotation(yaw).multiply(R0)
        plant.SetFreeBodyPose(pctx, plant.GetBodyByName(f"block_{k}"), RigidTransform(R, [xy[0], xy[1], z]))
        right = R.matrix() @ np.array(right_below if camera == "under_table" else right_above, float)
        expected[k] = (xy[0], xy[1], math.atan2(right[1], right[0]))
    image = diagram.GetOutputPort(f"{camera}.rgb_image").Eval(ctx).data
    frame = diagram.GetSubsystemByName("pose_estimator").estimate_images({camera: image})
    assert sorted(frame.poses) == [0, 1, 2, 3], frame.rejected
    assert sum(frame.rejected.values()) == 0
    for k, (x, y, th) in expected.items():
        px, py, pth = frame.poses[k]
        assert math.hypot(px - x, py - y) < 1.0e-3, k
        assert abs((pth - th + math.pi) % (2 * math.pi) - math.pi) < math.radians(2.0), k
