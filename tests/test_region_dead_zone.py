"""``planner.region_dead_zone``: inside a fraction of its tolerance a block of a region (an
unlimited goal of several blocks) adds nothing to the search's cost; what is at goal, and the
cost a plan reports, stay the problem's own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_problem
from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.goals import Goals, SearchGoals, goal_arrays
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.problem_file import load_problem


def _region(poses, **planner):
    """Blocks 0..n-2 in one region around (-10, 0) (tolerance 6, any number), block n-1 alone
    to the point (0, 14) (tolerance 0.5)."""
    n = len(poses)
    return make_problem(
        [{"name": "grey", "count": n}],
        [{"blocks": {"ids": [n - 1]}, "type": "euclidean", "points": [[0, 14, 0]], "weights": [1, 1, 0],
          "tolerance": 0.5},
         {"blocks": {"ids": list(range(n - 1))}, "type": "euclidean", "points": [[-10, 0, 0]],
          "weights": [1, 1, 0], "tolerance": 6}],
        initial={"poses": poses}, planner={"time_limit_s": 20, **planner})


# block 0 2.5 from the region's point, block 1 4.5, block 2 9 (outside); block 3 1 from its point
POSES = [[-12.5, 0, 0], [-10, 4.5, 0], [-1, 0, 0], [0, 15, 0]]


def test_a_region_block_costs_only_its_distance_beyond_the_dead_zone():
    task = _region(POSES).make_task(0)
    own, zoned = Goals(task), Goals(task, region_dead_zone=0.5)  # 3 of the tolerance 6
    x = task.initial_state
    assert own.cost(x) == pytest.approx(2.5 + 4.5 + 9.0 + 1.0)
    assert zoned.cost(x) == pytest.approx(0.0 + 1.5 + 6.0 + 1.0)  # the one-block goal has no zone
    assert zoned.num_at_goal(x) == own.num_at_goal(x) == 2
    closer = x.copy()
    closer[0, 0] = -11.0  # block 0 from 2.5 to 1 from its point: a gain only for the paper's cost
    assert zoned.cost(closer) == zoned.cost(x) and own.cost(closer) < own.cost(x)
    ga = goal_arrays(task, region_dead_zone=0.5)
    assert ga.dead_zone.tolist() == [0.0, 3.0]
    np.testing.assert_allclose(zoned.cost(np.stack([x, closer])), [zoned.cost(x), zoned.cost(closer)])


def test_assignment_goals_have_no_dead_zone():
    task = load_problem("word-icra").make_task(0)
    assert not goal_arrays(task, region_dead_zone=0.9).dead_zone.any()
    x = task.initial_state
    assert Goals(task, region_dead_zone=0.9).cost(x) == Goals(task).cost(x)


@pytest.mark.parametrize("value", [-0.1, 1.0, math.inf])
def test_goal_arrays_refuse_a_dead_zone_outside_0_to_1(value):
    with pytest.raises(ValueError, match="region_dead_zone"):
        goal_arrays(_region(POSES).make_task(0), region_dead_zone=value)


def test_a_planner_with_a_dead_zone_steers_by_it_and_reports_the_own_cost():
    task = _region(POSES, region_dead_zone=0.5).make_task(0)
    planner = Planner(task)
    assert isinstance(planner.engine.goals, SearchGoals)
    assert planner.engine.goals.cost(task.initial_state) == pytest.approx(8.5)
    result = planner.plan(seed=0, max_iterations=3000, time_limit_s=600)
    assert result.solved and Goals(task).is_terminal(result.final_state)
    assert result.cost == pytest.approx(Goals(task).cost(result.final_state))
    balanced = Planner(_region(POSES, region_dead_zone=0.5, region_capacity="balanced").make_task(0))
    assert balanced.engine.goals.arrays.dead_zone.tolist() == [0.0, 3.0]  # one point: still unlimited


def test_region_dead_zone_is_checked_and_off_unless_a_file_sets_it():
    for bad in (-0.5, 1, "half", True):
        with pytest.raises(ProblemError, match=r"planner\.region_dead_zone: must be a number in \[0, 1\)"):
            _region(POSES, region_dead_zone=bad)
    assert _region(POSES).planner.region_dead_zone == 0.0
    assert load_problem("sorting-24").planner.region_dead_zone == 0.0  # the paper's cost
