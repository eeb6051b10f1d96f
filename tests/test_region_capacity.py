"""``planner.region_capacity: balanced``: goals whose several points take any number of blocks
are steered by a capped assignment, while TERMINAL stays the problem's own goal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.goals import BalancedGoals, Goals, balanced_task
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.problem_file import load_problem, parse_problem


def _two_regions(poses, **planner):
    """The blocks but the last with goal regions around (-10, 0) and (10, 0) (tolerance 6, any
    number each); the last block has its own point goal."""
    n = len(poses)
    return parse_problem({
        "name": "regions", "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": [40, 40], "out_of_bounds": 2}, "pusher": {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": [4, 4], "classes": [{"name": "grey", "count": n}]},
        "initial": {"poses": poses},
        "goals": [{"blocks": {"ids": [n - 1]}, "type": "euclidean", "points": [[0, 14, 0]], "weights": [1, 1, 0],
                   "tolerance": 0.5},
                  {"blocks": {"ids": list(range(n - 1))}, "type": "assignment", "points": [[-10, 0, 0], [10, 0, 0]],
                   "capacity": "unlimited", "weights": [1, 1, 0], "tolerance": 6}],
        "planner": {"time_limit_s": 20, **planner},
    })


# all four region blocks in the left region; block 4 at its goal
LEFT = [[-12, -2, 0], [-8, -2, 0], [-12, 2.5, 0], [-8, 2.5, 0], [0, 14, 0]]


def test_balanced_task_caps_each_point_at_its_share_and_leaves_other_goals_alone():
    task = _two_regions(LEFT).make_task(0)
    balanced = balanced_task(task)
    point, regions = balanced.goals
    assert point == task.goals[0]  # one point: nothing to balance
    assert not regions.unlimited and len(regions.slots) == 4  # 2 points x ceil(4 / 2)
    np.testing.assert_allclose(regions.slots[:, 0], [-10, -10, 10, 10])
    five = replace(task.goals[1], block_ids=(0, 1, 2, 3, 4))
    assert len(balanced_task(replace(task, goals=(five,))).goals[0].slots) == 6  # ceil(5 / 2) = 3 each


def test_balanced_goals_steer_by_the_capped_assignment_but_count_the_problems_own_goal():
    task = _two_regions(LEFT).make_task(0)
    own, balanced = Goals(task), BalancedGoals(task)
    x = task.initial_state
    assert own.is_terminal(x) and balanced.is_terminal(x)  # every block within 6 of a point
    assert balanced.num_at_goal(x) == own.num_at_goal(x) == 5
    assert balanced.cost(x) > own.cost(x) + 15.0  # two of the four are costed to the right region
    at_goal, target = balanced.status(x)
    assert sorted(target[:4, 0].tolist()) == [-10, -10, 10, 10]
    assert at_goal.sum() == 3  # block 4 and the two left-region blocks the capped assignment keeps


@pytest.mark.parametrize("capacity, side", [("balanced", 1.0), ("unlimited", -1.0)])
def test_a_balanced_search_sends_a_block_nearest_to_a_full_region_to_another(capacity, side):
    # two blocks in the left region (its share of three), block 2 outside both, nearer the
    # left one: the paper's cost pulls it left, the balanced cost right (greedy pushes only)
    poses = [[-12, 0, 0], [-8, 0, 0], [-1, 0, 0], [0, 14, 0]]
    task = _two_regions(poses, region_capacity=capacity, greedy_probability=1.0).make_task(0)
    result = Planner(task, algorithm="egreedy").plan(seed=0, max_iterations=2000, time_limit_s=600)
    assert result.solved and Goals(task).is_terminal(result.final_state)
    assert result.objects_at_goal == 4 and result.cost == pytest.approx(Goals(task).cost(result.final_state))
    assert side * result.final_state[2, 0] > 3.0  # right with balanced, left with the paper's cost


def test_a_state_that_meets_the_own_goal_needs_no_pushes_even_when_unbalanced():
    task = _two_regions(LEFT, region_capacity="balanced").make_task(0)
    result = Planner(task).plan(seed=0, max_iterations=100)
    assert result.solved and result.num_pushes == 0


def test_region_capacity_is_checked():
    with pytest.raises(ProblemError, match="region_capacity"):
        _two_regions(LEFT, region_capacity="half")
    assert _two_regions(LEFT).planner.region_capacity == "unlimited"  # the paper's cost unless a file sets it
    assert load_problem("singulate-33").planner.region_capacity == "unlimited"
