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
