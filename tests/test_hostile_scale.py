"""Hostile sizes and identities: validity from the file (not from a seed), placement and
overlap checks that scale to many blocks, and plans refused for a different problem."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import yaml

from rearrange_drake.cli import main
from rearrange_drake.core.errors import InputError, ProblemError
from rearrange_drake.core.geometry import boxes_overlap, max_overlap, penetration_depth
from rearrange_drake.core.problem_file import load_problem, parse_problem


def singulate(n: int, workspace: float, initial: dict, size: float = 4.0) -> dict:
    """A Singulate-style problem: n identical blocks, the one nearest the centre to (0, 0),
    the rest to the quadrant centres (paper units)."""
    return {
        "name": f"hostile-{n}",
        "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": [workspace, workspace], "out_of_bounds": 2},
        "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": [size, size], "classes": [{"name": "grey", "count": n}]},
        "initial": initial,
        "goals": [{"blocks": {"nearest_to": [0, 0]}, "type": "euclidean", "points": [[0, 0, 0]],
                   "weights": [1, 1, 0], "tolerance": 0.5},
                  {"blocks": "rest", "type": "assignment", "points": [[9, 9, 0], [-9, 9, 0], [-9, -9, 0], [9, -9, 0]],
                   "capacity": "unlimited", "weights": [1, 1, 0], "tolerance": 9}],
    }


def write(tmp_path, data, name="p.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def grid_poses(n: int, pitch: float) -> np.ndarray:
    """n poses on a square grid of ``pitch``, centred, angles 0..60 deg (radians)."""
    k = math.ceil(math.sqrt(n))
    xs, ys = np.meshgrid(np.arange(k) * pitch, np.arange(k) * pitch)
    pts = np.c_[xs.ravel(), ys.ravel()][:n]
    pts -= pts.mean(axis=0)
    return np.c_[pts, np.radians(10.0 * (np.arange(n) % 7))]


# --------------------------------------------------------------------------- item 4: seeds
def test_packing_045_loads_and_every_seed_places(tmp_path):
    """40 blocks at the largest reliable packing: seeds 0-29 all place (3 of them used to fail)."""
    path = write(tmp_path, singulate(40, 44, {"random": {"packing_factor": 0.45}}))
    p = load_problem(str(path))
    side = math.sqrt(40 * 16 / 0.45)
    for seed in range(30):
        state = p.make_task(seed).initial_state
        assert np.all(np.abs(state[:, :2]) <= side / 2), seed
        assert max_overlap(state, p.block_sizes) == 0.0, seed


def test_seed_that_cannot_be_placed_is_a_placement_error(tmp_path):
    from rearrange_drake.core.initial_states import PlacementError

    d = singulate(40, 44, {"random": {"packing_factor": 0.45, "max_attempts": 50}})
    p = load_problem(str(write(tmp_path, d)))  # valid: the budget is not the file's feasibility
    with pytest.raises(PlacementError) as info:
        p.make_task(0)
    msg = str(info.value)
    assert isinstance(info.value, ProblemError) and "\n" not in msg
    assert "with this seed in 50 + 50 attempts (initial.random.max_attempts: " in msg


@pytest.mark.parametrize("initial, key, fragment", [
    ({"random": {"packing_factor": 0.7}}, "initial.random.packing_factor", "at most 0.45"),
    ({"random": {"packing_factor": 1.0}}, "initial.random.packing_factor", "(packing factor 1.00)"),
    ({"random": {"region": [-6, 6, -6, 6]}}, "initial.random.region", "packing factor 1.11"),
    ({"random": {"region": [-1, 1, -10, 10]}}, "initial.random.region", "block 0 (4 x 4) does not fit"),
    ({"random": {"region": [-2, 2, -20, 20]}}, "initial.random.region", "block 0 (4 x 4) fits in region "
                                                                        "[-2.0, 2.0, -20.0, 20.0] at only 0.6%"),
])
def test_infeasible_initial_rejected_at_load(tmp_path, capsys, initial, key, fragment):
    path = write(tmp_path, singulate(10, 40, initial))
    t0 = time.perf_counter()
    assert main(["plan", str(path), "--time-limit", "1", "-q"]) == 2
    assert time.perf_counter() - t0 < 20
    line = error_line(capsys)
    assert f"{path}: {key}: " in line and fragment in line, line
    assert "attempts" not in line, line  # decided from the file, not by trying a seed


def test_class_region_too_full_rejected_at_load(tmp_path):
    d = singulate(10, 40, {"random": {"class_regions": {"grey": [0, 10, 0, 10]}}})
    with pytest.raises(ProblemError, match=r"initial\.random\.class_regions\.grey: .*at most 0\.45") as info:
        load_problem(str(write(tmp_path, d)))
    assert "attempts" not in str(info.value)


def test_20000_blocks_at_low_packing_place_in_seconds(tmp_path):
    p = load_problem(str(write(tmp_path, singulate(20000, 2600, {"random": {"packing_factor": 0.05}}))))
    t0 = time.perf_counter()
    state = p.initial_state(np.random.default_rng(0))
    assert time.perf_counter() - t0 < 30
    from rearrange_drake.core.geometry import first_overlap

    assert first_overlap(state, p.block_sizes, 0.0) is None
    side = math.sqrt(20000 * 16 / 0.05)
    assert np.all(np.abs(state[:, :2]) <= side / 2 + 1e-9)


# --------------------------------------------------------------------------- item 5: many poses
def test_100000_explicit_poses_checked_in_seconds():
    n = 100_000
    poses = grid_poses(n, 6.0)
    ws = math.ceil(math.sqrt(n)) * 6.0 + 10
    d = singulate(n, ws, {"poses": [[x, y, math.degrees(t)] for x, y, t in poses.tolist()]})
    t0 = time.perf_counter()
    p = parse_problem(d, source="big.yaml")
    assert time.perf_counter() - t0 < 30
    assert max_overlap(p.initial.poses, p.block_sizes) == 0.0
    d["initial"]["poses"][70001] = list(d["initial"]["poses"][70000])
    d["initial"]["poses"][70001][0] += 1.0
    t0 = time.perf_counter()
    with pytest.raises(ProblemError, match=r"^big\.yaml: initial\.poses\[70001\]: block 70001 overlaps block 70000$"):
        parse_problem(d, source="big.yaml")
    assert time.perf_counter() - t0 < 30


def test_overlap_checks_match_pairwise_tests():
    """The grid broadphase finds the same pairs and depths as the pairwise tests."""
    from rearrange_drake.core.geometry import first_overlap

    rng = np.random.default_rng(7)
    for trial in range(60):
        n = int(rng.integers(2, 30))
        state = np.c_[rng.uniform(-12, 12, (n, 2)), rng.uniform(-3, 3, n)]
        sizes = rng.uniform(0.5, 6, (n, 2))
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)
                 if boxes_overlap(state[i], sizes[i], state[j], sizes[j], 0.1)]
        assert first_overlap(state, sizes, 0.1) == (pairs[0] if pairs else None), trial
        worst = max([penetration_depth(state[i], sizes[i], state[j], sizes[j]) for i in range(n)
                     for j in range(i + 1, n) if boxes_overlap(state[i], sizes[i], state[j], sizes[j])] or [0.0])
        assert max_overlap(state, sizes) == pytest.approx(worst, abs=1e-12), trial


def test_block_count_over_the_limit_rejected_fast(tmp_path):
    from rearrange_drake.core.initial_states import MAX_BLOCKS

    d = singulate(MAX_BLOCKS + 1, 6000, {"random": {"packing_factor": 0.05}})
    t0 = time.perf_counter()
    with pytest.raises(ProblemError, match=rf": blocks\.classes\[0\]\.count: {MAX_BLOCKS + 1} blocks in all; "
                                           rf"a problem may have at most {MAX_BLOCKS}$"):
        load_problem(str(write(tmp_path, d)))
    assert time.perf_counter() - t0 < 20


# --------------------------------------------------------------------------- item 8: plan identity
def tiny(red_goal, blue_goal) -> dict:
    return {
        "name": "tiny-pair",
        "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": [40, 40], "out_of_bounds": 2},
        "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": [4, 4], "list": [{"class": "red"}, {"class": "blue"}]},
        "initial": {"poses": [[-6, 0, 0], [6, 0, 0]]},
        "goals": [{"blocks": {"class": "red"}, "type": "euclidean", "points": [red_goal], "tolerance": 1},
                  {"blocks": {"class": "blue"}, "type": "euclidean", "points": [blue_goal], "tolerance": 1}],
    }


@pytest.fixture(scope="module")
def tiny_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    problem = write(folder, tiny([-10, 10, 0], [10, 10, 0]), "tiny.yaml")
    swapped = write(folder, tiny([10, 10, 0], [-10, 10, 0]), "swapped.yaml")
    plan = folder / "plan.json"
    assert main(["plan", str(problem), "--max-iterations", "2", "--seed", "0", "--out", str(plan), "-q"]) in (0, 1)
    return problem, swapped, plan


def test_plan_records_problem_fingerprint(tiny_plan):
    from rearrange_drake.core.plan_io import problem_fingerprint, read_plan, task_from_plan

    problem, swapped, plan = tiny_plan
    data = read_plan(plan)
    assert data["problem_fingerprint"] == problem_fingerprint(load_problem(str(problem)))
    assert problem_fingerprint(load_problem(str(swapped))) != data["problem_fingerprint"]
    assert task_from_plan(data, str(problem)).problem.name == "tiny-pair"
    with pytest.raises(InputError, match=r"^plan\.json: problem_fingerprint: the problem 'tiny-pair' .*differs"):
        task_from_plan(data, str(swapped), source="plan.json")


def test_plan_without_fingerprint_checked_by_name(tiny_plan, tmp_path):
    from rearrange_drake.core.plan_io import check_plan_problem, read_plan

    problem, swapped, plan = tiny_plan
    data = json.loads(plan.read_text())
    del data["problem_fingerprint"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    check_plan_problem(read_plan(old), load_problem(str(swapped)), str(old))  # older plan files still run
    data["problem_fingerprint"] = "not-a-hash"
    old.write_text(json.dumps(data))
    with pytest.raises(InputError, match="problem_fingerprint: must be 64 lowercase hex digits"):
        read_plan(old)


def test_sim_refuses_plan_for_same_name_different_problem(tiny_plan, capsys):
    problem, swapped, plan = tiny_plan
    capsys.readouterr()
    assert main(["sim", str(swapped), "--plan", str(plan), "-q"]) == 2
    line = error_line(capsys)
    assert str(plan) in line and "problem_fingerprint" in line and "differs" in line, line


JAM = """\
name: jam
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace: {size: [20, 20], out_of_bounds: 2}
pusher: {shape: square, size: 1}
blocks: {size: [4, 4], classes: [{name: red, count: 6}]}
initial: {random: {max_attempts: 256}}
goals: [{blocks: {class: red}, type: euclidean, points: [[0, 0, 0]], weights: [1, 1, 0], tolerance: 8}]
planner: {time_limit_s: 1}
"""


def test_plan_exits_1_for_a_seed_that_cannot_be_placed(tmp_path, capsys):
    # the file is valid (packing 0.38); seed 3 runs out of its small attempt budget
    from rearrange_drake.cli import main

    path = tmp_path / "jam.yaml"
    path.write_text(JAM)
    assert main(["plan", str(path), "--seed", "0", "--quiet", "--max-iterations", "3"]) in (0, 1)
    capsys.readouterr()
    assert main(["plan", str(path), "--seed", "3", "--quiet", "--max-iterations", "3"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot place" in err and "initial.random.max_attempts" in err


def test_class_counts_over_the_block_limit_are_refused_before_building_blocks(tmp_path, capsys):
    from rearrange_drake.cli import main

    path = tmp_path / "billion.yaml"
    path.write_text(JAM.replace("count: 6", "count: 1000000000"))
    assert main(["plan", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "blocks.classes[0].count" in err and "at most 100000" in err
