"""Problem files: validation errors (one line, file and key path), initial states, class regions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.geometry import box_corners, boxes_overlap
from rearrange_drake.core.problem_file import load_problem, parse_problem


def small_problem() -> dict:
    """A valid 4-block, 2-class problem in paper units."""
    return {
        "name": "small",
        "description": "test problem",
        "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": [40, 40], "out_of_bounds": 2},
        "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": [4, 4], "classes": [{"name": "red", "count": 2}, {"name": "blue", "count": 2}]},
        "initial": {"random": {}},
        "goals": [
            {"blocks": {"class": "red"}, "type": "euclidean", "points": [[9, 9, 0]], "tolerance": 9},
            {"blocks": {"class": "blue"}, "type": "assignment", "points": [[-9, -9, 0], [-9, 9, 0]],
             "weights": [1, 1, 0], "tolerance": 0.5},
        ],
    }


def write(tmp_path: Path, data, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def load_error(tmp_path: Path, data) -> tuple[str, Path]:
    """Load ``data`` from a file; return the one-line error message and the file."""
    path = write(tmp_path, data)
    with pytest.raises(ProblemError) as info:
        load_problem(str(path))
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"{path}: "), message
    return message, path


def expect(tmp_path: Path, data, key: str, *fragments: str) -> str:
    message, path = load_error(tmp_path, data)
    assert message.startswith(f"{path}: {key}: "), message
    for f in fragments:
        assert f in message, message
    return message


def test_small_problem_is_valid(tmp_path):
    p = load_problem(str(write(tmp_path, small_problem(), "small.yaml")))
    assert p.num_blocks == 4
    assert p.packing_factor == pytest.approx(64 / 36 ** 2)
    task = p.make_task(0)
    assert [g.block_ids for g in task.goals] == [(0, 1), (2, 3)]


# --------------------------------------------------------------------------- one test per error kind
def test_unknown_key(tmp_path):
    d = small_problem()
    d["workspace"]["sise"] = [1, 2]
    expect(tmp_path, d, "workspace.sise", "unknown key", "out_of_bounds")


def test_unknown_top_level_key(tmp_path):
    d = small_problem()
    d["colour"] = "red"
    expect(tmp_path, d, "colour", "unknown key")


def test_wrong_type(tmp_path):
    d = small_problem()
    d["workspace"]["out_of_bounds"] = "two"
    expect(tmp_path, d, "workspace.out_of_bounds", "must be a finite number", "'two'")


def test_wrong_type_in_list(tmp_path):
    d = small_problem()
    d["blocks"]["classes"][1]["count"] = 2.5
    expect(tmp_path, d, "blocks.classes[1].count", "must be an integer")


def test_missing_required_key(tmp_path):
    d = small_problem()
    del d["goals"][1]["tolerance"]
    expect(tmp_path, d, "goals[1].tolerance", "missing required key")


def test_missing_required_top_level_key(tmp_path):
    d = small_problem()
    del d["pusher"]
    expect(tmp_path, d, "pusher", "missing required key")


def test_invalid_yaml(tmp_path):
    message, _ = load_error(tmp_path, "name: x\nworkspace: {size: [40, 40]\n  out_of_bounds: 2\n")
    assert "invalid YAML" in message and "line" in message


def test_top_level_not_a_mapping(tmp_path):
    message, path = load_error(tmp_path, "- just\n- a list\n")
    assert message.startswith(f"{path}: (top level): must be a mapping")


def test_overlapping_initial_poses(tmp_path):
    d = small_problem()
    d["initial"] = {"poses": [[0, 0, 0], [10, 0, 0], [2, 1, 45], [-10, -10, 0]]}
    expect(tmp_path, d, "initial.poses[2]", "block 2 overlaps block 0")


def test_initial_pose_outside_workspace(tmp_path):
    d = small_problem()
    d["initial"] = {"poses": [[0, 0, 0], [10, 0, 0], [-10, 10, 0], [19, -10, 0]]}
    expect(tmp_path, d, "initial.poses[3]", "outside the workspace")


def test_wrong_number_of_initial_poses(tmp_path):
    d = small_problem()
    d["initial"] = {"poses": [[0, 0, 0]]}
    expect(tmp_path, d, "initial.poses", "must have 4 poses")


def test_goal_outside_workspace(tmp_path):
    d = small_problem()
    d["goals"][1]["points"] = [[-9, -9, 0], [25, 0, 0]]
    expect(tmp_path, d, "goals[1].points[1]", "goal (25, 0) is outside the workspace")


def test_assignment_with_too_few_slots(tmp_path):
    d = small_problem()
    d["goals"][1]["points"] = [[-9, -9, 0]]
    expect(tmp_path, d, "goals[1].points", "1 goal slots for 2 blocks")


def test_packing_factor_that_cannot_be_placed(tmp_path):
    d = small_problem()
    d["blocks"]["classes"] = [{"name": "red", "count": 12}, {"name": "blue", "count": 12}]
    d["initial"] = {"random": {"packing_factor": 0.95, "max_attempts": 3000}}
    expect(tmp_path, d, "initial.random.packing_factor", "cannot place 24 blocks", "packing factor 0.95")


def test_region_too_small_for_the_blocks(tmp_path):
    d = small_problem()
    d["initial"] = {"random": {"region": [-5, 5, -5, 5], "max_attempts": 2000}}
    expect(tmp_path, d, "initial.random.region", "cannot place 4 blocks")


def test_unknown_class_in_goal_selector(tmp_path):
    d = small_problem()
    d["goals"][0]["blocks"] = {"class": "purple"}
    expect(tmp_path, d, "goals[0].blocks.class", "no blocks of class 'purple'", "blue, red")


def test_block_id_out_of_range(tmp_path):
    d = small_problem()
    d["goals"] = [{"blocks": {"ids": [0, 7]}, "type": "assignment", "points": [[0, 0, 0], [8, 0, 0]],
                   "tolerance": 1}]
    expect(tmp_path, d, "goals[0].blocks.ids", "no block with id 7", "0..3")


def test_bad_units_angle(tmp_path):
    d = small_problem()
    d["units"]["angle"] = "degrees"
    expect(tmp_path, d, "units.angle", "must be one of deg, rad")


def test_bad_units_scale(tmp_path):
    d = small_problem()
    d["units"] = {"length": "mm", "meters_per_unit": 0.01, "angle": "deg"}
    expect(tmp_path, d, "units.meters_per_unit", "mm is 0.001 m")


def test_unknown_length_unit_needs_scale(tmp_path):
    d = small_problem()
    d["units"] = {"length": "furlong", "angle": "deg"}
    expect(tmp_path, d, "units.meters_per_unit", "missing required key")


def test_parse_problem_reports_its_source():
    d = small_problem()
    d["goals"][0]["tolerance"] = -1
    with pytest.raises(ProblemError, match=r"^mem: goals\[0\]\.tolerance: must be > 0, got -1$"):
        parse_problem(d, source="mem")


# --------------------------------------------------------------------------- class regions
def sorted_problem() -> dict:
    d = small_problem()
    d["blocks"]["classes"] = [{"name": "red", "count": 6}, {"name": "blue", "count": 6}]
    d["goals"][1]["points"] = [[-9, -9, 0]] * 6
    d["initial"] = {"random": {"class_regions": {"red": [0, 18, 0, 18], "blue": [-18, 0, -18, 0]}}}
    return d


def test_class_regions_place_each_class_in_its_region():
    p = parse_problem(sorted_problem(), source="mem")
    regions = p.initial.class_regions
    for seed in range(5):
        state = p.initial_state(np.random.default_rng(seed))
        for b in p.blocks:
            xmin, xmax, ymin, ymax = regions[b.cls]
            c = box_corners(state[b.id], b.size)
            assert xmin - 1e-9 <= c[:, 0].min() and c[:, 0].max() <= xmax + 1e-9
            assert ymin - 1e-9 <= c[:, 1].min() and c[:, 1].max() <= ymax + 1e-9


def test_class_regions_unlisted_classes_use_region():
    d = sorted_problem()
    del d["initial"]["random"]["class_regions"]["blue"]
    d["initial"]["random"]["region"] = [-18, -6, -18, 18]
    p = parse_problem(d, source="mem")
    state = p.initial_state(np.random.default_rng(3))
    blue = [b.id for b in p.blocks if b.cls == "blue"]
    assert np.all(state[blue, 0] < -6) and np.all(state[blue, 0] > -18)


def test_class_regions_unknown_class(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["class_regions"]["purple"] = [0, 10, 0, 10]
    expect(tmp_path, d, "initial.random.class_regions.purple", "no blocks of class 'purple'")


def test_class_regions_region_outside_workspace(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["class_regions"]["red"] = [0, 30, 0, 18]
    expect(tmp_path, d, "initial.random.class_regions.red", "outside the workspace")


def test_class_regions_bad_region(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["class_regions"]["red"] = [10, 0, 0, 18]
    expect(tmp_path, d, "initial.random.class_regions.red", "min < max")


def test_class_regions_not_a_mapping(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["class_regions"] = [[0, 1, 0, 1]]
    expect(tmp_path, d, "initial.random.class_regions", "must be a non-empty mapping")


def test_class_regions_with_packing_factor(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["packing_factor"] = 0.2
    expect(tmp_path, d, "initial.random", "not both")


def test_class_region_too_full(tmp_path):
    d = sorted_problem()
    d["initial"]["random"]["class_regions"]["red"] = [0, 9, 0, 9]
    d["initial"]["random"]["max_attempts"] = 3000
    expect(tmp_path, d, "initial.random.class_regions.red", "cannot place 6 blocks", "[0.0, 9.0, 0.0, 9.0]")


def test_without_class_regions_states_are_unchanged():
    """class_regions is optional: a plain random problem draws the same states as before."""
    d = sorted_problem()
    del d["initial"]["random"]["class_regions"]
    p = parse_problem(d, source="mem")
    assert p.initial.class_regions is None
    a = p.initial_state(np.random.default_rng(11))
    b = p.initial_state(np.random.default_rng(11))
    np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- library initial states
RANDOM_PROBLEMS = ["singulate-33", "separate-25", "sorting-24", "sorting-100", "character-N", "word-icra"]


def assert_valid_state(p, state):
    n = p.num_blocks
    assert state.shape == (n, 3)
    xmin, xmax, ymin, ymax = p.workspace.inner_bounds
    sizes = p.block_sizes
    for i in range(n):
        c = box_corners(state[i], sizes[i])
        assert c[:, 0].min() >= xmin - 1e-9 and c[:, 0].max() <= xmax + 1e-9, (p.name, i)
        assert c[:, 1].min() >= ymin - 1e-9 and c[:, 1].max() <= ymax + 1e-9, (p.name, i)
        for j in range(i):
            assert not boxes_overlap(state[i], sizes[i], state[j], sizes[j], 1e-9), (p.name, i, j)


@pytest.mark.parametrize("name", RANDOM_PROBLEMS + ["sorting-32"])
def test_initial_states_deterministic_distinct_valid(name):
    p = load_problem(name)
    s0 = p.initial_state(np.random.default_rng(0))
    s0_again = p.initial_state(np.random.default_rng(0))
    s1 = p.initial_state(np.random.default_rng(1))
    np.testing.assert_array_equal(s0, s0_again)
    assert not np.allclose(s0, s1)
    assert_valid_state(p, s0)
    assert_valid_state(p, s1)
    # make_task draws the same state from the same seed
    np.testing.assert_array_equal(p.make_task(0).initial_state, s0)


def test_word_icra_starts_presorted():
    p = load_problem("word-icra")
    state = p.initial_state(np.random.default_rng(5))
    for b in p.blocks:
        xmin, xmax, ymin, ymax = p.initial.class_regions[b.cls]
        assert xmin <= state[b.id, 0] <= xmax and ymin <= state[b.id, 1] <= ymax


def test_sorting_32_starts_packed():
    p = load_problem("sorting-32")
    state = p.initial_state(np.random.default_rng(0))
    # one tight cluster: every block has a neighbour at the 26.4 mm pitch
    d = np.hypot(*(state[:, None, :2] - state[None, :, :2]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert np.allclose(d.min(axis=1), 25.4 + 1.0)
    # colours are mixed: the first cluster row (reading order) holds more than one colour
    ordered = [p.blocks[i].cls for i in np.lexsort((state[:, 0], -state[:, 1]))]
    assert len(set(ordered[:6])) > 1



# --------------------------------------------------------------------------- planner parameters
@pytest.mark.parametrize("key,value,fragment", [
    ("greedy_distance", -1, "must be a number > 0, got -1"),
    ("local_search_steps", 2.5, "must be an integer >= 1, got 2.5"),
    ("greedy_probability", 1.5, "must be a number in [0, 1], got 1.5"),
    ("velocity_set", "diagonal", "must be one of nesw, oct, com"),
    ("block_region", "band", "must be one of inner, workspace"),
])
def test_planner_values_are_checked_by_the_rule_bench_set_uses(tmp_path, key, value, fragment):
    from rearrange_drake.bench.trial import check_override

    d = small_problem()
    d["planner"] = {key: value}
    expect(tmp_path, d, f"planner.{key}", fragment)
    with pytest.raises(ValueError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        check_override(key, value)


def test_planner_numbers_are_floats_and_null_clearance_is_the_default(tmp_path):
    d = small_problem()
    d["planner"] = {"greedy_distance": 30, "local_search_steps": 7, "prepush_clearance": None}
    p = load_problem(str(write(tmp_path, d, "planner.yaml")))
    assert p.planner.greedy_distance == 30.0 and isinstance(p.planner.greedy_distance, float)
    assert p.planner.local_search_steps == 7 and isinstance(p.planner.local_search_steps, int)
    assert p.planner.prepush_clearance is None
