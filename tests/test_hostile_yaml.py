"""Hostile and odd YAML input: a resource budget on every YAML read, duplicate keys and
classes, unreachable goals, and messages that say what the file holds."""

from __future__ import annotations

import glob
import os
import resource
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rearrange_drake.cli import main
from rearrange_drake.core import files
from rearrange_drake.core.errors import InputError, ProblemError
from rearrange_drake.core.files import load_yaml_text, read_yaml
from rearrange_drake.core.problem_file import library_names, load_problem, parse_problem
from rearrange_drake.core.yaml_nodes import YamlNode, excerpt

REPO = Path(__file__).resolve().parents[1]

PROBLEM = """\
name: hostile
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace: {size: [40, 40], out_of_bounds: 2}
pusher: {shape: fence, length: 3, thickness: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: red, count: 2}
initial:
  poses: [[-6, 0, 0], [6, 0, 0]]
goals:
- {blocks: all, type: assignment, points: [[0, 8, 0], [0, -8, 0]], weights: [1, 1, 0], tolerance: 0.5}
"""


def bomb(levels: int, indent: str = "") -> str:
    """A billion-laughs list: 9 ** levels strings (9 ** 9 is 387 million) written in a few lines."""
    lines = [f'{indent}- &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"{indent}- &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "\n".join(lines)


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err[:2000]
    assert lines[0].startswith("rearrange: error: ") and "Traceback" not in err
    return lines[0]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``rearrange ARGS`` in a child limited to 4 GiB of address space (a bomb once needed 11.7 GB)."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "rearrange_drake", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120, preexec_fn=limit)


# --------------------------------------------------------------------------- (1) resource budget
@pytest.mark.parametrize("field", ["name", "workspace.size"])
def test_alias_bomb_in_an_echoed_value_is_refused_at_once(tmp_path, field):
    if field == "name":
        text = "name:\n" + bomb(9) + "\n" + PROBLEM.replace("name: hostile\n", "")
    else:
        text = PROBLEM.replace("workspace: {size: [40, 40], out_of_bounds: 2}",
                               "workspace:\n  out_of_bounds: 2\n  size:\n" + bomb(9, "  "))
    (tmp_path / "bomb.yaml").write_text(text)
    t0 = time.monotonic()
    res = run_cli("plan", "bomb.yaml", "--time-limit", "1", cwd=tmp_path)
    assert time.monotonic() - t0 < 60  # was 91 s and 11.7 GB, then a MemoryError traceback
    assert res.returncode == 2
    line = one_error_line(res.stderr)
    assert "bomb.yaml: invalid YAML: line " in line and "aliases expand to more than" in line
    assert len(res.stderr) < 500


def test_alias_bomb_in_camera_and_scenario_files(tmp_path):
    from rearrange_drake.robot.perception.camera_model import load_camera_file
    from rearrange_drake.robot.scenario import LoadScenario

    cam = tmp_path / "cam.yaml"
    cam.write_text("width:\n" + bomb(9) + "\nheight: 480\n")
    t0 = time.monotonic()
    with pytest.raises(InputError, match=r"cam\.yaml: invalid YAML: line \d+: aliases expand to more than"):
        load_camera_file(cam)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("problem:\n" + bomb(9) + "\n")
    with pytest.raises(InputError, match=r"scenario\.yaml: invalid YAML: line \d+: aliases expand"):
        LoadScenario(filename=str(scenario))
    with pytest.raises(InputError, match=r"<scenario>: invalid YAML: line 2: duplicate key 'problem'"):
        LoadScenario(data="problem: sorting-24\nproblem: sorting-32\n")
    assert time.monotonic() - t0 < 20


def test_echoed_values_are_cut_to_an_excerpt(tmp_path):
    # a 9 ** 6 = 531441-string list is within the node budget, so the parser sees it: the message
    # echoes 60 characters of it, not megabytes
    text = "name:\n" + bomb(6) + "\n" + PROBLEM.replace("name: hostile\n", "")
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(ProblemError, match=r"p\.yaml: name: must be a string, got \[\['lol'") as exc:
        load_problem(str(tmp_path / "p.yaml"))
    assert len(exc.value.message) < 100 and exc.value.message.endswith("...")
    node = YamlNode({"size": ["x" * 10_000, 1]}, "f.yaml", "workspace")
    with pytest.raises(ProblemError) as exc:
        node.vector("size", 2)
    assert len(exc.value.message) < 100
    assert excerpt("short") == "'short'" and len(excerpt(list(range(10 ** 6)))) <= 60


def test_nesting_recursion_and_size_limits(tmp_path, monkeypatch):
    deep = tmp_path / "deep.yaml"
    deep.write_text("x: " + "[" * 5000 + "]" * 5000 + "\n")  # was a RecursionError traceback
    with pytest.raises(InputError, match=r"deep\.yaml: invalid YAML: line 1: nested deeper than 64 levels"):
        read_yaml(deep)
    with pytest.raises(InputError, match=r"line 1: alias \*a is inside the node it names"):
        load_yaml_text("a: &a [1, *a]\n", "r.yaml")
    with pytest.raises(InputError, match=r"t\.yaml: invalid YAML: invalid literal for int"):
        load_yaml_text("x: !!int abc\n", "t.yaml")  # was a ValueError without the file name
    monkeypatch.setattr(files, "MAX_YAML_BYTES", 1000)
    big = tmp_path / "big.yaml"
    big.write_text("x: [" + "1, " * 600 + "1]\n")
    with pytest.raises(InputError, match=r"big\.yaml: invalid YAML: larger than"):
        read_yaml(big)


def test_budget_passes_large_real_files(tmp_path):
    poses = "initial:\n  poses:\n" + "".join(f"  - [{i % 100 * 1.5:.3f}, {i // 100 * 1.5:.3f}, 0.0]\n"
                                              for i in range(10_000))
    assert len(load_yaml_text(poses, "poses.yaml")["initial"]["poses"]) == 10_000
    text = PROBLEM.replace("workspace: {size: [40, 40], out_of_bounds: 2}",
                           "workspace: {size: [200, 200], out_of_bounds: 4}")
    text = text.replace("  - {name: red, count: 2}", "  - {name: red, count: 150}\n  - {name: blue, count: 150}")
    text = text.replace("  poses: [[-6, 0, 0], [6, 0, 0]]", "  packed: {}")
    text = text.replace("{blocks: all, type: assignment, points: [[0, 8, 0], [0, -8, 0]]",
                        "{blocks: all, type: euclidean, points: [[0, 8, 0]]")
    (tmp_path / "p300.yaml").write_text(text)
    assert load_problem(str(tmp_path / "p300.yaml")).num_blocks == 300


# --------------------------------------------------------------------------- (6) unreachable goals
def test_goal_in_the_out_of_bounds_band_is_refused(tmp_path, capsys):
    path = tmp_path / "band.yaml"
    path.write_text(PROBLEM.replace("[0, -8, 0]]", "[19, 0, 0]]"))  # band: |x| > 18
    assert main(["plan", str(path), "--time-limit", "1"]) == 2  # was: planned for the whole limit
    line = one_error_line(capsys.readouterr().err)
    assert "band.yaml: goals[0].points[1]: goal (19, 0) is in the out-of-bounds band" in line
    # just inside the reach of a 4 x 4 block centre (|x| <= 16) is accepted; 17 is not
    parse_problem(yaml.safe_load(PROBLEM.replace("[0, -8, 0]]", "[16, 0, 0]]")), source="ok.yaml")
    with pytest.raises(ProblemError, match=r"goals\[0\]\.points\[1\]: goal \(17, 0\) is out of every block's"):
        parse_problem(yaml.safe_load(PROBLEM.replace("[0, -8, 0]]", "[17, 0, 0]]")), source="x.yaml")
    # blocks allowed into the band may reach it; a zero x weight makes x free
    parse_problem(yaml.safe_load(PROBLEM.replace("[0, -8, 0]]", "[17.5, 0, 0]]")
                                 + "planner: {block_region: workspace}\n"), source="ok.yaml")
    parse_problem(yaml.safe_load(PROBLEM.replace("[0, -8, 0]]", "[19, 0, 0]]")
                                 .replace("weights: [1, 1, 0]", "weights: [0, 1, 0]")), source="ok.yaml")


def test_every_shipped_problem_still_loads():
    names = library_names()
    assert len(names) > 20
    for name in names:
        load_problem(name)
    shipped = sorted(glob.glob(str(REPO / "problems" / "*.yaml")) + glob.glob(str(REPO / "models/problems/*.yaml")))
    assert shipped
    for path in shipped:
        load_problem(path)


# --------------------------------------------------------------------------- (9) silent acceptance
def test_duplicate_keys_are_an_error(tmp_path, capsys):
    path = tmp_path / "dup.yaml"
    path.write_text(PROBLEM.replace("pusher: {shape: fence,", "pusher: {shape: square, shape: fence,"))
    assert main(["plan", str(path)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "dup.yaml: invalid YAML: line 4: duplicate key 'shape' (first at line 4)" in line
    with pytest.raises(InputError, match=r"line 3: duplicate key 'a' \(first at line 1\)"):
        load_yaml_text("a: 1\nb: 2\na: 3\n", "d.yaml")
    assert load_yaml_text("base: &b {x: 1}\nc: {<<: *b, x: 2}\n", "m.yaml")["c"] == {"x": 2}  # merge keys ok


def test_two_classes_with_one_name_are_an_error(tmp_path):
    path = tmp_path / "cls.yaml"
    path.write_text(PROBLEM.replace("  - {name: red, count: 2}", "  - {name: red, count: 1}\n  - {name: red, count: 1}"))
    with pytest.raises(ProblemError, match=r"cls\.yaml: blocks\.classes\[1\]\.name: class 'red' is already "
                                           r"defined at blocks\.classes\[0\]"):
        load_problem(str(path))


# --------------------------------------------------------------------------- (10) misleading messages
def test_exponent_floats_are_numbers(tmp_path):
    path = tmp_path / "exp.yaml"
    path.write_text(PROBLEM.replace("tolerance: 0.5", "tolerance: 5e-1"))
    assert load_problem(str(path)).goal_specs[0].tolerance == 0.5  # YAML 1.1 made '5e-1' a string
    path.write_text(PROBLEM.replace("tolerance: 0.5", "tolerance: -1e-9"))
    with pytest.raises(ProblemError, match=r"goals\[0\]\.tolerance: must be > 0, got -1e-09$"):
        load_problem(str(path))
    assert load_yaml_text("a: [1e-9, 2E5, .5e3, 1.5e9, 1e5x, '1e5']\n", "f.yaml")["a"] == [
        1e-9, 2e5, 500.0, 1.5e9, "1e5x", "1e5"]


def test_word_messages(tmp_path, capsys):
    out = str(tmp_path / "w.yaml")
    assert main(["word", "IcRa", "--out", out, "--block-size", "0.0001"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "0.0001 mm" in line and "[0.0, 0.0]" not in line  # was "blocks.size: must be positive, got [0.0, 0.0]"
    assert main(["word", "IcRa", "--out", out, "--workspace", "100x100"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "does not fit" in line and "--workspace" in line


def test_box2d_plan_prints_no_kernel_message(capsys):
    pytest.importorskip("Box2D")
    main(["plan", "sorting-24", "--engine", "box2d", "--max-iterations", "1"])
    err = capsys.readouterr().err
    assert "kernels" not in err and "box2d engine set up in" in err


def test_report_help_has_no_doubled_percent(capsys):
    assert main(["report", "--help"]) == 0
    out = capsys.readouterr().out
    assert "95% Wilson" in out and "%%" not in out


# --------------------------------------------------------------------------- (11) file modes
def test_word_file_gets_the_plan_file_mode(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    assert main(["word", "IcRa", "--out", str(out)]) == 0
    plan = files.write_json_atomic({"a": 1}, tmp_path / "plan.json")  # the plan writer
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == stat.S_IMODE(plan.stat().st_mode) == 0o666 & ~mask
