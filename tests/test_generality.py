"""The generality suite (problems/suite) and what the planner does for problems beyond the paper's."""

from __future__ import annotations

import subprocess
from dataclasses import replace
import sys
from pathlib import Path

import numpy as np
import pytest

from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.planning.actions import PushSampler
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.problem_file import load_problem, parse_problem

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "problems" / "suite"
SUITE_FILES = sorted(SUITE.glob("*.yaml"))


def test_suite_files_are_generated_and_up_to_date():
    proc = subprocess.run([sys.executable, str(SUITE / "generate.py"), "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_suite_covers_the_categories_with_user_time_limits():
    assert len(SUITE_FILES) >= 24
    stems = [p.stem for p in SUITE_FILES]
    for category in ("singulate", "separate", "reposition", "character", "word", "sort"):
        assert sum(s.startswith(category) for s in stems) >= 2, category
    sizes = {}
    for path in SUITE_FILES:
        problem = load_problem(str(path))
        n = len(problem.blocks)
        sizes[path.stem] = n
        limit = problem.planner.time_limit_s
        assert 0 < limit <= (600 if n >= 200 else 120), (path.name, limit)
        # each file runs: the initial state of seed 0 can be drawn
        assert problem.make_task(0).initial_state.shape == (n, 3)
    assert max(sizes.values()) >= 300 and any(100 <= n < 200 for n in sizes.values())
    mixed = load_problem(str(SUITE / "sort-mixed-sizes.yaml"))
    assert len({tuple(b.size) for b in mixed.blocks}) == 3


def _free_block_problem(push_obstacles=None):
    """Block 0 must go from (-10, 0) to (10, 0); free block 1 sits on its way, free block 2 far off."""
    planner = {"time_limit_s": 5}
    if push_obstacles is not None:
        planner["push_obstacles"] = push_obstacles
    return parse_problem({
        "name": "free", "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": [40, 40], "out_of_bounds": 2}, "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": [4, 4], "classes": [{"name": "grey", "count": 3}]},
        "initial": {"poses": [[-10, 0, 0], [0, 1, 0], [-12, 14, 0]]},
        "goals": [{"blocks": {"ids": [0]}, "type": "euclidean", "points": [[10, 0, 0]], "weights": [1, 1, 0],
                   "tolerance": 0.5}],
        "planner": planner,
    })


def test_obstructing_finds_the_free_block_in_the_way_only():
    problem = _free_block_problem()
    task = problem.make_task(0)
    sampler = PushSampler(problem, obstacles="free", free=np.array([False, True, True]))
    state = task.initial_state
    target = state.copy()
    target[0] = [10, 0, 0]
    blocks, away = sampler.obstructing(state, np.array([0]), target, np.array([1, 2]))
    assert blocks.tolist() == [1]
    np.testing.assert_allclose(away, [[0.0, 1.0]])  # it sits above the path: pushed further up
    # moved out of the corridor: nothing is in the way
    state = state.copy()
    state[1] = [0, 9, 0]
    assert sampler.obstructing(state, np.array([0]), target, np.array([1, 2]))[0].tolist() == []


@pytest.mark.parametrize("push_obstacles, expect_free", [(None, True), ("free", True), ("all", True),
                                                         ("none", False)])
def test_random_pushes_move_free_blocks_in_the_way(push_obstacles, expect_free):
    problem = _free_block_problem(push_obstacles)
    planner = Planner(problem.make_task(0))
    state = planner.task.initial_state
    at_goal, target = planner.engine.goals.status(state)
    rng = np.random.default_rng(3)
    picked = {planner.sampler.sample(state, at_goal, target, rng, greedy=False, greedy_distance=20,
                                     random_distance=4).block for _ in range(200)}
    assert 2 not in picked  # the far free block is never pushed
    assert (1 in picked) == expect_free
    assert 0 in picked


def test_clearing_steps_push_the_free_block_in_the_way_out_of_the_path():
    problem = _free_block_problem()
    task = problem.make_task(0)
    planner = Planner(task, params=replace(problem.planner, clear_probability=1.0))
    policy = planner.policy
    state = task.initial_state
    cost = float(planner.engine.goals.cost(state))
    rng = np.random.default_rng(0)
    steps = [policy.step(state, cost, 1.0, rng) for _ in range(20)]
    steps = [s for s in steps if s is not None]
    assert steps, "no clearing push was kept"
    for s in steps:
        assert s.push.block == 1 and not s.push.greedy  # the free block on the path, executed in full
        assert s.push.direction[1] > 0.99  # out of the path: it sits above it, so upwards
        assert s.cost <= cost + 1e-12  # the goal block is not pushed away
    # a problem without free blocks never draws for clearing: the same steps as the paper's policy
    sorting = load_problem("sorting-24").make_task(0)
    plain = Planner(sorting)
    clearing = Planner(sorting, params=replace(sorting.problem.planner, clear_probability=0.5))
    assert clearing.policy.clear_probability == 0.0
    a = plain.plan(seed=1, time_limit_s=60, max_iterations=200)
    b = clearing.plan(seed=1, time_limit_s=60, max_iterations=200)
    assert [p.to_json() for p in a.steps] == [p.to_json() for p in b.steps]


def test_push_obstacles_must_be_a_known_choice():
    with pytest.raises(ProblemError, match=r"planner\.push_obstacles: must be one of none, free, all, got 1"):
        _free_block_problem(1)


def test_all_lets_random_pushes_move_blocks_at_goal_that_are_in_the_way():
    """Block 1 is at its own goal but on block 0's path (e.g. a closed letter around a block of
    another): only push_obstacles: all lets a random push move it."""
    def problem(mode):
        return parse_problem({
            "name": "closed", "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
            "workspace": {"size": [40, 40], "out_of_bounds": 2},
            "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
            "blocks": {"size": [4, 4], "classes": [{"name": "grey", "count": 3}]},
            "initial": {"poses": [[-10, 0, 0], [0, 1, 0], [-12, 14, 0]]},
            "goals": [{"blocks": {"ids": [0, 1, 2]}, "type": "euclidean",
                       "points": [[10, 0, 0], [0, 1, 0], [-12, 14, 0]], "weights": [1, 1, 0], "tolerance": 0.5}],
            "planner": {"time_limit_s": 5, "push_obstacles": mode},
        })

    for mode, expect in (("free", {0}), ("all", {0, 1})):
        planner = Planner(problem(mode).make_task(0))
        state = planner.task.initial_state
        at_goal, target = planner.engine.goals.status(state)
        rng = np.random.default_rng(5)
        picked = {planner.sampler.sample(state, at_goal, target, rng, greedy=False, greedy_distance=20,
                                         random_distance=4).block for _ in range(200)}
        assert picked == expect, mode


def test_letters_are_shapes_and_hold_their_blocks_while_a_foreign_block_is_inside():
    from rearrange_drake.core.planning.shapes import goal_shapes, intrusions

    problem = load_problem(str(SUITE / "word-2026.yaml"))
    task = problem.make_task(0)
    shapes = goal_shapes(task)
    assert len(shapes) == 4  # one per letter (2, 0, 2, 6)
    assert goal_shapes(load_problem("separate-25").make_task(0)) == []  # one goal over every block
    assert goal_shapes(load_problem("sorting-24").make_task(0)) == []  # regions, not shapes
    zero = shapes[1]
    x0, x1, y0, y1 = zero.box
    state = task.initial_state.copy()
    foreign = int(np.flatnonzero(~zero.members)[0])
    state[foreign, :2] = [(x0 + x1) / 2, (y0 + y1) / 2]  # in the 0's hole
    held, intruders = intrusions(state, shapes)
    assert intruders[foreign]
    assert held[zero.members].all()

    planner = Planner(task)
    at_goal, target = planner.engine.goals.status(state)
    rng = np.random.default_rng(0)
    picked = {planner.sampler.sample(state, at_goal, target, rng, greedy=True, greedy_distance=100,
                                     random_distance=25).block for _ in range(100)}
    # the 0's blocks wait (unless they are intruders in another letter's box themselves)
    assert not any(zero.members[i] and not intruders[i] for i in picked)
    assert foreign in picked and all(intruders[i] or not held[i] for i in picked)
    off = Planner(task, params=replace(problem.planner, clear_shapes=False))
    picked = {off.sampler.sample(state, at_goal, target, rng, greedy=True, greedy_distance=100,
                                 random_distance=25).block for _ in range(100)}
    assert any(zero.members[i] and not intruders[i] for i in picked)


def test_word_problems_get_a_time_limit_that_grows_with_the_word():
    from rearrange_drake.core.words import make_word_problem, word_time_limit_s

    assert [word_time_limit_s(n) for n in (32, 64, 65, 150, 276, 1000)] == [120, 120, 240, 360, 600, 600]
    assert make_word_problem("IcRa")["planner"]["time_limit_s"] == 120  # the library's Word-IcRa
    long = make_word_problem("HELLO WORLD 2026", workspace_mm=(2400.0, 900.0))
    n = sum(c["count"] for c in long["blocks"]["classes"])
    assert n > 128 and long["planner"]["time_limit_s"] == word_time_limit_s(n) > 120


def test_a_letters_own_block_in_its_hole_is_an_intruder_with_clear_holes():
    from rearrange_drake.core.planning.shapes import _holes, goal_shapes, intrusions

    problem = load_problem("word-icra")
    task = problem.make_task(0)
    r = goal_shapes(task)[2]  # the R: ten slots on a 3 x 5 grid of 25.4 mm
    assert r.half_cell == pytest.approx(12.7) and len(r.holes) == 5
    assert any(np.allclose(h, [44.45, 12.7]) for h in r.holes)  # its counter
    state = task.initial_state.copy()
    state[~r.members, 0] = -1000.0  # no block of another letter in the R's box
    own = int(np.flatnonzero(r.members)[0])
    state[own, :2] = [44.45 + 5.0, 12.7 - 5.0]  # in the counter, off its centre
    held, intruders = intrusions(state, [r])
    assert not intruders[own] and not held.any()  # the paper-style rule sees no intruder
    held, intruders = intrusions(state, [r], holes=True)
    assert intruders[own] and held[r.members].all()
    state[own, :2] = [44.45 + 13.0, 12.7]  # past the cell's edge: in a slot's cell, not the hole
    assert not intrusions(state, [r], holes=True)[1][own]

    planner = Planner(task, params=replace(problem.planner, clear_holes=True))
    assert planner.sampler.holes
    state = task.initial_state.copy()
    state[own, :2] = [44.45, 12.7]
    at_goal, target = planner.engine.goals.status(state)
    rng = np.random.default_rng(0)
    picked = {planner.sampler.sample(state, at_goal, target, rng, greedy=True, greedy_distance=100,
                                     random_distance=25).block for _ in range(100)}
    _, intruders = intrusions(state, planner.sampler.shapes, holes=True)
    # the R's other blocks wait (unless they are intruders in another letter's box themselves)
    assert own in picked and not any(r.members[i] and not intruders[i] for i in picked)
    # slots off a one-block grid: no holes (the rule does not apply)
    assert _holes(np.array([[0.0, 0.0], [25.4, 0.0], [40.0, 10.0]]), 25.4).shape == (0, 2)
    assert _holes(np.array([[0.0, 0.0], [50.8, 0.0]]), 25.4).tolist() == [[25.4, 0.0]]


def test_word_icra_skips_greedy_pushes_under_a_third_of_its_tolerance():
    from rearrange_drake.core.words import make_word_problem

    assert load_problem("word-icra").planner.greedy_min_gain == 1.0
    assert load_problem("word-icra").planner.greedy_candidates == 4
    # other words keep the paper's step: with the first improving push the threshold lost
    # trials on the suite's words (benchmarks/generality.md)
    assert "greedy_min_gain" not in make_word_problem("IcRa")["planner"]


def _stuck_plan(kick_after_steps, max_iterations=20000, restart_after_steps=0):
    """singulate-2-corners seed 3: ILS reaches 32/33 within a few hundred steps and then stalls
    (the last block sits outside a full region; seen in the suite campaign)."""
    problem = load_problem(str(SUITE / "singulate-2-corners.yaml"))
    task = problem.make_task(3)
    params = replace(problem.planner, kick_after_steps=kick_after_steps, shorten_time_s=0.0,
                     restart_after_steps=restart_after_steps)
    planner = Planner(task, params=params)
    return planner, planner.plan(seed=3, time_limit_s=600, max_iterations=max_iterations)


def test_kicks_get_ils_out_of_a_stall_and_keep_a_plan_that_replays():
    _, plain = _stuck_plan(0)
    planner, kicked = _stuck_plan(3000)
    costs = [c for _, c, _, _ in plain.trace]
    assert not plain.solved and all(b <= a + 1e-9 for a, b in zip(costs, costs[1:]))  # the paper's ILS never goes up
    assert kicked.solved
    kicked_costs = [c for _, c, _, _ in kicked.trace]
    assert any(b > a for a, b in zip(kicked_costs, kicked_costs[1:]))  # a kick was taken, whatever it cost
    # the plan kept (branches cut back included) replays from the initial state to its final state
    assert _replays(planner, kicked)


def test_a_stalled_search_with_kicks_returns_its_best_plan():
    _, out = _stuck_plan(500, max_iterations=4000)
    assert not out.solved
    assert out.cost <= min(c for _, c, _, _ in out.trace) + 1e-9


def test_the_mixed_kicks_dig_sort_2_unevens_buried_block_out():
    # seed 2 stalled at 21/22 in the suite campaign: the last blue block buried two deep in the red
    # cluster; the file now sets the words' mixed kicks (benchmarks/generality.md)
    problem = load_problem(str(SUITE / "sort-2-uneven.yaml"))
    assert (problem.planner.kick_after_steps, problem.planner.kick_move) == (2000, "mixed")
    out = {}
    for kicks in (0, 2000):
        params = replace(problem.planner, kick_after_steps=kicks, shorten_time_s=0.0)
        out[kicks] = Planner(problem.make_task(2), params=params).plan(seed=2, time_limit_s=600, max_iterations=7000)
    assert not out[0].solved and out[0].objects_at_goal == 21
    assert out[2000].solved


def _replays(planner, out):
    from rearrange_drake.core.planning.shorten import resimulate
    replay = resimulate(planner.engine, planner.engine.goals, out.initial_state, out.steps, stop_at_terminal=False)
    return len(replay) == len(out.steps) and np.allclose(replay[-1].state, out.final_state, atol=1e-9)


def test_restarts_leave_a_stalled_start_behind():
    # without kicks or restarts this seed is still at 32/33 after 20,000 steps (the test above)
    planner, out = _stuck_plan(0, restart_after_steps=2000)
    assert out.solved and out.iterations < 20000
    costs = [c for _, c, _, _ in out.trace]
    assert any(b > a for a, b in zip(costs, costs[1:]))  # the trace goes back up where it restarted
    assert _replays(planner, out)  # the plan is the last start's, from the initial state


def test_with_restarts_the_best_start_is_returned():
    planner, out = _stuck_plan(0, max_iterations=2600, restart_after_steps=500)
    assert not out.solved
    starts = [c for _, c, _, _ in out.trace]
    assert out.cost <= min(starts) + 1e-9  # the best of every start's plans
    assert _replays(planner, out)


def test_restart_after_steps_is_checked():
    with pytest.raises(ProblemError, match="restart_after_steps"):
        _free_block_problem_with(restart_after_steps=-1)
    assert load_problem(str(SUITE / "separate-4x4.yaml")).planner.restart_after_steps == 0  # off unless a file sets it


def test_kick_after_steps_is_checked():
    with pytest.raises(ProblemError, match="kick_after_steps"):
        _free_block_problem_with(kick_after_steps=-1)
    assert _free_block_problem_with(kick_after_steps=0).planner.kick_after_steps == 0
    assert load_problem(str(SUITE / "separate-4x4.yaml")).planner.kick_after_steps == 0  # off unless a file sets it


def _free_block_problem_with(**planner):
    data = {"name": "free", "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
            "workspace": {"size": [40, 40], "out_of_bounds": 2}, "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
            "blocks": {"size": [4, 4], "classes": [{"name": "grey", "count": 1}]},
            "initial": {"poses": [[-10, 0, 0]]},
            "goals": [{"blocks": {"ids": [0]}, "type": "euclidean", "points": [[10, 0, 0]], "weights": [1, 1, 0],
                       "tolerance": 0.5}],
            "planner": {"time_limit_s": 5, **planner}}
    return parse_problem(data)


def _three_targets(region_capacity, max_iterations=20000):
    problem = load_problem(str(SUITE / "singulate-3-targets.yaml"))
    task = problem.make_task(6)
    params = replace(problem.planner, region_capacity=region_capacity, shorten_time_s=0.0)
    return Planner(task, params=params).plan(seed=6, time_limit_s=600, max_iterations=max_iterations)


def test_balanced_regions_get_singulate_3_targets_out_of_its_full_corner():
    # seed 6 stalled at 29/30 in the suite campaign: a block outside a corner region that its
    # nearest blocks had filled; the file now sets balanced regions
    assert load_problem(str(SUITE / "singulate-3-targets.yaml")).planner.region_capacity == "balanced"
    assert load_problem(str(SUITE / "singulate-2-corners.yaml")).planner.region_capacity == "unlimited"
    plain = _three_targets("unlimited")
    balanced = _three_targets("balanced")
    assert not plain.solved and plain.objects_at_goal == 29
    assert balanced.solved and balanced.iterations < 20000
