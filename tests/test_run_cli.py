"""`rearrange run`: the closed loop from the command line on the tiny scenario; bad inputs."""

import json
import math

import numpy as np
import pytest

from rearrange_drake.cli import main
from rearrange_drake.core.data_paths import models_dir

TINY_PROBLEM = models_dir() / "problems" / "tiny-2.yaml"


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rearrange: error:"), err
    return err[0]


def _scenario(tmp_path, text, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(f"problem: {TINY_PROBLEM}\n" + text)
    return path


def test_unknown_scenario(capsys):
    assert main(["run", "no-such-scenario"]) == 2
    assert "no-such-scenario" in _error_line(capsys)


@pytest.mark.parametrize("text, key", [
    ("closed_loop: {deviation_m: -1.0}\n", "closed_loop.deviation_m"),
    ("closed_loop: {algorithm: astar}\n", "closed_loop.algorithm"),
    ("closed_loop: {max_pushes: 0}\n", "closed_loop.max_pushes"),
    ("closed_loop: {replan_shorten_time_s: -1.0}\n", "closed_loop.replan_shorten_time_s"),
    ("closed_loop: {planning_clock: sundial}\n", "closed_loop.planning_clock"),
    ("closed_loop: {bogus_field: 1}\n", "bogus_field"),
])
def test_a_bad_closed_loop_field(tmp_path, capsys, text, key):
    bad = _scenario(tmp_path, text)
    assert main(["run", str(bad), "--estimator", "ground_truth"]) == 2
    line = _error_line(capsys)
    assert "bad.yaml" in line and key in line


def test_apriltag_estimator_needs_a_camera(tmp_path, capsys):
    nocam = _scenario(tmp_path, "estimator: ground_truth\n", "nocam.yaml")
    assert main(["run", str(nocam), "--estimator", "apriltag"]) == 2
    line = _error_line(capsys)
    assert "nocam.yaml" in line and "cameras" in line and "ground_truth" in line
    # a problem given alone runs in the default scenario, which has no camera either
    assert main(["run", str(TINY_PROBLEM)]) == 2
    assert "cameras" in _error_line(capsys)


@pytest.mark.parametrize("where", ["missing-folder", "folder"])
def test_unwritable_out(tmp_path, capsys, where):
    out = tmp_path / "nope" / "run.json" if where == "missing-folder" else tmp_path
    assert main(["run", "tiny", "--estimator", "ground_truth", "--out", str(out), "-q"]) == 2
    line = _error_line(capsys)
    assert "--out" in line and str(out) in line
    assert not (tmp_path / "run.json").exists()


def test_a_tiny_run_writes_the_run_log(tmp_path, capsys):
    out = tmp_path / "run.json"
    rc = main(["run", "tiny", "--estimator", "ground_truth", "--out", str(out), "-q"])
    printed = capsys.readouterr()
    assert rc == 0, printed
    assert printed.out.startswith("solved: tiny-2 seed 0, 2/2 objects at goal")
    log = json.loads(out.read_text())
    assert log["format"] == "rearrange-run" and log["command"] == "run" and log["target"] == "tiny"
    assert log["problem"] == "tiny-2" and log["estimator"] == "ground_truth" and log["algorithm"] == "ils"
    assert log["seed"] == 0 and log["units"]["length"] == "mm"
    assert log["mode"] == "solved" and log["solved"] is True and log["reason"] == ""
    assert log["objects_at_goal"] == log["num_objects"] == log["final_objects_at_goal"] == 2
    assert log["sim_time_s"] > 0 and log["wall_time_s"] > 0 and log["real_time_rate"] > 0
    pushes = log["pushes"]
    assert len(pushes) == log["pushes_sent"] == log["pushes_done"] >= 1 and log["pushes_aborted"] == 0
    assert [p["index"] for p in pushes] == list(range(len(pushes)))
    assert pushes[0]["kind"] == "replan" and {p["kind"] for p in pushes} <= {"follow", "repair", "replan"}
    assert {p["planned_by"] for p in pushes} == {log["algorithm"]}  # no stall_algorithm: one algorithm plans
    for p in pushes:
        assert p["fault"] == "" and p["t_end_s"] > p["t_sent_s"]
        assert 0 <= p["prediction_error_mean_mm"] <= p["prediction_error_max_mm"] < 10.0
        assert math.isfinite(p["prediction_yaw_error_max_deg"])
        assert p["command"]["distance_m"] == pytest.approx(p["distance"] / 1000, abs=1e-6)
    assert pushes[-1]["objects_at_goal"] == 2
    assert sum(len(p["gained"]) - len(p["lost"]) for p in pushes) == 2
    assert all(set(p["lost_unpredicted"]) <= set(p["lost"]) for p in pushes)
    assert log["final_source"] == "ground_truth"
    blocks = log["blocks"]
    assert [b["id"] for b in blocks] == [0, 1] and [b["class"] for b in blocks] == ["red", "blue"]
    for b in blocks:
        assert b["at_goal"] is True and 0 <= b["position_error_mm"] <= 35.0 and b["yaw_error_deg"] is None
    assert log["goal_position_error_mm"]["max"] == max(b["position_error_mm"] for b in blocks)
    assert log["not_flat_events"] == [] and log["blocks_not_flat"] == []  # nothing tipped or rolled, push by push
    assert all("before" not in p and "observed" not in p for p in pushes)  # states only with --log-states


def test_log_states_writes_each_pushs_block_states(tmp_path, capsys):
    out = tmp_path / "run.json"
    assert main(["run", "tiny", "--estimator", "ground_truth", "--out", str(out), "--log-states", "-q"]) == 0
    log = json.loads(out.read_text())
    pushes = log["pushes"]
    for p in pushes:
        for key in ("before", "predicted", "observed"):
            assert np.asarray(p[key]).shape == (2, 3), key
    for a, b in zip(pushes, pushes[1:]):  # each push is decided from the observation that ended the last
        assert b["before"] == a["observed"]
    final = np.array([b["pose"] for b in log["blocks"]])
    assert np.abs(np.asarray(pushes[-1]["observed"]) - final).max() < 0.1  # mm: ground truth, the blocks at rest


def test_a_too_small_time_cap_exits_1_with_the_reason(tmp_path, capsys):
    out = tmp_path / "run.json"
    rc = main(["run", "tiny", "--estimator", "ground_truth", "--max-sim-s", "1", "--out", str(out), "-q"])
    printed = capsys.readouterr().out
    assert rc == 1
    log = json.loads(out.read_text())
    assert log["mode"] == "failed" and log["solved"] is False
    assert log["reason"].startswith("simulated time cap reached (1 s)"), log["reason"]
    assert log["sim_time_s"] < 3
    assert "NOT solved (simulated time cap reached" in printed
