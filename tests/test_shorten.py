"""Shorter plans: the best-of-K greedy step, pruning a solved plan, the pusher path."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from conftest import improving_greedy_draws, two_class_sort_task
from rearrange_drake.core.goals import Goals
from rearrange_drake.core.planning.actions import Push
from rearrange_drake.core.planning.metrics import path_lengths
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.planning.policy import PlanStep
from rearrange_drake.core.planning.shorten import prune, resimulate
from rearrange_drake.core.problem import check_planner_value

_task = two_class_sort_task


def test_best_of_k_greedy_step_executes_the_lowest_cost_candidate():
    task = _task(greedy_candidates=8)
    planner = Planner(task)
    planner.warmup()
    policy = planner.policy
    x = task.initial_state
    cost = policy.goals.cost(x)
    rng = np.random.default_rng(7)
    replay = copy.deepcopy(rng)
    step = policy.step(x, cost, 1.0, rng)  # greedy for sure
    costs = [r.cost for _, r in improving_greedy_draws(planner, x, replay)]  # the same draws, one by one
    assert len(costs) >= 2  # the state offers a choice, so the test means something
    assert step is not None
    assert step.cost == pytest.approx(min(costs))


def test_more_greedy_candidates_give_shorter_plans():
    pushes = {}
    for k in (1, 8):
        lengths = []
        for seed in range(4):
            result = Planner(_task(seed, greedy_candidates=k)).plan(seed=seed, time_limit_s=20)
            assert result.solved
            lengths.append(result.num_pushes)
        pushes[k] = float(np.median(lengths))
    assert pushes[8] < pushes[1]


def _worth_it(goals, x, cost, step, gain):
    return cost - step.cost >= gain - 1e-9 or goals.num_at_goal(step.state) > goals.num_at_goal(x)


def _paired_greedy_steps(plain, strict, x, *, seed, steps):
    """(state, cost, plain step, strict step) for ``steps`` greedy policy steps taken from the
    same draws by both policies, walking on with the plain one (through states with small and
    large gains)."""
    goals = plain.goals
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        cost = goals.cost(x)
        replay = copy.deepcopy(rng)
        a = plain.step(x, cost, 1.0, rng)
        b = strict.step(x, cost, 1.0, replay)
        yield x, cost, a, b
        if a is not None:
            x = a.state


@pytest.mark.parametrize("k", [1, 4])
def test_min_gain_keeps_only_greedy_pushes_that_gain_enough(k):
    """Same draws, with and without greedy_min_gain: the thresholded policy executes the same
    push (the best of K) or nothing, and nothing only when that push lowers the cost by less than
    the gain and brings no block to goal."""
    gain = 3.0
    task = _task(0, greedy_candidates=k)
    plain = Planner(task).policy
    strict = Planner(_task(0, greedy_candidates=k, greedy_min_gain=gain)).policy
    assert strict.greedy_min_gain == gain and plain.greedy_min_gain == 0.0
    goals = plain.goals
    dropped = kept = 0
    for x, cost, a, b in _paired_greedy_steps(plain, strict, task.initial_state, seed=11, steps=300):
        if a is None:
            assert b is None
            continue
        if b is None:
            dropped += 1
            assert not _worth_it(goals, x, cost, a, gain)
        else:
            kept += 1
            assert _worth_it(goals, x, cost, b, gain)
            assert b.push == a.push and b.cost == a.cost
    assert dropped > 0 and kept > 0  # both cases came up, so the test means something


def test_planner_with_min_gain_solves_with_worthwhile_greedy_pushes():
    task = _task(2, greedy_min_gain=2.0)
    result = Planner(task).plan(seed=2, time_limit_s=20)
    assert result.solved
    goals = Goals(task)
    x = task.initial_state
    for st in result.steps:
        if st.push.greedy:
            assert _worth_it(goals, x, goals.cost(x), st, 2.0)
        x = st.state


def _disturbed(goals, x, step):
    """Blocks at goal in ``x``, other than the push's target, that ``step`` moves by more than
    a third of their tolerance."""
    at_goal, _ = goals.status(x)
    tol = goals.arrays.tolerance[goals.arrays.block_group]
    moved = np.hypot(*(step.state[:, :2] - x[:, :2]).T) > tol / 3.0
    moved[step.push.block] = False
    return int(np.sum(moved & at_goal))


@pytest.mark.parametrize("k", [1, 4])
def test_disturb_penalty_keeps_only_greedy_pushes_that_gain_more_than_they_disturb(k):
    """Same draws, with and without disturb_penalty: every greedy push the penalised policy
    executes lowers the cost by more than the penalty for the placed blocks it moves; where the
    plain policy's push moved placed blocks for less, the penalised one executes nothing, or
    (K = 4) the candidate with the lowest cost plus penalty."""
    penalty = 4.0
    task = _task(0, greedy_candidates=k)
    plain = Planner(task).policy
    strict = Planner(_task(0, greedy_candidates=k, disturb_penalty=penalty)).policy
    assert strict.disturb_penalty == penalty and plain.disturb_penalty == 0.0
    goals = plain.goals
    same = changed = 0
    for x, cost, a, b in _paired_greedy_steps(plain, strict, task.initial_state, seed=5, steps=400):
        if b is not None:
            assert cost - b.cost > penalty * _disturbed(goals, x, b)
        if a is None:
            assert b is None
            continue
        if b is not None and b.push == a.push:
            same += 1
        else:  # changed only for a reason: a did not gain enough, or b costs less with its penalty
            changed += 1
            score_a = a.cost + penalty * _disturbed(goals, x, a)
            if b is None:
                assert score_a >= cost - 1e-9
            else:
                assert b.cost + penalty * _disturbed(goals, x, b) <= score_a + 1e-9
    assert same > 0 and changed > 0  # both cases came up, so the test means something


def test_random_candidates_execute_the_random_push_that_disturbs_fewest_placed_blocks():
    """Same draws, K = 1 (the paper's random step) against K = 8: the first of the 8 candidates is
    the plain step's push, so the gentle step never disturbs more placed blocks, keeps the plain
    push when it disturbs none, and otherwise takes one that disturbs fewer where one was drawn."""
    task = _task(0, greedy_distance=20, random_distance=10)
    plain = Planner(task).policy
    gentle = Planner(_task(0, greedy_distance=20, random_distance=10, random_candidates=8)).policy
    assert plain.random_candidates == 1 and gentle.random_candidates == 8
    goals = plain.goals
    rng, walk = np.random.default_rng(3), np.random.default_rng(4)
    x = task.initial_state
    kept = fewer = 0
    for _ in range(300):
        cost = goals.cost(x)
        replay = copy.deepcopy(rng)
        a = plain.step(x, cost, 0.0, rng)  # greedy probability 0: a random step
        b = gentle.step(x, cost, 0.0, replay)
        if a is not None:
            assert b is not None and not b.push.greedy
            da, db = _disturbed(goals, x, a), _disturbed(goals, x, b)
            assert db <= da
            if da == 0:
                assert b.push == a.push
                kept += 1
            fewer += db < da
        step = plain.step(x, cost, 1.0, walk)  # walk on greedily, placing blocks
        if step is not None:
            x = step.state
    assert goals.num_at_goal(x) >= 4 and kept > 0 and fewer > 0  # both cases came up
    for bad in (0, 257, 1.5, True):
        with pytest.raises(ValueError, match="integer"):
            check_planner_value("random_candidates", bad)


@pytest.mark.parametrize("algorithm", ["ils", "egreedy"])
def test_head_random_candidates_apply_only_to_random_steps_before_the_plans_first_push(algorithm):
    """The closed loop sends a plan's head: with ``head_random_candidates`` K, every policy step
    up to the one that made the plan's first push samples K random pushes if random, and no
    step after it does (the search's other random pushes stay the policy's); the plan's own
    first push comes from such a step. Bad K is refused."""
    task = _task(0, greedy_probability=0.7)
    planner = Planner(task, algorithm=algorithm)
    calls = []
    step = planner.policy.step

    def recording(*args, random_candidates=None, **kwargs):
        out = step(*args, random_candidates=random_candidates, **kwargs)
        calls.append((random_candidates, out))
        return out

    planner.policy.step = recording
    result = planner.plan(seed=1, max_iterations=400, greedy_head_steps=2, head_random_candidates=8)
    assert result.steps
    first = next(i for i, (_, out) in enumerate(calls) if out is result.steps[0])
    assert all(k == 8 for k, _ in calls[:first + 1])
    assert first + 1 < len(calls) and all(k is None for k, _ in calls[first + 1:])
    with pytest.raises(ValueError, match="head_random_candidates"):
        planner.plan(seed=1, max_iterations=10, head_random_candidates=0)


def test_a_shorter_plan_starts_as_the_plans_own_search_did():
    """Plan shortening re-plans from the start with the plan's ``greedy_head_steps`` and
    ``head_random_candidates`` (a shorter plan's first push is the one the loop sends), and from
    later cuts without them."""
    planner = Planner(_task(0, shorten_time_s=0.5))
    searches = []
    search = planner._search

    def recording(policy, x0, rng, **kwargs):
        searches.append((kwargs["warm_start"], kwargs["greedy_head_steps"], kwargs["head_random_candidates"]))
        return search(policy, x0, rng, **kwargs)

    planner._search = recording
    result = planner.plan(seed=0, max_iterations=3000, greedy_head_steps=3, head_random_candidates=4)
    assert result.solved and len(searches) >= 3  # the plan's search, then the shortening's from cuts
    assert searches[0][1:] == (3, 4) and searches[1][1:] == (3, 4)  # the plan's own, the one from cut 0
    assert all(s[1:] == (0, None) for s in searches[2:])


def test_prune_drops_a_push_the_plan_does_not_need():
    task = _task(0)
    planner = Planner(task)
    result = planner.plan(seed=0, time_limit_s=20)
    assert result.solved
    goals = Goals(task)
    # a random push through empty space at the start: the plan reaches TERMINAL without it
    idle = Push((-15.0, 15.0, 0.0), (1.0, 0.0), 4.0, False, 0)
    x0 = task.initial_state
    r = planner.engine.push(x0, idle.start, idle.direction, 4.0, greedy=False)
    assert r.valid and np.allclose(r.state, x0)
    padded = [PlanStep(idle, r.distance, r.state, r.cost)] + list(result.steps)
    assert goals.is_terminal(resimulate(planner.engine, goals, x0, padded)[-1].state)
    pruned, tries = prune(planner.engine, goals, x0, padded, time_limit_s=30)
    assert tries >= len(pruned)
    assert len(pruned) <= len(result.steps)
    assert all(st.push != idle for st in pruned)
    again = resimulate(planner.engine, goals, x0, pruned)
    assert len(again) == len(pruned) and goals.is_terminal(again[-1].state)


def test_prune_with_a_greedy_head_never_leaves_a_random_push_first():
    task = _task(0, shorten_time_s=0.0)
    planner = Planner(task)
    goals, x0 = Goals(task), task.initial_state
    result = planner.plan(seed=2, max_iterations=3000)
    assert result.solved and not result.steps[0].push.greedy  # a plan that starts random
    # greedy pushes from the start put in front of it, until one the plain pruning drops
    rng = np.random.default_rng(0)
    for _ in range(300):
        head = planner.policy.step(x0, goals.cost(x0), 1.0, rng)
        if head is None:
            continue
        padded = resimulate(planner.engine, goals, x0, [head] + list(result.steps))
        if not (padded and padded[0].push == head.push and goals.is_terminal(padded[-1].state)):
            continue
        plain, _ = prune(planner.engine, goals, x0, padded, time_limit_s=30)
        if not plain[0].push.greedy:
            break
    else:
        pytest.fail("no greedy head found that the plain pruning drops")
    guarded, _ = prune(planner.engine, goals, x0, padded, time_limit_s=30, greedy_head=True)
    assert guarded[0].push == head.push  # kept: dropping it would leave the random push first
    again = resimulate(planner.engine, goals, x0, guarded)
    assert len(again) == len(guarded) and goals.is_terminal(again[-1].state)


def test_planner_shortens_within_its_budget():
    task = _task(1, shorten_time_s=5.0)
    result = Planner(task).plan(seed=1, time_limit_s=20)
    assert result.solved and result.pushes_before_shortening is not None
    assert result.num_pushes <= result.pushes_before_shortening
    assert result.shortening_time_s <= 5.5
    goals = Goals(task)
    again = resimulate(Planner(task).engine, goals, task.initial_state, result.steps)
    assert len(again) == result.num_pushes and goals.is_terminal(again[-1].state)
    assert np.allclose(again[-1].state, result.final_state)


def test_shortening_with_an_iteration_cap_is_deterministic():
    def run():
        task = _task(3, shorten_time_s=30.0)
        return Planner(task).plan(seed=3, max_iterations=400, time_limit_s=60)

    a, b = run(), run()
    assert a.solved and a.pushes_before_shortening is not None
    assert [st.push for st in a.steps] == [st.push for st in b.steps]


def test_unsolved_plans_are_not_shortened():
    result = Planner(_task(2, shorten_time_s=5.0)).plan(seed=2, max_iterations=3, time_limit_s=20)
    assert not result.solved and result.pushes_before_shortening is None and result.shortening_time_s == 0.0


def test_path_lengths():
    a = PlanStep(Push((0.0, 0.0, 0.0), (1.0, 0.0), 5.0, True, 0), 3.0, None, 0.0)
    b = PlanStep(Push((3.0, 4.0, math.pi / 2), (0.0, 1.0), 5.0, True, 1), 2.0, None, 0.0)
    lengths = path_lengths([a, b])
    assert lengths.pushing == pytest.approx(5.0)
    assert lengths.transit == pytest.approx(4.0)  # from (3, 0) to (3, 4)
    assert lengths.total == pytest.approx(9.0)
    assert path_lengths([]).total == 0.0


@pytest.mark.parametrize("key, value", [("greedy_candidates", 0), ("greedy_candidates", 2.5),
                                        ("greedy_candidates", 100000), ("greedy_candidates", True),
                                        ("shorten_time_s", -1.0), ("shorten_time_s", float("nan")),
                                        ("greedy_min_gain", -0.5), ("greedy_min_gain", float("inf")),
                                        ("greedy_min_gain", "1 mm"), ("disturb_penalty", -1.0),
                                        ("disturb_penalty", float("nan"))])
def test_bad_settings_are_refused(key, value):
    with pytest.raises(ValueError, match="must be"):
        check_planner_value(key, value)


def test_good_settings_pass():
    check_planner_value("greedy_candidates", 16)
    check_planner_value("shorten_time_s", 0.0)
    check_planner_value("greedy_min_gain", 0.0)
    check_planner_value("greedy_min_gain", 1)
    check_planner_value("disturb_penalty", 0.0)
    check_planner_value("disturb_penalty", 3)
