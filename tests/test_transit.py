"""The pusher's transit between pushes, and a closed loop's plan heads chosen to cut it."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import improving_greedy_draws, record_plan_calls, two_class_sort_task
from rearrange_drake.core.planning.actions import Push
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.planning.policy import disturbance_distances, disturbed_blocks
from rearrange_drake.core.planning.replanning import Replanner, ReplanSettings
from rearrange_drake.core.planning.transit import HeadTransit, end_pose, fence_turn_rad, transit_cost
from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

_task = two_class_sort_task


def test_a_fence_turns_at_most_a_quarter_turn_between_pushes():
    assert fence_turn_rad((1, 0), (1, 0)) == pytest.approx(0.0)
    assert fence_turn_rad((1, 0), (-1, 0)) == pytest.approx(0.0, abs=1e-12)  # the other face pushes
    assert fence_turn_rad((1, 0), (0, 1)) == pytest.approx(math.pi / 2)
    assert fence_turn_rad((0, -1), (1, 0)) == pytest.approx(math.pi / 2)
    assert fence_turn_rad((1, 0), (1, 1)) == pytest.approx(math.pi / 4)
    assert fence_turn_rad((1, 0), (-1, 1)) == pytest.approx(math.pi / 4)
    push = Push((3.0, 4.0, 0.0), (0.0, 1.0), 10.0, True, 0)
    assert end_pose(push, 2.0) == (3.0, 6.0, 0.0, 1.0)
    assert transit_cost((0.0, 0.0, 1.0, 0.0), push, 10.0) == pytest.approx(5.0 + 10.0 * math.pi / 2)
    for bad in [dict(previous=(0.0, 0.0, 1.0)), dict(previous=(0.0, math.nan, 1.0, 0.0)),
                dict(turn_cost=-1.0), dict(candidates=0), dict(candidates=2.5)]:
        kw = dict(previous=(0.0, 0.0, 1.0, 0.0), turn_cost=1.0, candidates=8)
        kw.update(bad)
        with pytest.raises(ValueError):
            HeadTransit(**kw)


def test_a_head_greedy_step_takes_the_improving_push_cheapest_to_reach():
    """With ``head_transit``, a greedy step at the plan's head samples K greedy pushes and
    executes, of those that lower the cost, the one with the least transit cost; a step that
    is not the head is the paper's."""
    task = _task()
    planner = Planner(task)
    planner.warmup()
    policy = planner.policy
    x = task.initial_state
    cost = policy.goals.cost(x)
    head = HeadTransit((-20.0, -20.0, 1.0, 0.0), turn_cost=20.0, candidates=8)
    policy.head_transit = head
    rng = np.random.default_rng(7)
    replay, paper = copy.deepcopy(rng), copy.deepcopy(rng)
    step = policy.step(x, cost, 1.0, rng, head=True)
    plain = policy.step(x, cost, 1.0, paper)  # not the head: one sample, the paper's step
    improving = [(head.cost(p), p) for p, _ in improving_greedy_draws(planner, x, replay)]
    assert len({round(c, 9) for c, _ in improving}) >= 2  # the state offers a choice
    assert step is not None
    assert head.cost(step.push) == pytest.approx(min(c for c, _ in improving))
    assert step.push == min(improving, key=lambda cp: cp[0])[1]
    assert step.push != improving[0][1]  # not the first improving push, as without head_transit
    assert plain is not None and plain.push != step.push


def test_a_plan_uses_head_transit_for_its_first_push_only():
    """``Planner.plan(head_transit=...)``: the policy steps up to the plan's first push are head
    steps, none after; the setting does not outlive the call."""
    task = _task(0, greedy_probability=0.9)
    planner = Planner(task, algorithm="ils")
    calls = []
    step = planner.policy.step

    def recording(*args, head=False, **kwargs):
        out = step(*args, head=head, **kwargs)
        calls.append((head, planner.policy.head_transit, out))
        return out

    planner.policy.step = recording
    head = HeadTransit((20.0, 20.0, 1.0, 0.0), turn_cost=20.0)
    result = planner.plan(seed=1, max_iterations=400, greedy_head_steps=2, head_transit=head)
    assert result.steps
    first = next(i for i, (_, _, out) in enumerate(calls) if out is result.steps[0])
    assert all(h for h, _, _ in calls[:first + 1])
    assert first + 1 < len(calls) and not any(h for h, _, _ in calls[first + 1:])
    assert all(t is head for _, t, _ in calls)
    assert planner.policy.head_transit is None


def test_a_replan_chooses_its_head_from_where_the_last_push_ended():
    """The closed loop passes the planner the end of the push just executed (its start, where
    it was aborted); the first plan, and a loop without ``head_turn_cost``, pass nothing."""
    task = _task(0)
    settings = ReplanSettings(deviation=0.0, deviation_rad=0.0, repair=False, first_plan_time_s=5.0,
                              replan_time_s=5.0, max_iterations=300, head_turn_cost=30.0,
                              head_greedy_candidates=4)
    for turn_cost in (30.0, None):
        r = Replanner(task, replace(settings, head_turn_cost=turn_cost), seed=2)
        seen = record_plan_calls(r, "head_transit")
        d, mem = r.start(task.initial_state)
        sent = d.step
        observed = sent.state + [0.01, 0.0, 0.0]  # off the prediction: replanned (deviation 0, no repair)
        d, mem = r.after_push(observed, mem, aborted=False)
        assert d.kind == "replan"
        again = d.step
        r.after_push(observed, mem, aborted=True)
        assert seen[0] is None
        if turn_cost is None:
            assert seen[1:] == [None, None]
            continue
        assert seen[1].previous == pytest.approx(end_pose(sent.push, sent.distance))
        assert seen[1].turn_cost == 30.0 and seen[1].candidates == 4
        assert seen[2].previous == pytest.approx(end_pose(again.push, 0.0))


def test_head_transit_settings_are_checked_and_converted():
    task = _task(0)
    mpu = 0.00635
    s = replan_settings(ClosedLoopConfig(head_turn_cost_m_per_rad=0.35, head_greedy_candidates=6),
                        meters_per_unit=mpu, problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert s.head_turn_cost == pytest.approx(0.35 / mpu) and s.head_greedy_candidates == 6
    assert ClosedLoopConfig().head_turn_cost_m_per_rad == 0.35  # on by default in the robot's loop
    assert ReplanSettings().head_turn_cost is None  # the planar API's default: the paper's heads
    off = replan_settings(ClosedLoopConfig(head_turn_cost_m_per_rad=None), meters_per_unit=mpu,
                          problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert off.head_turn_cost is None
    assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(head_turn_cost_m_per_rad=-0.1))] == [
        "head_turn_cost_m_per_rad"]
    for bad in (0, 2.5, 1000, True):
        assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(head_greedy_candidates=bad))] == [
            "head_greedy_candidates"]
    with pytest.raises(ValueError, match="head_turn_cost"):
        ReplanSettings(head_turn_cost=-1.0)
    with pytest.raises(ValueError, match="head_greedy_candidates"):
        ReplanSettings(head_turn_cost=1.0, head_greedy_candidates=0)


def test_a_warm_started_replan_starts_with_a_push_cheaper_to_reach_that_leaves_it_as_good():
    """A replan warm-started from the rest of the plan: with ``head_turn_cost`` the warm start
    begins with a push cheaper to reach from the last push's end (one of its own moved to the
    front, or a greedy push put before it) only where it ends at no higher cost."""
    task = _task(0)
    r = Replanner(task, ReplanSettings(head_turn_cost=30.0, head_greedy_candidates=8), seed=2)
    r.warmup()
    plan = r.planner.plan(task.initial_state, seed=0, max_iterations=300).steps
    x = task.initial_state
    changed = 0
    for k, previous in enumerate([(-20.0, -20.0, 1.0, 0.0), (20.0, 20.0, 0.0, 1.0), (0.0, 20.0, 1.0, 0.0),
                                  (-20.0, 0.0, 0.0, 1.0)]):
        head = HeadTransit(previous, 30.0, 8)
        warm = list(plan[:6])
        out = r._cheaper_head(x, warm, head, (), np.random.default_rng(k))
        if out is warm:
            continue
        changed += 1
        assert head.cost(out[0].push) < head.cost(warm[0].push)
        assert out[-1].cost <= warm[-1].cost + 1e-9
        again = r.resimulate(x, out)  # a plan from x, as the planner will extend it
        assert len(again) == len(out) and again[-1].cost == pytest.approx(out[-1].cost)
    assert changed >= 2  # the state offers cheaper heads, so the test means something


def _placed_states(task, planner, *, seed, steps=120):
    """States along a greedy walk on ``task`` (with ``planner``'s policy) that have blocks at goal."""
    policy = planner.policy
    rng = np.random.default_rng(seed)
    x, out = task.initial_state, []
    for _ in range(steps):
        step = policy.step(x, policy.goals.cost(x), 1.0, rng)
        if step is not None:
            x = step.state
            if policy.goals.status(x)[0].any():
                out.append(x)
    return out


def _shifted_counts(planner, x, push, distance, margin):
    """(nominal, shifted left, shifted right): the placed blocks of ``x`` other than the push's
    target that ``push`` over ``distance`` moves past their disturbance distance, as it is and
    with its start shifted by ``margin`` across its direction, rolled out one by one."""
    goals, engine = planner.policy.goals, planner.engine
    at = goals.status(x)[0]
    move = disturbance_distances(goals.arrays)
    d = np.asarray(push.direction, dtype=float)
    side = np.array([-d[1], d[0]])
    out = []
    for shift in (0.0, margin, -margin):
        r = engine.push(x, np.asarray(push.start[:2], dtype=float) + shift * side, d, distance, greedy=False)
        out.append(int(disturbed_blocks(x, at, r.state[None], [push.block], move)[0]))
    return tuple(out)


def test_disturbed_with_margin_counts_what_the_push_shifted_sideways_would_disturb():
    """The count with a margin is the most of the push as sent and of its start shifted to
    either side, each rolled out alone; margin 0 is the count as sent."""
    task = _task(0)
    planner = Planner(task)
    planner.warmup()
    policy = planner.policy
    margin, checked, more = 1.5, 0, 0
    for x in _placed_states(task, planner, seed=3)[::4]:
        at = policy.goals.status(x)[0]
        draws = improving_greedy_draws(planner, x, np.random.default_rng(checked))
        if not draws:
            continue
        pushes = [p for p, _ in draws]
        states = np.array([r.state for _, r in draws])
        dist = np.array([r.distance for _, r in draws])
        got = policy.disturbed_with_margin(x, at, states, pushes, dist, margin=margin)
        plain = policy.disturbed_with_margin(x, at, states, pushes, dist, margin=0.0)
        for j, (p, r) in enumerate(draws):
            nominal, left, right = _shifted_counts(planner, x, p, r.distance, margin)
            assert plain[j] == nominal
            assert got[j] == max(nominal, left, right)
            more += got[j] > nominal
            checked += 1
    assert checked >= 20 and more >= 3  # shifted pushes disturbed blocks the pushes as sampled spare


def test_a_head_step_with_a_disturb_margin_spares_placed_blocks_before_it_cuts_transit():
    """Of the improving greedy pushes a head step samples, one that disturbs the fewest placed
    blocks with the margin is executed, the cheapest to reach of those; without the margin the
    cheapest of all (so the margin changes the choice where a cheaper push disturbs more)."""
    task = _task(0)
    planner = Planner(task)
    planner.warmup()
    policy = planner.policy
    margin, checked, differ = 1.5, 0, 0
    for k, x in enumerate(_placed_states(task, planner, seed=5)[::3]):
        previous = (-20.0 + 4.0 * (k % 10), 15.0, 1.0, 0.0)
        guarded, plain = HeadTransit(previous, 20.0, 8, disturb_margin=margin), HeadTransit(previous, 20.0, 8)
        cost = policy.goals.cost(x)
        rng = np.random.default_rng(k)
        replay, other = copy.deepcopy(rng), copy.deepcopy(rng)
        policy.head_transit = guarded
        step = policy.step(x, cost, 1.0, rng, head=True)
        policy.head_transit = plain
        cheapest = policy.step(x, cost, 1.0, other, head=True)
        policy.head_transit = None
        draws = improving_greedy_draws(planner, x, replay)
        if step is None:
            assert not draws and cheapest is None
            continue
        scored = [(max(_shifted_counts(planner, x, p, r.distance, margin)), guarded.cost(p), p) for p, r in draws]
        fewest = min(s[0] for s in scored)
        assert max(_shifted_counts(planner, x, step.push, step.distance, margin)) == fewest
        assert guarded.cost(step.push) == pytest.approx(min(c for n, c, _ in scored if n == fewest))
        assert cheapest is not None and plain.cost(cheapest.push) == pytest.approx(min(c for _, c, _ in scored))
        differ += cheapest.push != step.push
        checked += 1
    assert checked >= 10 and differ >= 2


def _perfect_world_decisions(task, settings, *, seed, pushes):
    """The decisions of a Replanner whose every push lands exactly where the surrogate predicts:
    (observed state, decision) for up to ``pushes`` pushes, and the replanner."""
    r = Replanner(task, settings, seed=seed)
    r.warmup()
    d, mem = r.start(task.initial_state)
    out = [(task.initial_state, d)]
    while d.kind not in ("solved", "failed") and len(out) < pushes:
        x = d.step.state
        d, mem = r.after_push(x, mem, aborted=False)
        out.append((x, d))
    return out, r


def test_a_push_that_disturbs_placed_blocks_with_the_head_margin_is_replanned_not_followed():
    """With ``head_disturb_margin``, every push the loop follows or repairs disturbs no placed
    block with the margin (rolled out from the observed state); without it, some followed
    pushes do, so the guard had work to do."""
    task = _task(0, greedy_distance=20, random_distance=10)
    margin = 1.5
    base = ReplanSettings(first_plan_time_s=5.0, replan_time_s=5.0, max_iterations=200, head_turn_cost=20.0,
                          greedy_head_steps=3, replan_at_random=True)

    def margined(r, x, step):
        first = r.resimulate(x, [step])
        return 0 if not first or not step.push.greedy else r._head_disturbs(x, first[0], r.goals.status(x)[0])

    for guard, seed in ((None, 1), (margin, 1)):
        decisions, r = _perfect_world_decisions(task, replace(base, head_disturb_margin=guard), seed=seed, pushes=120)
        r.settings = replace(r.settings, head_disturb_margin=margin)  # count with the margin in both runs
        followed = [margined(r, x, d.step) for x, d in decisions if d.kind in ("follow", "repair")]
        assert len(followed) >= 5
        if guard is None:
            assert max(followed) > 0
        else:
            assert max(followed) == 0


def test_head_disturb_margin_settings_are_checked_and_converted():
    task = _task(0)
    mpu = 0.00635
    s = replan_settings(ClosedLoopConfig(head_disturb_margin_m=0.002), meters_per_unit=mpu, problem=task.problem,
                        table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert s.head_disturb_margin == pytest.approx(0.002 / mpu)
    assert ClosedLoopConfig().head_disturb_margin_m is None and ReplanSettings().head_disturb_margin is None
    assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(head_disturb_margin_m=-0.001))] == [
        "head_disturb_margin_m"]
    errors = closed_loop_errors(ClosedLoopConfig(head_disturb_margin_m=0.002, head_turn_cost_m_per_rad=None))
    assert errors == [("head_disturb_margin_m", "needs head_turn_cost_m_per_rad (the replan's head is chosen "
                                                "with both)")]
    with pytest.raises(ValueError, match="head_disturb_margin must be a number >= 0"):
        ReplanSettings(head_turn_cost=1.0, head_disturb_margin=math.nan)
    with pytest.raises(ValueError, match="head_disturb_margin needs head_turn_cost"):
        ReplanSettings(head_disturb_margin=1.0)
    with pytest.raises(ValueError, match="disturb_margin must be a number >= 0 or None"):
        HeadTransit((0.0, 0.0, 1.0, 0.0), 1.0, disturb_margin=-1.0)


def test_a_warm_started_replan_with_a_disturb_margin_starts_with_a_head_that_spares_more_placed_blocks():
    """With ``head_disturb_margin``, where the warm start's first push disturbs placed blocks
    with the margin, the warm start begins with one that disturbs fewer (one of its own moved to
    the front, or a greedy push put before it) where one is found, whatever the re-simulated
    rest then does; the head never disturbs more than the warm start's."""
    task = _task(0, greedy_distance=20, random_distance=10)
    margin = 1.5
    r = Replanner(task, ReplanSettings(head_turn_cost=20.0, head_greedy_candidates=8, head_disturb_margin=margin),
                  seed=2)
    r.warmup()
    flagged = fewer = 0
    for k, x in enumerate(_placed_states(task, r.planner, seed=8)):
        warm = r.planner.plan(x, seed=k, max_iterations=150).steps[:6]
        if not warm or not warm[0].push.greedy:
            continue
        at = r.goals.status(x)[0]
        before = r._head_disturbs(x, warm[0], at)
        if before == 0:
            continue
        flagged += 1
        head = HeadTransit((0.0, 0.0, 1.0, 0.0), 20.0, 8, disturb_margin=margin)
        out = r._cheaper_head(x, list(warm), head, (), np.random.default_rng(k))
        after = r._head_disturbs(x, out[0], at)
        assert after <= before
        fewer += after < before
    assert flagged >= 4 and fewer >= 2
