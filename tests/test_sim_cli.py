"""`rearrange sim`: a tiny plan executed by the arm in the smoke station; bad inputs."""

import json

import numpy as np
import pytest

from rearrange_drake.cli import main
from rearrange_drake.core.data_paths import models_dir

SMOKE_PROBLEM = str(models_dir() / "problems" / "smoke-4.yaml")


@pytest.fixture(scope="module")
def smoke_plan(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "plan.json"
    rc = main(["plan", SMOKE_PROBLEM, "--max-iterations", "3", "--seed", "0", "--out", str(path), "-q"])
    assert rc in (0, 1) and path.is_file()
    return path


def test_sim_runs_plan_writes_errors_and_recording(smoke_plan, tmp_path, monkeypatch, capsys):
    # Meshcat serves on localhost only; Drake refuses it under DRAKE_ALLOW_NETWORK=none.
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "meshcat")
    out, html = tmp_path / "errors.json", tmp_path / "run.html"
    rc = main(["sim", "smoke", "--plan", str(smoke_plan), "--out", str(out), "--record", str(html), "-q"])
    assert rc == 0
    plan = json.loads(smoke_plan.read_text())
    rep = json.loads(out.read_text())
    assert rep["pushes_sent"] == len(plan["pushes"]) == len(rep["pushes"]) >= 1
    assert rep["pushes_done"] == len(plan["pushes"]) and rep["pushes_aborted"] == 0
    # the pushes were sent as planned (problem units), one after another
    for sent, planned in zip(rep["pushes"], plan["pushes"]):
        assert sent["kind"] == "plan" and sent["fault"] == ""
        assert np.allclose(sent["start"], planned["start"], atol=1e-5)
        assert sent["distance"] == pytest.approx(planned["distance"], abs=1e-5)
    assert rep["sim_time_s"] > 0 and rep["real_time_rate"] > 0
    assert [b["id"] for b in rep["blocks"]] == [0, 1, 2, 3]
    # the arm did what the surrogate predicted, to within a few mm
    err = np.array([b["surrogate_position_error_m"] for b in rep["blocks"]])
    assert err.max() < 0.008, err
    initial, predicted = np.array(plan["initial_state"]), np.array(plan["final_state"])
    final = np.array([b["final"] for b in rep["blocks"]])
    still = np.hypot(*(predicted - initial)[:, :2].T) < 1e-9  # blocks no push touches
    assert still.any()
    assert np.all(np.hypot(*(final - initial)[still, :2].T) < 0.5)  # mm
    assert rep["summary"]["num_constrained"] == 4
    assert all(b["goal_position_error_m"] == pytest.approx(b["goal_position_error"] / 1000, abs=1e-5)
               for b in rep["blocks"])
    assert rep["max_block_height_m"] < 0.02
    text = html.read_text()
    assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:2000].lower()
    assert len(text) > 10000
    printed = capsys.readouterr().out
    assert "pushes done" in printed and "surrogate error" in printed


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rearrange: error:"), err
    return err[0]


def test_missing_plan_file(tmp_path, capsys):
    assert main(["sim", "smoke", "--plan", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in _error_line(capsys)


def test_plan_for_another_problem(smoke_plan, tmp_path, capsys):
    plan = json.loads(smoke_plan.read_text())
    plan["problem"] = "sorting-32"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(plan))
    assert main(["sim", "smoke", "--plan", str(other)]) == 2
    line = _error_line(capsys)
    assert "other.json" in line and "problem" in line and "sorting-32" in line


@pytest.mark.parametrize("text, key", [("problem: sorting-32\nbogus_field: 1\n", "bogus_field"),
                                       ("problem: sorting-32\npusher: {speed_m_per_s: -1}\n", "speed_m_per_s")])
def test_malformed_scenario(smoke_plan, tmp_path, capsys, text, key):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    assert main(["sim", str(bad), "--plan", str(smoke_plan)]) == 2
    line = _error_line(capsys)
    assert "bad.yaml" in line and key in line
