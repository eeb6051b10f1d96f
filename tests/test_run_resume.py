"""`rearrange run --resume`: a stopped simulated run goes on from the last push boundary of its log."""

import json

import numpy as np
import pytest

from rearrange_drake.cli import main
from rearrange_drake.robot import execution, resume as resume_mod


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rearrange: error:"), err
    return err[0]


def _stop_after(monkeypatch, pushes: int):
    """Make the next run stop (as Ctrl-C would) once ``pushes`` pushes have ended."""
    real = execution.SimulateRearrangement

    def stopping(diagram, simulator, *, on_push=None, **kwargs):
        def wrapped(loop):
            on_push(loop)
            if sum(1 for r in loop.records if r.finished) >= pushes:
                raise KeyboardInterrupt
        return real(diagram, simulator, on_push=wrapped, **kwargs)

    monkeypatch.setattr(execution, "SimulateRearrangement", stopping)


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """The tiny scenario with ground truth, stopped after its first push."""
    mp = pytest.MonkeyPatch()
    _stop_after(mp, 1)
    out = tmp_path_factory.mktemp("resume") / "run.json"
    try:
        rc = main(["run", "tiny", "--estimator", "ground_truth", "--out", str(out), "-q"])
    finally:
        mp.undo()
    assert rc == 130
    return out, json.loads(out.read_text())


def test_a_stopped_run_logs_where_to_resume(stopped_run):
    _, log = stopped_run
    assert log["mode"] == "interrupted" and log["segments"] == [{"first_push": 0, "sim_time_s": 0.0, "wall_time_s": 0.0}]
    rs = log["resume_state"]
    assert rs["after_push"] == 0 and rs["sim_time_s"] >= log["pushes"][0]["t_end_s"]
    poses = np.asarray(rs["block_poses_m"])
    assert poses.shape == (2, 7)
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-6)
    assert np.allclose(poses[:, 2], poses[0, 2], atol=1e-3)  # both flat on the table
    # the boundary is where the first push left the blocks: the true poses when the run stopped,
    # a moment later, with the arm in the air
    mpu = log["units"]["meters_per_unit"]
    for b, p in zip(log["blocks"], poses):
        assert np.allclose(np.asarray(b["pose"][:2]) * mpu, p[:2], atol=1e-4)


def test_a_resumed_run_goes_on_from_the_log_and_keeps_what_was_done(stopped_run, tmp_path, capsys):
    src, first = stopped_run
    out = tmp_path / "resumed.json"
    rc = main(["run", "tiny", "--estimator", "ground_truth", "--resume", str(src), "--out", str(out), "-q"])
    printed = capsys.readouterr()
    assert rc == 0, printed
    log = json.loads(out.read_text())
    assert log["mode"] == "solved" and log["final_objects_at_goal"] == 2
    pushes = log["pushes"]
    assert [p["index"] for p in pushes] == list(range(len(pushes))) and len(pushes) >= 2
    assert pushes[0] == first["pushes"][0]  # the first part's push, verbatim
    assert log["pushes_sent"] == len(pushes) == log["pushes_done"] + log["pushes_aborted"]
    t0 = first["resume_state"]["sim_time_s"]
    assert all(p["t_sent_s"] >= t0 for p in pushes[1:])  # the second part's times go on from the boundary
    assert log["sim_time_s"] > t0 and log["wall_time_s"] > first["wall_time_s"]
    assert log["replans"] >= first["replans"] + 1  # the second part planned afresh, counting on
    seg = log["segments"]
    assert len(seg) == 2 and seg[1]["first_push"] == 1 and seg[1]["sim_time_s"] == t0
    assert seg[1]["resumed_from"] == "run.json"
    assert log["resume_state"]["after_push"] == len(pushes) - 1
    assert "resuming" not in printed.err  # -q


def test_a_resumed_station_starts_the_blocks_at_the_logged_poses(stopped_run):
    from pydrake.math import RigidTransform

    from rearrange_drake.commands.targets import load_target
    from rearrange_drake.robot.station import MakeRearrangementStation
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    src, first = stopped_run
    scenario = load_target("tiny")
    spec = ResolveStationSpec(scenario)
    log = json.loads(src.read_text())
    # tip block 1 onto its side in the log: a resumed run must start it tipped, not flat
    q = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]
    log["resume_state"]["block_poses_m"][1][2] = 0.02
    log["resume_state"]["block_poses_m"][1][3:] = q
    edited = src.parent / "tipped.json"
    edited.write_text(json.dumps(log))
    header = {k: log[k] for k in resume_mod.RESUMABLE_KEYS}
    r = resume_mod.LoadRunLog(edited, header=header, num_blocks=2, table_xy_bounds_m=spec.table_xy_bounds_m)
    assert r.so_far.pushes_sent == 1 and r.so_far.replans == first["replans"]
    resumed = resume_mod.ResumedSpec(spec, r)
    assert np.allclose(resumed.task.initial_state[:, :2] * spec.meters_per_unit, r.block_transforms_m[:, :2])
    assert [g.block_ids for g in resumed.task.goals] == [g.block_ids for g in spec.task.goals]
    station = MakeRearrangementStation(scenario, spec=resumed)
    plant = station.GetSubsystemByName("plant")
    ctx = plant.CreateDefaultContext()
    for k, b in enumerate(resumed.blocks):
        body = plant.GetBodyByName(f"block_{b.block_id}")
        X: RigidTransform = plant.EvalBodyPoseInWorld(ctx, body)
        want = r.block_transforms_m[k]
        assert np.allclose(X.translation(), want[:3], atol=1e-9)
        qq = X.rotation().ToQuaternion()
        got = np.array([qq.w(), qq.x(), qq.y(), qq.z()])
        assert min(np.abs(got - want[3:]).max(), np.abs(got + want[3:]).max()) < 1e-6  # logged to 7 digits


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.update(mode="solved"), "mode"),
    (lambda d: d.update(mode="failed", reason="block 3 left the table"), "mode"),
    (lambda d: d.pop("resume_state"), "resume_state"),
    (lambda d: d["resume_state"]["block_poses_m"].pop(), "resume_state.block_poses_m"),
    (lambda d: d["resume_state"]["block_poses_m"][0].__setitem__(0, 5.0), "resume_state.block_poses_m[0]"),
    (lambda d: d["resume_state"]["block_poses_m"][1].__setitem__(3, float("nan")), "resume_state.block_poses_m[1]"),
    (lambda d: d["resume_state"].__setitem__("sim_time_s", -1), "resume_state.sim_time_s"),
    (lambda d: d["resume_state"].__setitem__("sim_time_s", 5000.0), "resume_state.sim_time_s"),
    (lambda d: d.update(seed=3), "seed"),
    (lambda d: d.update(estimator="apriltag"), "estimator"),
    (lambda d: d.update(format="rearrange-plan"), "format"),
    (lambda d: d.update(replans=-2), "replans"),
    (lambda d: d["pushes"][0].update(index="zero"), "pushes[0]"),
])
def test_a_log_that_cannot_be_resumed_is_refused_in_one_line(stopped_run, tmp_path, capsys, edit, key):
    src, _ = stopped_run
    log = json.loads(src.read_text())
    edit(log)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(log).replace("NaN", "NaN"))
    before = bad.read_bytes()
    assert main(["run", "tiny", "--estimator", "ground_truth", "--resume", str(bad), "-q"]) == 2
    line = _error_line(capsys)
    assert "bad.json" in line and f"{key}:" in line, line
    assert bad.read_bytes() == before  # nothing written over the log


@pytest.mark.parametrize("content", [b"", b"{not json", b"[1, 2]", b"\xff\xfe", b"[" * 100_000])
def test_a_file_that_is_not_a_run_log_is_refused(tmp_path, capsys, content):
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    assert main(["run", "tiny", "--estimator", "ground_truth", "--resume", str(bad), "-q"]) == 2
    assert "bad.json" in _error_line(capsys)


def test_an_oversized_log_is_refused_before_it_is_parsed(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(resume_mod, "MAX_RUN_LOG_BYTES", 1000)
    big = tmp_path / "big.json"
    big.write_text(json.dumps({"format": "rearrange-run", "pad": "x" * 2000}))
    assert main(["run", "tiny", "--estimator", "ground_truth", "--resume", str(big), "-q"]) == 2
    line = _error_line(capsys)
    assert "big.json" in line and "larger than" in line


def test_resume_is_for_simulated_runs_only(tmp_path, capsys):
    assert main(["run", "tiny", "--hardware", "--dry-run", "--resume", str(tmp_path / "x.json")]) == 2
    assert "--resume" in _error_line(capsys)
