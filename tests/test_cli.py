"""The ``rearrange`` command line: exit codes, one-line errors, the plan JSON, the
render, determinism, ``problems`` and ``word``."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import default_sigint
from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError
from rearrange_drake.core.files import write_json_atomic
from rearrange_drake.core.plan_io import read_plan, task_from_plan
from rearrange_drake.core.problem_file import library_names, load_problem

REPO = Path(__file__).resolve().parents[1]

TINY = """\
name: tiny-sort-8
description: 2 colours x 4 blocks into two halves
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace: {size: [40, 40], out_of_bounds: 2}
pusher: {shape: fence, length: 3, thickness: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: red, count: 4}
  - {name: blue, count: 4}
initial:
  random: {}
goals:
- {blocks: {class: red}, type: euclidean, points: [[9, 0, 0]], weights: [1, 1, 0], tolerance: 12}
- {blocks: {class: blue}, type: euclidean, points: [[-9, 0, 0]], weights: [1, 1, 0], tolerance: 12}
planner: {greedy_distance: 20, random_distance: 4, time_limit_s: 30}
"""


@pytest.fixture()
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("rearrange: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- exit codes
def test_solves_tiny_problem(tiny, tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", str(tiny), "--seed", "1", "--out", str(out), "--quiet"]) == 0
    stdout = capsys.readouterr().out
    assert stdout.startswith("solved")
    plan = read_plan(out)
    assert plan["solved"] is True
    assert plan["objects_at_goal"] == plan["num_objects"] == 8


def test_not_solved_exits_1(capsys):
    assert main(["plan", "sorting-24", "--max-iterations", "1", "--quiet"]) == 1
    assert capsys.readouterr().out.startswith("NOT solved")


@pytest.mark.parametrize("argv, needle", [
    (["plan", "no-such-problem"], "no-such-problem"),
    (["plan", "sorting-24", "--algorithm", "astar"], "--algorithm"),
    (["plan", "sorting-24", "--engine", "mujoco"], "--engine"),
    (["plan", "sorting-24", "--time-limit", "-1"], "--time-limit"),
    (["plan", "sorting-24", "--time-limit", "0"], "--time-limit"),
    (["plan", "sorting-24", "--time-limit", "nan"], "--time-limit"),
    (["plan", "sorting-24", "--seed", "-3"], "--seed"),
    (["plan", "sorting-24", "--max-iterations", "0"], "--max-iterations"),
    (["plan", "sorting-24", "--reorder-turn-cost", "-0.1"], "--reorder-turn-cost"),
    (["plan", "sorting-24", "--reorder-turn-cost", "inf"], "--reorder-turn-cost"),
    (["plan", "sorting-24", "--out", "/no/such/folder/plan.json"], "/no/such/folder"),
    (["plan", "sorting-24", "--render", "/no/such/folder/x.png"], "/no/such/folder"),
    (["frobnicate"], "frobnicate"),
    ([], "COMMAND"),
    (["word", "I%", "--out", "w.yaml"], "text[1]"),
    (["word", "Ic", "--out", "w.yaml", "--workspace", "axb"], "--workspace"),
    (["word", "Ic", "--out", "w.yaml", "--colors", "nocolour"], "colors"),
])
def test_bad_input_exits_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    cap = capsys.readouterr()
    line = _one_error_line(cap.err)
    assert needle in line
    assert cap.out == ""


def test_bad_yaml_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nunits: [unclosed\n")
    assert main(["plan", str(bad)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "bad.yaml" in line and "YAML" in line


def test_invalid_problem_field_exits_2(tiny, capsys):
    tiny.write_text(TINY.replace("tolerance: 12}", "tolerance: -1}", 1))
    assert main(["plan", str(tiny)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "tiny.yaml" in line and "goals[0].tolerance" in line


def test_out_is_a_folder_exits_2(tmp_path, capsys):
    assert main(["plan", "sorting-24", "--out", str(tmp_path), "--max-iterations", "1"]) == 2
    _one_error_line(capsys.readouterr().err)


def test_subprocess_no_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    bad = subprocess.run([sys.executable, "-m", "rearrange_drake.cli", "plan", "no-such-problem"],
                         capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert bad.returncode == 2
    _one_error_line(bad.stderr)
    ok = subprocess.run([sys.executable, "-m", "rearrange_drake", "plan", "sorting-24", "--max-iterations", "3"],
                        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert ok.returncode == 1, ok.stderr
    assert "Traceback" not in ok.stderr
    assert "kernels" in ok.stderr  # warm-up reported separately
    assert "\r" not in ok.stderr  # no live display on a non-TTY
    assert len(ok.stdout.strip().splitlines()) == 1 and "objects at goal" in ok.stdout


@pytest.mark.skipif(not hasattr(signal, "SIGINT") or sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_exits_130(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = tmp_path / "plan.json"
    proc = subprocess.Popen([sys.executable, "-m", "rearrange_drake.cli", "plan", "sorting-100", "--time-limit",
                             "60", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=env, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 90
        for line in proc.stderr:  # wait until planning has started
            if "kernels" in line or time.monotonic() > deadline:
                break
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err
    assert "interrupted" in err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# --------------------------------------------------------------------------- plan JSON
def test_plan_json_fields(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "sorting-24", "--seed", "2", "--max-iterations", "40", "--time-limit", "60",
                 "--out", str(out), "--states", "--quiet"]) in (0, 1)
    capsys.readouterr()
    plan = json.loads(out.read_text())
    n = load_problem("sorting-24").num_blocks
    types = {"problem": str, "problem_file": str, "algorithm": str, "engine": str, "seed": int, "solved": bool,
             "objects_at_goal": int, "num_objects": int, "cost": float, "planning_time_s": float,
             "compile_time_s": float, "iterations": int, "rollouts": int, "units": dict, "pusher": dict,
             "workspace": dict, "initial_state": list, "final_state": list, "pushes": list, "trace": list}
    for key, kind in types.items():
        assert isinstance(plan[key], kind), key
    assert plan["problem"] == "sorting-24" and plan["seed"] == 2
    assert plan["algorithm"] == "ils" and plan["engine"] == "quasistatic"
    assert plan["iterations"] == 40
    assert plan["units"]["angle"] == "rad" and plan["units"]["meters_per_unit"] == pytest.approx(0.00635)
    assert set(plan["pusher"]) >= {"shape", "length", "thickness"}
    assert len(plan["initial_state"]) == len(plan["final_state"]) == n
    assert all(len(p) == 3 for p in plan["initial_state"] + plan["final_state"])
    assert plan["pushes"], "40 policy steps should execute some pushes"
    for push in plan["pushes"]:
        assert len(push["start"]) == 3
        assert math.hypot(*push["direction"]) == pytest.approx(1.0, abs=1e-9)
        assert 0.0 <= push["distance"] <= push["max_distance"] + 1e-9
        assert isinstance(push["greedy"], bool)
        assert 0 <= push["block"] < n
        assert isinstance(push["cost"], float)
        assert len(push["state"]) == n
    assert plan["pushes"][-1]["state"] == plan["final_state"]
    assert plan["pushes"][-1]["cost"] == pytest.approx(plan["cost"], abs=1e-5)
    assert all(len(row) == 4 for row in plan["trace"])
    # read back, and the task can be rebuilt from the file
    task = task_from_plan(read_plan(out))
    assert task.problem.name == "sorting-24"


def test_states_are_optional(tmp_path, capsys):
    out = tmp_path / "plan.json"
    main(["plan", "sorting-24", "--max-iterations", "10", "--out", str(out), "--quiet"])
    assert all("state" not in p for p in read_plan(out)["pushes"])


def test_determinism(tmp_path, capsys):
    plans = []
    for k in range(2):
        out = tmp_path / f"plan{k}.json"
        main(["plan", "sorting-24", "--seed", "5", "--max-iterations", "60", "--time-limit", "120",
              "--out", str(out), "--quiet"])
        plans.append(json.loads(out.read_text()))
    assert plans[0]["pushes"] == plans[1]["pushes"]
    assert plans[0]["initial_state"] == plans[1]["initial_state"]
    assert plans[0]["final_state"] == plans[1]["final_state"]
    other = tmp_path / "other.json"
    main(["plan", "sorting-24", "--seed", "6", "--max-iterations", "60", "--out", str(other), "--quiet"])
    assert json.loads(other.read_text())["initial_state"] != plans[0]["initial_state"]


def test_read_plan_errors_name_file_and_field(tmp_path):
    out = tmp_path / "plan.json"
    main(["plan", "sorting-24", "--max-iterations", "20", "--out", str(out), "--quiet"])
    good = json.loads(out.read_text())
    assert good["pushes"]

    def broken(change, name):
        data = json.loads(json.dumps(good))
        change(data)
        path = tmp_path / name
        path.write_text(json.dumps(data))
        with pytest.raises(InputError) as exc:
            read_plan(path)
        return str(exc.value)

    msg = broken(lambda d: d["pushes"][0].update(direction=[1.0, 1.0]), "a.json")
    assert "a.json" in msg and "pushes[0].direction" in msg
    msg = broken(lambda d: d["pushes"][0].update(distance=-1.0), "b.json")
    assert "pushes[0].distance" in msg
    msg = broken(lambda d: d["final_state"].pop(), "c.json")
    assert "final_state" in msg
    msg = broken(lambda d: d.pop("seed"), "d.json")
    assert "seed" in msg
    (tmp_path / "e.json").write_text("{not json")
    with pytest.raises(InputError, match="e.json.*invalid JSON"):
        read_plan(tmp_path / "e.json")
    with pytest.raises(InputError, match="no such plan file"):
        read_plan(tmp_path / "missing.json")


def test_write_json_atomic_keeps_old_file_on_failure(tmp_path):
    path = tmp_path / "x.json"
    write_json_atomic({"a": 1}, path)
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0600
    with pytest.raises(ValueError):
        write_json_atomic({"a": float("nan")}, path)
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


# --------------------------------------------------------------------------- render
def test_render_writes_png(tiny, tmp_path, capsys):
    png = tmp_path / "out.png"
    assert main(["plan", str(tiny), "--seed", "1", "--render", str(png), "--quiet"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_render_task_direct(tmp_path):
    from rearrange_drake.core.render import render_task

    task = load_problem("separate-25").make_task(0)
    png = render_task(task, task.initial_state, task.initial_state, tmp_path / "sep.png", title="t")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_draws_a_problem_with_blocks_without_goals(tmp_path):
    from rearrange_drake.core.render import render_task

    task = load_problem(str(REPO / "problems" / "suite" / "reposition-5-of-40.yaml")).make_task(0)
    png = render_task(task, task.initial_state, task.initial_state, tmp_path / "repo.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- problems and word
def test_problems_lists_library(capsys):
    assert main(["problems"]) == 0
    out = capsys.readouterr().out
    names = library_names()
    assert names
    listed = {line.split()[0] for line in out.splitlines()[1:] if line.strip()}
    assert listed == set(names)


def test_problems_json(capsys):
    assert main(["problems", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} == set(library_names())


def test_word_writes_loadable_problem(tmp_path, capsys):
    out = tmp_path / "ic.yaml"
    assert main(["word", "Ic", "--out", str(out), "--colors", "red,blue", "--workspace", "420x310"]) == 0
    stdout = capsys.readouterr().out
    problem = load_problem(str(out))
    assert f"{problem.num_blocks} blocks" in stdout
    assert "packing factor" in stdout
    assert [b.color for b in problem.blocks][0] == "#d62728"
    assert problem.units.length == "mm"
    assert (problem.workspace.width, problem.workspace.height) == (420.0, 310.0)


def test_word_workspace_units(tmp_path, capsys):
    out = tmp_path / "ic.yaml"
    assert main(["word", "Ic", "--out", str(out), "--workspace", "0.42x0.31", "--units", "m"]) == 0
    problem = load_problem(str(out))
    assert problem.workspace.width == pytest.approx(420.0)


def test_help_exits_0(capsys):
    assert main(["plan", "--help"]) == 0
    assert "--max-iterations" in capsys.readouterr().out


def test_box2d_engine_option(tmp_path, capsys):
    pytest.importorskip("Box2D")
    out = tmp_path / "plan.json"
    assert main(["plan", "sorting-24", "--engine", "box2d", "--max-iterations", "3", "--out", str(out),
                 "--quiet"]) == 1
    assert read_plan(out)["engine"] == "box2d"


def test_reorder_turn_cost_reorders_the_plan_file_and_keeps_its_pushes(tmp_path, capsys):
    """``--reorder-turn-cost`` writes the same pushes (same starts, directions, distances) in
    another order, to the same final state, and says how many it moved; without it the file
    says ``reordered_pushes: null``."""
    plans = {}
    for label, extra in (("plain", []), ("reordered", ["--reorder-turn-cost", "0.35"])):
        out = tmp_path / f"{label}.json"
        assert main(["plan", "sorting-32", "--seed", "0", "--max-iterations", "3000", "--time-limit", "300",
                     "--out", str(out), *extra]) in (0, 1)
        plans[label] = json.loads(out.read_text())
    err = capsys.readouterr().err
    plain, reordered = plans["plain"], plans["reordered"]
    assert plain["reordered_pushes"] is None
    moved = reordered["reordered_pushes"]
    assert isinstance(moved, int) and moved > 0
    assert f"reordered {moved} pushes" in err

    def key(p):
        return tuple(p["start"]), tuple(p["direction"]), p["distance"]

    assert sorted(map(key, plain["pushes"])) == sorted(map(key, reordered["pushes"]))
    assert [key(p) for p in plain["pushes"]] != [key(p) for p in reordered["pushes"]]
    assert reordered["final_state"] == plain["final_state"]
    assert reordered["objects_at_goal"] == plain["objects_at_goal"]
