"""``planner.detours``: the search's distance of a block to a letter's slot goes around the
other letters (``core/detours.py``); what is at goal, and the cost near the goals, do not change."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import make_problem
from rearrange_drake.core.detours import detour_fields
from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.goals import Goals, SearchGoals, total_cost, tracker_init, tracker_update
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.planning.shapes import goal_shapes


def _letters(initial=None, **planner):
    """Three "letters" of three 4 x 4 blocks each, columns at x = -16, 0 and 16 (slots at
    y = -4, 0, 4), in a 60 x 40 workspace."""
    goals = [{"blocks": {"class": c}, "type": "assignment", "points": [[x, y, 0] for y in (-4, 0, 4)],
              "weights": [1, 1, 5], "tolerance": 0.5}
             for c, x in (("a", -16), ("b", 0), ("c", 16))]
    return make_problem([{"name": c, "count": 3} for c in "abc"], goals, workspace=(60, 40),
                        initial=initial, planner=planner or None)


def _goals(task):
    return Goals(task, detour_shapes=goal_shapes(task))


def _state(task, **moves):
    """The task's initial state with block i moved to moves[f"b{i}"] = (x, y)."""
    x = task.initial_state.copy()
    for key, (px, py) in moves.items():
        x[int(key[1:]), :2] = (px, py)
        x[int(key[1:]), 2] = 0.0
    return x


def test_the_distance_goes_around_another_letter_and_is_straight_where_nothing_is_in_the_way():
    task = _letters().make_task(0)
    ga = _goals(task).arrays
    assert (ga.detour_slot >= 0).all() and ga.detour_fields.shape[2] == 9
    from rearrange_drake.core.goals import slot_distance
    k = 7  # letter c's slot (16, 0)
    assert tuple(ga.slots[k, :2]) == (16.0, 0.0)
    d = lambda x, y: slot_distance(ga, k, x, y, 0.0, 1.0, 1.0, 5.0, math.pi / 2)  # noqa: E731
    assert d(24.0, 0.0) == pytest.approx(8.0)  # beyond c: nothing in the way
    assert d(16.0, 12.0) == pytest.approx(12.0)  # above c
    assert d(16.3, 0.2) == pytest.approx(math.hypot(0.3, 0.2))  # at the slot: the straight distance
    # between a and b: around b's footprint grown by half a block, [-4, 4] x [-8, 8]
    around = math.hypot(4, 8) + 8 + math.hypot(12, 8)
    assert d(-8.0, 0.0) == pytest.approx(around, rel=0.06)
    assert d(-8.0, 0.0) > 1.2 * 24.0


def test_detours_leave_what_is_at_goal_unchanged_and_only_add_cost(rng):
    task = _letters().make_task(0)
    plain, detour = Goals(task), _goals(task)
    for _ in range(50):
        x = task.initial_state.copy()
        x[:, :2] += rng.normal(0, 3, (9, 2))
        assert detour.num_at_goal(x) == plain.num_at_goal(x)
        assert detour.cost(x) >= plain.cost(x) - 1e-9
    solved = np.array([[x, y, 0.0] for x in (-16, 0, 16) for y in (-4, 0, 4)])
    assert detour.is_terminal(solved) and detour.cost(solved) == pytest.approx(0.0, abs=1e-9)


def test_the_incremental_tracker_matches_the_full_cost_with_detours(rng):
    task = _letters().make_task(0)
    ga = _goals(task).arrays
    s = task.initial_state.copy()
    n, M, S, G = 9, len(ga.members), len(ga.slots), len(ga.unlimited)
    bval, u, v = np.empty(n), np.empty(M + G), np.empty(S + G)
    assign, gcost = np.empty(M, dtype=np.int64), np.empty(G)
    assert tracker_init(s, ga, bval, u, v, assign, gcost) == pytest.approx(total_cost(s, ga), rel=1e-12)
    moved = np.zeros(n, dtype=np.bool_)
    for _ in range(300):
        for b in rng.choice(n, size=rng.integers(1, 3), replace=False):
            s[b] += np.r_[rng.normal(0, 1.5, 2), rng.normal(0, 0.05)]
            moved[b] = True
        assert tracker_update(s, ga, moved, bval, u, v, assign, gcost) == pytest.approx(
            total_cost(s, ga), rel=1e-10, abs=1e-10)


def test_a_greedy_push_heads_around_the_letter_in_the_way():
    task = _letters().make_task(0)
    goals = _goals(task)
    target = np.array([16.0, 0.0, 0.0])
    h = goals.heading(6, np.array([-8.0, 1.0, 0.0]), target)  # block 6 is letter c's
    v = (h[:2] - [-8.0, 1.0]) / np.linalg.norm(h[:2] - [-8.0, 1.0])
    assert v[1] > 0.6  # over b, not into it
    np.testing.assert_array_equal(goals.heading(6, np.array([24.0, 1.0, 0.0]), target), target)
    np.testing.assert_array_equal(Goals(task).heading(6, np.array([-8.0, 1.0, 0.0]), target), target)


def test_fewer_than_two_letters_have_no_detours():
    p = make_problem([{"name": "a", "count": 3}, {"name": "b", "count": 2}],
                     [{"blocks": {"class": "a"}, "type": "assignment", "points": [[0, y, 0] for y in (-4, 0, 4)],
                       "weights": [1, 1, 5], "tolerance": 0.5}])
    task = p.make_task(0)
    assert not detour_fields(task, goal_shapes(task)).active


def test_a_planner_with_detours_steers_by_them_and_solves_the_own_goals():
    start = {"poses": [[x, y, 0] for x, y in
                       ((-24, -10), (-24, 0), (-24, 10), (-8, -12), (-8, 0), (-8, 12), (8, 12), (-20, 14), (8, -12))]}
    task = _letters(initial=start, detours=True, time_limit_s=60, shorten_time_s=0).make_task(0)
    planner = Planner(task)
    assert isinstance(planner.engine.goals, SearchGoals) and planner.sampler.heading is not None
    assert planner.engine.goals.cost(task.initial_state) > Goals(task).cost(task.initial_state)
    result = planner.plan(seed=0, max_iterations=5000, time_limit_s=600)
    assert result.solved and Goals(task).is_terminal(result.final_state)
    assert result.cost == pytest.approx(Goals(task).cost(result.final_state))
    assert not isinstance(Planner(_letters().make_task(0)).engine.goals, SearchGoals)


def test_detours_are_checked_and_off_unless_a_file_sets_it():
    assert _letters().planner.detours is False
    assert _letters(detours=True).planner.detours is True
    with pytest.raises(ProblemError, match=r"planner\.detours"):
        _letters(detours=3)


def test_too_many_letter_slots_for_detours_is_a_one_line_problem_error(monkeypatch):
    import rearrange_drake.core.detours as detours

    monkeypatch.setattr(detours, "MAX_DETOUR_SLOTS", 8)
    task = _letters(detours=True).make_task(0)
    with pytest.raises(ProblemError, match=r"planner\.detours: 9 slots of letter-like goals, detours take at most 8"):
        Planner(task)
