"""Reordering a plan's commuting pushes to cut the robot's transit (planning.reorder)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_problem, two_class_sort_task
from rearrange_drake.core.planning.actions import Push
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.planning.policy import PlanStep
from rearrange_drake.core.planning.reorder import plan_transit, reorder_for_transit
from rearrange_drake.core.planning.shorten import resimulate
from rearrange_drake.core.planning.transit import fence_turn_rad
from rearrange_drake.core.problem import check_planner_value
from rearrange_drake.core.surrogate import QuasiStaticEngine

EAST, NORTH = (1.0, 0.0), (0.0, 1.0)


def _four_blocks():
    """Four blocks far apart (4-unit blocks in a 40 x 40 workspace), one goal each."""
    poses = [[-12, 10, 0], [12, 10, 0], [-12, -10, 0], [12, -10, 0]]
    goals = [{"blocks": {"ids": [i]}, "type": "euclidean", "points": [[p[0] + 3, p[1] + 3, 0]],
              "weights": [1, 1, 0], "tolerance": 0.5} for i, p in enumerate(poses)]
    task = make_problem([{"name": "a", "count": 4}], goals, initial={"poses": poses}).make_task(0)
    return task, QuasiStaticEngine(task, block_region="workspace")


def _plan(engine, x, pushes):
    """Random pushes (executed in full) of (block, direction, distance) from ``x``."""
    steps = []
    for block, d, dist in pushes:
        start = (x[block, 0] - 2.6 * d[0], x[block, 1] - 2.6 * d[1], math.atan2(d[1], d[0]))
        push = Push(start, d, dist, False, block)
        r = engine.push(x, start[:2], d, dist, greedy=False)
        assert r.valid and r.distance == pytest.approx(dist)
        steps.append(PlanStep(push, r.distance, r.state, r.cost))
        x = r.state
    return steps


def _turns(steps):
    return sum(fence_turn_rad(a.push.direction, b.push.direction) > math.pi / 4 for a, b in zip(steps, steps[1:]))


def test_commuting_pushes_are_grouped_by_fence_direction_and_the_plan_ends_where_it_did():
    task, engine = _four_blocks()
    x0 = task.initial_state
    steps = _plan(engine, x0, [(0, EAST, 3.0), (1, NORTH, 3.0), (2, EAST, 3.0), (3, NORTH, 3.0)])
    assert _turns(steps) == 3
    out = reorder_for_transit(engine, engine.goals, x0, steps, turn_cost=20.0)
    assert out.moves >= 1
    assert _turns(out.steps) == 1  # both east pushes, then both north ones
    assert sorted(st.push.block for st in out.steps) == [0, 1, 2, 3]
    assert np.abs(out.steps[-1].state - steps[-1].state).max() < 1e-9
    assert out.transit_after < out.transit_before
    assert out.transit_before == pytest.approx(plan_transit(steps, 20.0))
    assert out.transit_after == pytest.approx(plan_transit(out.steps, 20.0))
    # every step's state is the re-simulated state of the new order
    x = x0
    for st in out.steps:
        r = engine.push(x, st.push.start[:2], st.push.direction, st.distance, greedy=False)
        assert np.array_equal(r.state, st.state)
        x = r.state


def test_pushes_that_do_not_commute_keep_their_order():
    """Three pushes of one block, north, east, north: either north push next to the other saves
    a quarter turn, but each push starts where the one before left the block, so in another
    order the plan would do something else (3 orders tried, none kept)."""
    task, engine = _four_blocks()
    x0 = task.initial_state
    steps = _plan(engine, x0, [(1, NORTH, 3.0), (1, EAST, 3.0), (1, NORTH, 3.0)])
    out = reorder_for_transit(engine, engine.goals, x0, steps, turn_cost=20.0)
    assert out.checks >= 2 and out.moves == 0
    assert [st.push for st in out.steps] == [st.push for st in steps]
    assert out.transit_after == out.transit_before


def test_the_start_pose_counts_the_first_approach():
    """With the pusher's start given, the first push is the one cheapest to reach from it."""
    task, engine = _four_blocks()
    x0 = task.initial_state
    steps = _plan(engine, x0, [(0, EAST, 3.0), (1, NORTH, 3.0)])
    near_second = (steps[1].push.start[0], steps[1].push.start[1], 0.0, 1.0)
    out = reorder_for_transit(engine, engine.goals, x0, steps, turn_cost=20.0, start=near_second)
    assert [st.push.block for st in out.steps] == [1, 0]
    kept = reorder_for_transit(engine, engine.goals, x0, steps, turn_cost=20.0, start=(-14.6, 10.0, 1.0, 0.0))
    assert [st.push.block for st in kept.steps] == [0, 1]


def test_bad_settings_are_refused():
    task, engine = _four_blocks()
    steps = _plan(engine, task.initial_state, [(0, EAST, 3.0), (1, NORTH, 3.0)])
    for kw in (dict(turn_cost=-1.0), dict(turn_cost=math.nan), dict(turn_cost=1.0, window=0)):
        with pytest.raises(ValueError):
            reorder_for_transit(engine, engine.goals, task.initial_state, steps, **kw)
    check_planner_value("reorder_turn_cost_m_per_rad", None)
    check_planner_value("reorder_turn_cost_m_per_rad", 0.35)
    for bad in (-0.1, math.inf, "fast", True):
        with pytest.raises(ValueError, match="reorder|number"):
            check_planner_value("reorder_turn_cost_m_per_rad", bad)


def test_the_planner_reorders_its_plan_when_asked_and_the_plan_does_the_same():
    plain = Planner(two_class_sort_task(1)).plan(seed=1, max_iterations=4000, time_limit_s=100)
    planner = Planner(two_class_sort_task(1, reorder_turn_cost_m_per_rad=0.35))
    result = planner.plan(seed=1, max_iterations=4000, time_limit_s=100)
    assert plain.reorder is None
    assert result.reorder is not None and plain.solved and result.solved
    assert result.num_pushes == plain.num_pushes
    assert sorted(map(str, (s.push for s in result.steps))) == sorted(map(str, (s.push for s in plain.steps)))
    assert np.abs(result.final_state - plain.final_state).max() < 1e-6
    assert result.reorder.moves > 0 and result.reorder.transit_after < result.reorder.transit_before
    assert result.reorder.transit_before == pytest.approx(
        plan_transit(plain.steps, 0.35 / planner.task.problem.units.meters_per_unit))
    again = resimulate(planner.engine, planner.engine.goals, result.initial_state, result.steps)
    assert len(again) == result.num_pushes
    assert planner.engine.goals.is_terminal(again[-1].state)


def test_a_plan_without_states_is_reordered_and_stays_without_states():
    """``keep_states=False``: the reordered steps carry no states, and the plan's final state is
    the one with states kept."""
    kept = Planner(two_class_sort_task(2, reorder_turn_cost_m_per_rad=0.35)).plan(
        seed=2, max_iterations=4000, time_limit_s=100)
    lean = Planner(two_class_sort_task(2, reorder_turn_cost_m_per_rad=0.35)).plan(
        seed=2, max_iterations=4000, time_limit_s=100, keep_states=False)
    assert kept.reorder is not None and lean.reorder is not None and lean.reorder.moves > 0
    assert all(st.state is None for st in lean.steps)
    assert [st.push for st in lean.steps] == [st.push for st in kept.steps]
    assert np.array_equal(lean.final_state, kept.final_state)
