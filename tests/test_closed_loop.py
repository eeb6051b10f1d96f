"""The closed loop: the Replanner's decisions, the planner system against the planar stand-in
world (solving, and every fault path provoked), and one short closed loop in the Drake
station. Long runs (many blocks, many seeds) are benchmarks, not tests."""

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import make_problem, record_plan_calls
from rearrange_drake.core.data_paths import models_dir
from rearrange_drake.core.goals import Goals
from rearrange_drake.core.planning.forbidden import SAME_DIRECTION_RAD, Forbidden
from rearrange_drake.core.planning.replanning import Replanner, ReplanSettings
from rearrange_drake.core.problem_file import load_problem
from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig
from rearrange_drake.robot.systems.planar_world import PlanarPushWorld, RunPlanarLoop
from rearrange_drake.robot.systems.rearrangement_planner import RearrangementPlanner

SMOKE_PROBLEM = str(models_dir() / "problems" / "smoke-4.yaml")
TINY_PROBLEM = str(models_dir() / "problems" / "tiny-2.yaml")


def table_bounds_m(problem, band_factor: float = 3.0):
    """The workspace grown by ``band_factor`` out-of-bounds bands on every side, in metres."""
    mpu = problem.units.meters_per_unit
    x0, x1, y0, y1 = problem.workspace.bounds
    m = problem.workspace.out_of_bounds * band_factor
    return ((x0 - m) * mpu, (x1 + m) * mpu, (y0 - m) * mpu, (y1 + m) * mpu)


def run_planar(task, *, config=None, seed=0, noise_m=0.0002, max_sim_s=2000.0, **world_kwargs):
    """The planner system closed on the planar world: (status, LoopState, true final state, sim s)."""
    problem = task.problem
    mpu = problem.units.meters_per_unit
    table = table_bounds_m(problem)
    config = config or ClosedLoopConfig(first_plan_time_s=5.0, replan_time_s=2.0)
    planner = RearrangementPlanner(task=task, meters_per_unit=mpu, table_xy_bounds_m=table, config=config, seed=seed)
    world = PlanarPushWorld(task=task, meters_per_unit=mpu, table_xy_bounds_m=table, noise_m=noise_m, seed=seed,
                            **world_kwargs)
    planner.warmup()
    return RunPlanarLoop(planner, world, max_sim_s=max_sim_s)


def small_paper_problem(**kwargs):
    """Four blocks of two classes in a 40 x 40 unit workspace (paper units, 6.35 mm)."""
    return make_problem([{"name": "red", "count": 2}, {"name": "blue", "count": 2}],
                        [{"blocks": {"class": "red"}, "type": "euclidean", "points": [[9, 9, 0]],
                          "weights": [1, 1, 0], "tolerance": 6},
                         {"blocks": {"class": "blue"}, "type": "euclidean", "points": [[-9, -9, 0]],
                          "weights": [1, 1, 0], "tolerance": 6}], **kwargs)


# --------------------------------------------------------------------------- solving
@pytest.mark.parametrize("algorithm", ["ils", "egreedy"])
def test_planner_system_solves_smoke_on_the_planar_world(algorithm):
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    config = ClosedLoopConfig(algorithm=algorithm, first_plan_time_s=5.0, replan_time_s=2.0)
    status, loop, final, t = run_planar(task, config=config)
    assert status.mode == "solved", status.reason
    assert Goals(task).is_terminal(final)
    assert status.objects_at_goal == status.num_objects == 4
    # every push sent ended, done or aborted (the planar world aborts a fence landing on a block)
    assert status.pushes_sent == len(loop.records) == status.pushes_done + status.pushes_aborted
    assert status.pushes_aborted == sum(1 for r in loop.records if r.fault) <= 2
    assert status.replans >= 1 and t < 2000
    assert loop.records[0].kind == "replan"  # the first plan
    assert {r.kind for r in loop.records} <= {"follow", "repair", "replan"}
    done = [r for r in loop.records if r.finished]
    assert len(done) == len(loop.records)
    # the surrogate world executes what the surrogate predicted, up to the observation noise
    assert np.median([r.error_max_m for r in done]) < 0.002
    assert loop.records[-1].objects_at_goal == 4
    # each record's lost / gained blocks account for the change in the count at goal
    previous = Goals(task).num_at_goal(done[0].before)
    for r in done:
        assert not set(r.lost) & set(r.gained) and set(r.lost_unpredicted) <= set(r.lost)
        assert r.objects_at_goal == previous - len(r.lost) + len(r.gained)
        previous = r.objects_at_goal


def test_goal_changes_name_the_blocks_a_push_took_out_and_brought_in():
    from rearrange_drake.robot.systems.push_loop import goal_changes

    task = small_paper_problem().make_task(0)
    goals = Goals(task)
    before = np.array([[9.0, 9.0, 0.0], [20.0, 0.0, 0.0], [-9.0, -9.0, 0.0], [-9.0, -5.0, 0.0]])  # 0, 2, 3 at goal
    after = before.copy()
    after[1] = [9.0, 12.0, 0.0]  # brought in
    after[2] = [-9.0, -20.0, 0.0]  # knocked out, the prediction kept it
    after[3] = [0.0, 10.0, 0.0]  # taken out as predicted
    predicted = after.copy()
    predicted[2] = before[2]
    ids = [10, 11, 12, 13]
    assert goal_changes(goals, ids, before, after, predicted) == ((12, 13), (11,), (12,))
    assert goal_changes(goals, ids, before, after) == ((12, 13), (11,), ())
    assert goal_changes(goals, ids, before, before, predicted) == ((), (), ())


@pytest.mark.parametrize("name", ["small", "sorting-24"])
def test_planner_system_solves_paper_unit_problems(name):
    # sorting-24: 24 blocks of 4 colours, about 250 pushes and 20 replans (~5 s here)
    task = (small_paper_problem(initial={"random": {"region": "inner"}}).make_task(3) if name == "small"
            else load_problem(name).make_task(0))
    status, loop, final, _ = run_planar(task, noise_m=0.0005 if name == "small" else 0.0002)
    assert status.mode == "solved", status.reason
    assert Goals(task).is_terminal(final)
    assert status.objects_at_goal == status.num_objects == task.problem.num_blocks
    assert status.pushes_sent == len(loop.records) >= 1


# --------------------------------------------------------------------------- fault paths
def _same_push(a, b, half_side):
    """Commands a and b (SI) are the same push in the Forbidden sense."""
    d = math.hypot(a.start_xy_m[0] - b.start_xy_m[0], a.start_xy_m[1] - b.start_xy_m[1])
    cos = a.direction[0] * b.direction[0] + a.direction[1] * b.direction[1]
    return d <= half_side and cos > math.cos(SAME_DIRECTION_RAD)


def test_an_aborted_push_is_not_sent_again_from_the_same_state():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    half_side = 0.5 * float(task.problem.block_sizes.min()) * task.problem.units.meters_per_unit
    refused = []

    def unreachable(cmd):
        # the arm cannot do the first push, nor anything the same from (near) the same spot
        if not refused:
            refused.append(cmd)
        return _same_push(cmd, refused[0], half_side)

    status, loop, final, _ = run_planar(task, unreachable=unreachable)
    first, second = loop.records[0], loop.records[1]
    assert first.fault == "unreachable"
    assert not _same_push(second.command, first.command, half_side)
    assert (second.start[:2] != first.start[:2]) or (second.direction != first.direction)
    assert status.mode == "solved", status.reason
    assert Goals(task).is_terminal(final)
    assert status.pushes_aborted >= 1


def test_a_block_hidden_for_a_while_keeps_its_last_estimate():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    hide = (3.0, 12.0)  # well under max_unseen_s
    status, loop, final, _ = run_planar(task, hidden={2: hide})
    assert status.mode == "solved", status.reason
    assert Goals(task).is_terminal(final)
    # pushes went on while block 2 was hidden; its observed pose stood still (the last
    # estimate) while the other blocks' noisy observations changed from push to push
    inside = [r for r in loop.records if hide[0] + 0.2 < r.t_end_s < hide[1] - 0.2]
    assert len(inside) >= 2
    a, b = inside[0].observed, inside[-1].observed
    np.testing.assert_array_equal(a[2], b[2])
    assert np.any(a[[0, 1, 3]] != b[[0, 1, 3]])


def test_the_planar_worlds_hidden_forms():
    task = load_problem(TINY_PROBLEM).make_task(0)

    def world(hidden):
        return PlanarPushWorld(task=task, meters_per_unit=0.001, table_xy_bounds_m=(-0.5, 0.5, -0.4, 0.4),
                               hidden=hidden)

    never = world([1])
    assert never.is_hidden(1, 0.0) and never.is_hidden(1, 1e6) and not never.is_hidden(0, 0.0)
    spans = world({0: (1.0, 2.0), 1: [(0.0, 0.5), (3.0, math.inf)]})
    assert [spans.is_hidden(0, t) for t in (0.5, 1.0, 1.5, 2.0)] == [False, True, True, False]
    assert [spans.is_hidden(1, t) for t in (0.2, 1.0, 3.0, 1e9)] == [True, False, True, True]
    with pytest.raises(ValueError, match="t_start <= t_end"):
        world({0: (2.0, 1.0)})


def test_a_block_never_seen_fails_naming_it():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    cfg = ClosedLoopConfig(first_estimate_timeout_s=1.0)
    status, loop, _, t = run_planar(task, config=cfg, hidden=[3])
    assert status.mode == "failed"
    assert "block 3 never seen" in status.reason
    assert status.pushes_sent == 0 and t < 5


def test_a_block_teleported_off_the_table_fails_naming_it():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    off = [1.0 / task.problem.units.meters_per_unit, 0.0, 0.0]  # 1 m right of the table centre
    status, loop, _, t = run_planar(task, teleport=(4.0, {1: off}))
    assert status.mode == "failed"
    assert status.reason.startswith("block 1 left the table"), status.reason
    assert 4.0 <= t < 10 and status.pushes_sent >= 1


def test_a_block_unseen_too_long_fails_naming_it():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    cfg = ClosedLoopConfig(max_unseen_s=3.0)
    status, loop, _, t = run_planar(task, config=cfg, hidden={0: (2.0, math.inf)})
    assert status.mode == "failed"
    assert status.reason.startswith("block 0 not seen for"), status.reason
    assert 5.0 <= t < 10


def test_an_estimator_that_stops_fails_the_run_instead_of_waiting_forever():
    task = load_problem(SMOKE_PROBLEM).make_task(0)
    cfg = ClosedLoopConfig(max_unseen_s=3.0, first_plan_time_s=5.0, replan_time_s=2.0)
    status, loop, _, t = run_planar(task, config=cfg, observe_until_s=3.5, max_sim_s=100.0)
    assert status.mode == "failed"
    assert status.reason.startswith("no estimate newer than the end of push"), status.reason
    assert t < 15


def test_unreachable_goals_fail_with_the_stall_reason():
    # red's goal lies in the out-of-bounds band, where no push may leave a block (the parser
    # refuses such a goal, so it is moved there after loading)
    problem = make_problem([{"name": "red", "count": 1}, {"name": "blue", "count": 1}],
                           [{"blocks": {"class": "red"}, "type": "euclidean", "points": [[16, 0, 0]],
                             "weights": [1, 1, 0], "tolerance": 0.5},
                            {"blocks": {"class": "blue"}, "type": "euclidean", "points": [[-8, 0, 0]],
                             "weights": [1, 1, 0], "tolerance": 4}],
                           initial={"poses": [[0, 5, 0], [-8, -10, 0]]})
    red = replace(problem.goal_specs[0], points=np.array([[19.5, 0.0, 0.0]]))
    problem = replace(problem, goal_specs=(red, *problem.goal_specs[1:]))
    task = problem.make_task(0)
    cfg = ClosedLoopConfig(first_plan_time_s=0.5, replan_time_s=0.3, max_iterations=300, max_stalled_replans=2,
                           max_sim_time_s=300.0)
    status, loop, final, t = run_planar(task, config=cfg, max_sim_s=400.0)
    assert status.mode == "failed"
    assert status.reason.startswith("no push found that lowers the cost"), status.reason
    assert "2 replans in a row" in status.reason and "blocks not at goal: 0 at (" in status.reason
    assert t < 300  # ended by the stall, not by the time cap
    assert Goals(task).num_at_goal(final) <= 1


def test_same_seed_and_max_iterations_give_the_same_run_twice():
    task = small_paper_problem(initial={"random": {"region": "inner"}}).make_task(5)
    cfg = ClosedLoopConfig(first_plan_time_s=60.0, replan_time_s=60.0, max_iterations=150)

    def key(loop):
        return [(r.kind, r.command.start_xy_m, r.command.direction, r.command.distance_m, r.fault)
                for r in loop.records]

    s1, l1, x1, t1 = run_planar(task, config=cfg, seed=7, noise_m=0.0003)
    s2, l2, x2, t2 = run_planar(task, config=cfg, seed=7, noise_m=0.0003)
    assert s1.mode == "solved", s1.reason
    assert key(l1) == key(l2) and len(l1.records) >= 2
    np.testing.assert_array_equal(x1, x2)
    assert (s1.replans, s1.repairs, t1) == (s2.replans, s2.repairs, t2)


# --------------------------------------------------------------------------- Replanner units
DEV = 0.5  # deviation (units) of the unit tests' replanners


def fixed_problem(poses, goals=None, **kwargs):
    """Two red and two blue blocks (4 x 4 units) at ``poses`` in a 40 x 40 workspace."""
    goals = goals or [{"blocks": {"class": "red"}, "type": "euclidean", "points": [[9, 9, 0]],
                       "weights": [1, 1, 0], "tolerance": 3},
                      {"blocks": {"class": "blue"}, "type": "euclidean", "points": [[-9, -9, 0]],
                       "weights": [1, 1, 0], "tolerance": 3}]
    return make_problem([{"name": "red", "count": 2}, {"name": "blue", "count": 2}], goals,
                        initial={"poses": [list(p) for p in poses]}, **kwargs)


POSES = [(-8, 8, 0), (8, -8, 0), (0, 10, 0), (10, 0, 0)]


def replanner(task, **settings):
    kw = dict(deviation=DEV, first_plan_time_s=30.0, replan_time_s=30.0, max_iterations=1000)
    kw.update(settings)
    r = Replanner(task, ReplanSettings(**kw), seed=3)
    r.warmup()
    return r


def test_follow_within_the_deviation():
    task = fixed_problem(POSES).make_task(0)
    r = replanner(task)
    d, mem = r.start(task.initial_state)
    assert d.kind == "replan" and d.step is not None and len(d.plan) >= 1
    assert mem.sent is d.step and mem.plan == d.plan and mem.replans == 1
    # observed exactly as predicted: the next push is the plan's next, unchanged
    d2, mem2 = r.after_push(d.step.state, mem, aborted=False)
    assert d2.kind == "follow" and d2.step is d.plan[0] and d2.plan == d.plan[1:]
    assert d2.deviation == 0.0 and mem2.replans == 1
    # a small error (within the deviation) is still followed
    seen = d2.step.state.copy()
    seen[:, 0] += 0.8 * DEV
    d3, _ = r.after_push(seen, mem2, aborted=False)
    assert d3.kind == "follow" and d3.step is d2.plan[0]
    assert d3.deviation == pytest.approx(0.8 * DEV)


def test_a_plan_that_reaches_terminal_is_progress_even_when_it_costs_more():
    # a sorting region's cost counts distance inside its tolerance, so a TERMINAL state can cost
    # more than one with blocks outside their regions; ILS keeps such a plan, and the loop must
    # not count it as a stalled replan (Sorting-100 in the planar proxy failed on exactly that)
    from types import SimpleNamespace

    task = fixed_problem(POSES).make_task(0)
    goals = Goals(task)
    d, _ = replanner(task).start(task.initial_state)
    found = (d.step,) + d.plan
    assert goals.is_terminal(found[-1].state)
    dearer = [replace(st, cost=goals.cost(task.initial_state) + 100.0) for st in found]
    r = replanner(task, max_stalled_replans=1)
    r.planner.plan = lambda *a, **k: SimpleNamespace(steps=dearer)
    d2, mem2 = r.start(task.initial_state)
    assert d2.kind == "replan" and d2.step is dearer[0] and mem2.stalled == 0
    # a plan that neither lowers the cost nor ends TERMINAL is a stall (and here fails the run)
    assert not goals.is_terminal(dearer[0].state)
    r.planner.plan = lambda *a, **k: SimpleNamespace(steps=dearer[:1])
    d3, _ = r.start(task.initial_state)
    assert d3.kind == "failed" and d3.reason.startswith("no push found that lowers the cost")


@pytest.mark.parametrize("growth, budgets", [(2.0, [5.0, 2.0, 4.0, 5.0]), (1.0, [5.0, 1.0, 1.0, 1.0])])
def test_replans_after_a_stall_get_a_growing_budget_up_to_the_first_plans(growth, budgets):
    from types import SimpleNamespace

    task = fixed_problem(POSES).make_task(0)
    d, _ = replanner(task).start(task.initial_state)
    worse = [replace(d.step, cost=Goals(task).cost(task.initial_state) + 1.0)]  # no progress, not TERMINAL
    seen = []

    def plan(*args, time_limit_s=None, **kwargs):
        seen.append(time_limit_s)
        return SimpleNamespace(steps=worse)

    r = replanner(task, first_plan_time_s=5.0, replan_time_s=1.0, max_stalled_replans=4, stall_budget_growth=growth)
    r.planner.plan = plan
    d, mem = r.start(task.initial_state)
    while d.kind != "failed":
        d, mem = r.after_push(task.initial_state, mem, aborted=False)
    assert seen == budgets and d.stalled == 4
    with pytest.raises(ValueError, match="stall_budget_growth"):
        ReplanSettings(stall_budget_growth=0.5)
    from rearrange_drake.robot.closed_loop_config import closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    assert closed_loop_errors(ClosedLoopConfig(stall_budget_growth=0.5)) == [
        ("stall_budget_growth", "must be a number >= 1, got 0.5")]
    problem = task.problem
    settings = replan_settings(ClosedLoopConfig(), meters_per_unit=problem.units.meters_per_unit, problem=problem,
                               table_xy_bounds_m=table_bounds_m(problem))
    assert settings.stall_budget_growth == 2.0 and settings.max_stalled_replans == 5  # the closed loop's defaults


def test_replans_after_a_stall_use_the_stall_algorithm_until_one_gets_somewhere():
    from types import SimpleNamespace

    from rearrange_drake.robot.closed_loop_config import closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    d, _ = replanner(task).start(task.initial_state)
    found = (d.step,) + d.plan  # a plan that gets somewhere
    worse = [replace(d.step, cost=Goals(task).cost(task.initial_state) + 1.0)]  # no progress, not TERMINAL
    r = replanner(task, algorithm="egreedy", stall_algorithm="ils", max_stalled_replans=5)
    assert (r.planner.algorithm, r.stall_planner.algorithm) == ("egreedy", "ils")
    calls = []
    answers = {"egreedy": [worse, found], "ils": [worse, found]}

    def planned_by(name):
        def plan(*args, **kwargs):
            calls.append(name)
            return SimpleNamespace(steps=answers[name].pop(0))
        return plan

    r.planner.plan, r.stall_planner.plan = planned_by("egreedy"), planned_by("ils")
    d, mem = r.start(task.initial_state)  # egreedy stalls: the least bad push is sent
    assert d.kind == "replan" and mem.stalled == 1 and mem.algorithm == "egreedy"
    d, mem = r.after_push(task.initial_state, mem, aborted=False)  # ILS, stalls again
    assert mem.stalled == 2 and mem.algorithm == "ils"
    d, mem = r.after_push(task.initial_state, mem, aborted=False)  # ILS gets somewhere
    assert mem.stalled == 0 and d.step is found[0] and mem.algorithm == "ils"
    # its plan followed: the pushes say ILS planned them
    d, mem = r.after_push(found[0].state, mem, aborted=False)
    assert d.kind == "follow" and d.step is found[1] and mem.algorithm == "ils"
    d, mem = r.after_push(task.initial_state, replace(mem, plan=()), aborted=False)  # back to egreedy
    assert calls == ["egreedy", "ils", "ils", "egreedy"] and mem.algorithm == "egreedy"
    # unset: the replans after a stall use the loop's own algorithm
    plain = replanner(task, algorithm="egreedy")
    assert plain.stall_planner is plain.planner
    with pytest.raises(ValueError, match="stall_algorithm"):
        ReplanSettings(stall_algorithm="annealing")
    assert closed_loop_errors(ClosedLoopConfig(stall_algorithm="annealing")) == [
        ("stall_algorithm", "must be one of ils, egreedy (or unset), got 'annealing'")]
    problem = task.problem
    settings = replan_settings(ClosedLoopConfig(algorithm="egreedy", stall_algorithm="ils"),
                               meters_per_unit=problem.units.meters_per_unit, problem=problem,
                               table_xy_bounds_m=table_bounds_m(problem))
    assert (settings.algorithm, settings.stall_algorithm) == ("egreedy", "ils")


@pytest.mark.parametrize("repair", [True, False])
def test_a_diverged_state_is_repaired_or_replanned(repair):
    # plans kept as found: a shortened plan has no slack left for the nudge below to leave it
    # repairable (that trade is measured in benchmarks/plan_length.md)
    task = fixed_problem(POSES, planner={"shorten_time_s": 0}).make_task(0)
    goals = Goals(task)
    r = replanner(task, repair=repair)
    d, mem = r.start(task.initial_state)
    assert goals.is_terminal(d.plan[-1].state)
    # the pushed block went further than predicted
    seen = d.step.state.copy()
    seen[int(d.step.push.block), :2] += (3 * DEV, 0.0)
    d1, mem1 = r.after_push(seen, mem, aborted=False)
    assert d1.deviation == pytest.approx(3 * DEV)
    assert d1.kind in (("repair", "replan") if repair else ("replan",))
    assert d1.step.cost < goals.cost(seen)
    # the new push is rolled out from the observed state, not from the prediction
    again = r.resimulate(seen, (d1.step,))
    assert again and np.allclose(again[0].state, d1.step.state)

    # follow the plan until no push of the rest touches block 2, then nudge block 2 (it
    # stays within its goal's tolerance): the rest of the plan still solves, so it is repaired
    while mem.sent.push.block == 2 or any(st.push.block == 2 for st in mem.plan):
        d, mem = r.after_push(mem.sent.state, mem, aborted=False)
        assert d.kind == "follow"
    seen = mem.sent.state.copy()
    _, target = goals.status(seen)
    away = seen[2, :2] - target[2, :2]
    norm = float(np.hypot(*away))
    seen[2, :2] += 3 * DEV * (away / norm if norm > 1e-6 else np.array([1.0, 0.0]))
    assert goals.status(seen)[0][2]
    d2, mem2 = r.after_push(seen, mem, aborted=False)
    assert d2.deviation == pytest.approx(3 * DEV)
    if repair:
        assert d2.kind == "repair" and (mem2.repairs, mem2.replans) == (1, mem.replans)
        assert goals.is_terminal((d2.plan or (d2.step,))[-1].state)
    else:
        assert d2.kind == "replan" and mem2.replans == mem.replans + 1


def test_a_forbidden_push_is_rejected_from_near_its_state_only():
    task = fixed_problem(POSES).make_task(0)
    problem = task.problem
    x0 = task.initial_state
    far = x0.copy()
    far[0, :2] += (3 * DEV, 0)
    near = x0.copy()
    near[0, :2] += (0.5 * DEV, 0)
    r = replanner(task)

    def plan(forbidden=()):
        return r.planner.plan(x0, rng=np.random.default_rng(11), max_iterations=100, time_limit_s=30,
                              forbidden=forbidden)

    p0 = plan().steps[0].push

    def forbid(state, push=p0):
        return Forbidden(state, (push.start[0], push.start[1]), push.direction, DEV, 0.2)

    assert forbid(x0).matches(task, x0, p0) and forbid(near).matches(task, x0, p0)
    assert not forbid(far).matches(task, x0, p0)
    # the same push is the one within half a block side and 10 degrees
    half = 0.5 * float(problem.block_sizes.min())
    shifted = replace(p0, start=(p0.start[0] + 1.1 * half, p0.start[1], p0.start[2]))
    turn = math.radians(15)
    c, s = math.cos(turn), math.sin(turn)
    turned = replace(p0, direction=(c * p0.direction[0] - s * p0.direction[1],
                                    s * p0.direction[0] + c * p0.direction[1]))
    assert not forbid(x0).matches(task, x0, shifted) and not forbid(x0).matches(task, x0, turned)

    for f in (forbid(x0), forbid(near)):  # from (near) its state: never the first push
        steps = plan([f]).steps
        assert steps and not f.matches(task, x0, steps[0].push)
    assert plan([forbid(far)]).steps[0].push == p0  # elsewhere: no effect

    # through the replanner: the aborted push is forbidden from the observed state
    d, mem = r.start(x0)
    d2, mem2 = r.after_push(x0, mem, aborted=True)
    assert len(d2.forbidden) == 1 and d2.forbidden == mem2.forbidden
    assert d2.forbidden[0].matches(task, x0, d.step.push)
    assert d2.kind in ("repair", "replan") and not d2.forbidden[0].matches(task, x0, d2.step.push)
    # once the world has left that state, the forbidden push is forgotten
    d3, _ = r.after_push(far, mem2, aborted=False)
    assert d3.forbidden == ()


def test_an_aborted_push_is_not_sent_again_through_the_rest_of_the_plan():
    # the rest of the plan starts with the very push that was aborted (as when the plan holds
    # two pushes from the same spot): neither a repair nor the replan's warm start may send it
    from rearrange_drake.core.planning.replanning import LoopMemory

    task = fixed_problem(POSES).make_task(0)
    x0 = task.initial_state
    r = replanner(task)
    d, _ = r.start(x0)
    mem = LoopMemory(plan=(d.step,) + d.plan, sent=d.step, replans=1, planned_once=True)
    d2, mem2 = r.after_push(x0, mem, aborted=True)
    assert d2.kind in ("repair", "replan")
    assert not mem2.forbidden[0].matches(task, x0, d2.step.push)


def _plan_lowers_cost(task, x, **settings):
    r = replanner(task, **settings)
    d, mem = r.start(x)
    assert d.kind == "replan", d.reason
    steps = (d.step,) + d.plan
    assert steps and steps[-1].cost < Goals(task).cost(x) - 1e-9
    return steps


def test_plans_from_neighbours_overlapping_a_little():
    task = fixed_problem(POSES).make_task(0)
    x = task.initial_state.copy()
    x[2, :2] = x[0, :2] + (4.0 - 0.004, 0.0)  # block 2 overlaps block 0 by 0.004 units
    _plan_lowers_cost(task, x)


def test_plans_from_a_block_in_the_out_of_bounds_band():
    task = fixed_problem(POSES).make_task(0)
    x = task.initial_state.copy()
    x[3, :2] = (18.8, 0.0)  # the inner region ends at 18, the workspace at 20
    _plan_lowers_cost(task, x)


def test_brings_back_a_block_past_the_workspace_edge_with_a_wider_pusher_region():
    task = fixed_problem(POSES).make_task(0)
    x = task.initial_state.copy()
    x[3, :2] = (21.0, 0.0)  # its centre past the workspace's edge (x = 20)
    steps = _plan_lowers_cost(task, x, pusher_bounds=(-26.0, 26.0, -26.0, 26.0))
    assert any(st.push.block == 3 for st in steps)
    assert steps[-1].state[3, 0] < 21.0 - 1.0


def test_the_goal_margin_keeps_a_state_at_the_tolerance_edge_from_counting_as_solved():
    from rearrange_drake.core.planning.replanning import tightened

    # the red blocks (ids 0, 1) 2.9 units from their goal (tolerance 3), the blue ones 2.5
    poses = [(9 + 2.9, 9, 0), (9 - 2.9, 9, 0), (-9 + 2.5, -9, 0), (-9 - 2.5, -9, 0)]
    task = fixed_problem(poses).make_task(0)
    x = np.asarray(task.initial_state)
    assert Goals(task).is_terminal(x)
    tight = tightened(task, 0.5)
    assert [g.tolerance for g in tight.goals] == [2.5, 2.5]
    assert [g.tolerance for g in tightened(task, 10.0).goals] == [1.5, 1.5]  # at most half off
    assert tightened(task, 0.0) is task
    assert replanner(task).start(x)[0].kind == "solved"
    d, _ = replanner(task, goal_margin=0.5).start(x)
    assert d.kind in ("replan", "repair") and d.step is not None  # pushes them further in


def test_a_terminal_observation_is_confirmed_before_the_run_counts_as_solved():
    # block 0 lies 0.04 units (0.25 mm, about one noise sigma) outside its tightened tolerance:
    # one noisy frame in a few sees it inside; the average of a second of frames does not
    margin = ClosedLoopConfig().goal_margin_m / 0.00635
    edge = 3.0 - margin + 0.04
    poses = [(9 + edge, 9, 0), (9 - 2.0, 9, 0), (-9 + 2.0, -9, 0), (-9 - 2.0, -9, 0)]
    task = fixed_problem(poses).make_task(0)
    assert not Goals(task).is_terminal(task.initial_state)
    fast = dict(first_plan_time_s=30.0, replan_time_s=30.0, max_iterations=200)
    false_solved, unconfirmed = 0, 0
    for seed in range(12):
        status, _, final, _ = run_planar(task, config=ClosedLoopConfig(confirm_s=0.0, **fast), seed=seed,
                                         noise_m=0.0003, max_sim_s=60.0)
        false_solved += status.mode == "solved" and not Goals(task).is_terminal(final)
        status, _, final, _ = run_planar(task, config=ClosedLoopConfig(**fast), seed=seed, noise_m=0.0003,
                                         max_sim_s=60.0)
        assert status.mode == "solved", status.reason
        assert Goals(task).is_terminal(final), f"seed {seed}: solved in the observation only"
        unconfirmed += status.unconfirmed
    assert false_solved >= 1  # without confirming, a single frame ends some runs too early
    assert unconfirmed >= 1  # the mechanism did act


def test_averaging_the_estimates_after_each_push_cuts_the_observation_noise():
    # the world executes on the planner's own surrogate, so an observation's error against the
    # prediction is the observation noise alone (1 mm per frame, a frame every 0.1 s)
    task = small_paper_problem().make_task(0)
    # head_turn_cost_m_per_rad None: two single runs are compared, and the default's choice of a
    # replan's head changes the observe-0 run's replan and so its error median (2.3 against 3.3 mm
    # at seed 0), not what averaging does to the noise
    fast = dict(first_plan_time_s=30.0, replan_time_s=30.0, max_iterations=200, deviation_m=math.inf,
                head_turn_cost_m_per_rad=None)
    errors, per_push_s = {}, {}
    for observe_s in (0.0, 1.0):
        status, loop, final, sim_s = run_planar(task, config=ClosedLoopConfig(observe_s=observe_s, **fast),
                                                noise_m=0.001, max_sim_s=300.0)
        done = [r for r in loop.records if r.finished]
        assert status.mode == "solved" and Goals(task).is_terminal(final), status.reason
        errors[observe_s] = float(np.median([r.error_mean_m for r in done[1:]]))
        per_push_s[observe_s] = float(np.median([b.t_sent_s - a.t_end_s for a, b in zip(done, done[1:])]))
    assert errors[1.0] < 0.6 * errors[0.0], errors  # about 1/sqrt(10) of it
    assert per_push_s[1.0] >= per_push_s[0.0] + 0.95  # what it costs: the averaging window


def test_a_cube_rolled_onto_a_side_or_upside_down_is_listed_as_not_flat():
    from rearrange_drake.robot.execution import add_heights_tilts

    # a cube on a side has tilt 0 and (with the 0.1 mm collision trim) its frame 0.05 mm higher:
    # only the roll tells it apart
    rows = [{"id": 0}, {"id": 1}, {"id": 2}, {"id": 3}]
    ht = np.array([[0.01265, 0.0, 0.0], [0.0127, 0.0, 90.0], [0.01265, 0.0, 180.0], [0.01265, 0.4, 0.4]])
    assert add_heights_tilts(rows, ht) == [1, 2]
    assert [r["roll_deg"] for r in rows] == [0.0, 90.0, 180.0, 0.4]
    from rearrange_drake.robot.execution import not_flat_ids

    assert not_flat_ids(ht) == [1, 2]
    assert not_flat_ids(np.array([[0.0127, 0.0], [0.0127, 30.0], [0.02, 0.0]])) == [1, 2]  # tilted; lifted


def test_replan_settings_are_checked():
    with pytest.raises(ValueError, match="deviation"):
        ReplanSettings(deviation=-1.0)
    with pytest.raises(ValueError, match="max_stalled_replans"):
        ReplanSettings(max_stalled_replans=0)
    with pytest.raises(ValueError, match="shorten_time_s"):
        ReplanSettings(shorten_time_s=-1.0)


def test_planning_budgets_count_the_clock_they_are_given():
    import time

    from rearrange_drake.core.planning.planner import Planner
    from rearrange_drake.core.planning.replanning import CLOCKS

    task = fixed_problem(POSES).make_task(0)
    ticks = []

    def clock():  # one "second" per reading: a 3 s budget allows only a few policy steps
        ticks.append(None)
        return float(len(ticks))

    result = Planner(task, clock=clock).plan(seed=0, time_limit_s=3.0)
    assert ticks and result.iterations <= 3 and result.planning_time_s >= 3.0
    assert Planner(task).plan(seed=0, time_limit_s=30.0).iterations > result.iterations
    assert CLOCKS == {"wall": time.perf_counter, "cpu": time.process_time}
    with pytest.raises(ValueError, match="clock must be one of"):
        ReplanSettings(clock="sundial")
    # the closed loop counts CPU seconds in simulation and wall seconds on hardware, unless told
    kw = dict(task=task, meters_per_unit=0.001, table_xy_bounds_m=(-0.5, 0.5, -0.4, 0.4))
    assert RearrangementPlanner(**kw).replanner.planner.clock is time.process_time
    assert RearrangementPlanner(**kw, hardware=True).replanner.planner.clock is time.perf_counter
    wall = ClosedLoopConfig(planning_clock="wall")
    assert RearrangementPlanner(**kw, config=wall).replanner.planner.clock is time.perf_counter


def test_replans_after_the_first_shorten_for_at_most_their_own_budget():
    task = fixed_problem(POSES, planner={"shorten_time_s": 7.0}).make_task(0)
    r = Replanner(task, ReplanSettings(shorten_time_s=0.25))
    assert r._params[False].shorten_time_s == 7.0  # the first plan: the problem's budget
    assert r._params[True].shorten_time_s == 0.25  # every replan after it
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    cfg = ClosedLoopConfig(replan_shorten_time_s=0.5)
    settings = replan_settings(cfg, meters_per_unit=0.00635, problem=task.problem,
                               table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.shorten_time_s == 0.5


def test_the_closed_loop_can_plan_with_more_prepush_clearance_than_the_problem():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    default = Replanner(task, ReplanSettings())
    assert default.planner.sampler.clearance == pytest.approx(0.05 * 4.0)  # 5% of the block side
    settings = replan_settings(ClosedLoopConfig(prepush_clearance_m=0.00635), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.prepush_clearance == pytest.approx(1.0)
    assert Replanner(task, settings).planner.sampler.clearance == pytest.approx(1.0)
    assert closed_loop_errors(ClosedLoopConfig(prepush_clearance_m=-1.0)) == [
        ("prepush_clearance_m", "must be >= 0, got -1.0")]


def test_the_closed_loop_can_penalise_disturbing_placed_blocks_whatever_the_problem_says():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    assert Replanner(task, ReplanSettings()).planner.policy.disturb_penalty == 0.0  # the problem's
    settings = replan_settings(ClosedLoopConfig(disturb_penalty_m=0.00635), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.disturb_penalty == pytest.approx(1.0)  # metres to the problem's units
    assert Replanner(task, settings).planner.policy.disturb_penalty == pytest.approx(1.0)
    assert replan_settings(ClosedLoopConfig(), meters_per_unit=0.00635, problem=task.problem,
                           table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0)).disturb_penalty is None
    assert closed_loop_errors(ClosedLoopConfig(disturb_penalty_m=-0.001)) == [
        ("disturb_penalty_m", "must be >= 0, got -0.001")]
    with pytest.raises(ValueError, match="disturb_penalty"):
        ReplanSettings(disturb_penalty=float("nan"))


def test_the_closed_loop_can_cap_the_greedy_push_distance_whatever_the_problem_says():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    d_g = task.problem.planner.greedy_distance
    assert Replanner(task, ReplanSettings()).planner.policy.greedy_distance == d_g  # the problem's
    settings = replan_settings(ClosedLoopConfig(greedy_distance_m=0.0127), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.greedy_distance == pytest.approx(2.0) != d_g  # metres to the problem's units
    replanner = Replanner(task, settings)
    assert replanner.planner.policy.greedy_distance == pytest.approx(2.0)

    def greedy_travels(planner):  # the distances of the greedy pushes 20 seeded steps execute
        cost = planner.engine.goals.cost(task.initial_state)
        steps = [planner.policy.step(task.initial_state, cost, 1.0, np.random.default_rng(i)) for i in range(20)]
        return [s.distance for s in steps if s is not None]

    capped, uncapped = greedy_travels(replanner.planner), greedy_travels(Replanner(task, ReplanSettings()).planner)
    assert capped and max(capped) <= 2.0 + 1e-9
    assert max(uncapped) > 2.0  # the same steps travel further without the cap
    for bad in (0.0, -0.01, float("nan")):
        assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(greedy_distance_m=bad))] == ["greedy_distance_m"]
    with pytest.raises(ValueError, match="greedy_distance"):
        ReplanSettings(greedy_distance=0.0)


def test_the_closed_loop_can_sample_several_random_pushes_whatever_the_problem_says():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    assert Replanner(task, ReplanSettings()).planner.policy.random_candidates == 1  # the problem's
    settings = replan_settings(ClosedLoopConfig(random_candidates=16), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.random_candidates == 16  # a count: no unit conversion
    assert Replanner(task, settings).planner.policy.random_candidates == 16
    assert replan_settings(ClosedLoopConfig(), meters_per_unit=0.00635, problem=task.problem,
                           table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0)).random_candidates is None
    for bad in (0, 2.5, 1000):
        assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(random_candidates=bad))] == ["random_candidates"]
    with pytest.raises(ValueError, match="random_candidates"):
        ReplanSettings(random_candidates=0)


def test_the_closed_loop_can_send_the_gentlest_of_several_random_pushes_and_only_that_one():
    from rearrange_drake.robot.closed_loop_config import closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    settings = replan_settings(ClosedLoopConfig(head_random_candidates=16), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.head_random_candidates == 16 and settings.random_candidates is None
    replanner = Replanner(task, replace(settings, first_plan_time_s=1.0, max_iterations=200))
    assert replanner.planner.policy.random_candidates == 1  # the search's own random pushes: the problem's
    seen = record_plan_calls(replanner, "head_random_candidates")
    decision, _ = replanner.start(task.initial_state)
    assert decision.kind == "replan"
    assert seen == [16]
    assert ReplanSettings().head_random_candidates is None
    for bad in (0, 2.5, 1000):
        assert [f for f, _ in closed_loop_errors(ClosedLoopConfig(head_random_candidates=bad))] == [
            "head_random_candidates"]
    with pytest.raises(ValueError, match="head_random_candidates"):
        ReplanSettings(head_random_candidates=0)


def test_the_closed_loop_clears_letters_holes_unless_told_to_follow_the_problem():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    assert task.problem.planner.clear_holes is False
    assert Replanner(task, ReplanSettings()).planner.sampler.holes is False  # the problem's

    def settings(**kw):
        return replan_settings(ClosedLoopConfig(**kw), meters_per_unit=0.00635, problem=task.problem,
                               table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))

    assert settings().clear_holes is True  # the closed loop's default
    assert Replanner(task, settings()).planner.sampler.holes is True
    assert Replanner(task, settings(clear_holes=None)).planner.sampler.holes is False
    assert Replanner(task, settings(clear_holes=False)).planner.sampler.holes is False
    assert closed_loop_errors(ClosedLoopConfig(clear_holes="yes")) == [
        ("clear_holes", "must be true or false, got 'yes' (or unset)")]
    with pytest.raises(ValueError, match="clear_holes"):
        ReplanSettings(clear_holes=1.5)
    # every planner override is checked by the problem files' own rule
    with pytest.raises(ValueError, match="push_offsets must be one of full, centre"):
        ReplanSettings(push_offsets="corner")
    with pytest.raises(ValueError, match="prepush_clearance must be a number >= 0"):
        ReplanSettings(prepush_clearance=-1.0)


def test_the_closed_loop_can_sample_centred_pushes_whatever_the_problem_says():
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig, closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = fixed_problem(POSES).make_task(0)
    assert task.problem.planner.push_offsets == "full"
    assert not Replanner(task, ReplanSettings()).planner.sampler.centred
    settings = replan_settings(ClosedLoopConfig(push_offsets="centre"), meters_per_unit=0.00635,
                               problem=task.problem, table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.push_offsets == "centre"
    assert Replanner(task, settings).planner.sampler.centred
    assert closed_loop_errors(ClosedLoopConfig(push_offsets="corner")) == [
        ("push_offsets", "must be one of full, centre, got 'corner' (or unset)")]


# --------------------------------------------------------------------------- the Drake diagram
def _port_names(system, kind):
    n = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return {get(i).get_name() for i in range(n)}


def test_the_diagram_builds_in_simulation_in_hardware_mode_and_with_a_plan():
    from pydrake.lcm import DrakeLcm

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.systems.plan_player import PlanPlayer

    scenario = LoadScenario(filename="tiny")
    sim = MakeRearrangementDiagram(scenario)
    names = {s.get_name() for s in sim.GetSystems()}
    assert {"station", "planner", "push_controller"} <= names and "meshcat_visualizer" not in names
    assert isinstance(sim.GetSubsystemByName("planner"), RearrangementPlanner)
    assert _port_names(sim, "output") == {"planner_status", "push_command", "push_status", "block_poses"}
    assert _port_names(sim, "input") == set()

    hw = MakeRearrangementDiagram(scenario, hardware=True, lcm=DrakeLcm("memq://"))
    assert _port_names(hw, "input") == {"estimated_poses"}
    assert _port_names(hw, "output") == {"planner_status", "push_command", "push_status"}
    assert "plant" not in {s.get_name() for s in hw.GetSubsystemByName("station").GetSystems()}
    # unset, the estimates are averaged over half a second after each push on hardware only
    from rearrange_drake.robot.closed_loop_config import HARDWARE_OBSERVE_S

    assert scenario.closed_loop.observe_s is None and HARDWARE_OBSERVE_S == 0.5
    assert sim.GetSubsystemByName("planner").observe_s == 0.0
    assert hw.GetSubsystemByName("planner").observe_s == HARDWARE_OBSERVE_S
    scenario.closed_loop.observe_s = 0.2
    assert MakeRearrangementDiagram(scenario, hardware=True, lcm=DrakeLcm("memq://")).GetSubsystemByName(
        "planner").observe_s == 0.2
    scenario.closed_loop.observe_s = None

    task = load_problem(TINY_PROBLEM).make_task(0)
    steps = RearrangementPlanner(task=task, meters_per_unit=0.001, table_xy_bounds_m=(-0.5, 0.5, -0.4, 0.4),
                                 seed=0).replanner.planner.plan(seed=0, max_iterations=200, time_limit_s=30).steps
    plan = {"pushes": [dict(st.to_json(), state=st.state.tolist()) for st in steps]}
    replay = MakeRearrangementDiagram(scenario, plan=plan)
    player = replay.GetSubsystemByName("planner")
    assert isinstance(player, PlanPlayer) and len(player.steps) == len(steps) >= 1
    np.testing.assert_allclose(player.steps[0].state, steps[0].state)


def test_with_apriltags_the_simulated_diagram_estimates_only_between_pushes():
    from pydrake.common.value import AbstractValue

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.systems.estimation_gate import EstimationGate
    from rearrange_drake.robot.systems.push_controller import PushStatus

    gate = EstimationGate()
    ctx = gate.CreateDefaultContext()
    out = gate.GetOutputPort("estimation_enabled")
    assert out.Eval(ctx)[0] == 1.0  # unconnected: on
    for mode, enabled in (("idle", 1.0), ("busy", 0.0), ("done", 1.0), ("aborted", 1.0)):
        gate.GetInputPort("push_status").FixValue(ctx, AbstractValue.Make(PushStatus(mode=mode)))
        assert out.Eval(ctx)[0] == enabled, mode

    scenario = LoadScenario(filename="tiny")
    assert "estimation_gate" not in {s.get_name() for s in MakeRearrangementDiagram(scenario).GetSystems()}
    scenario.estimator = "apriltag"
    diagram = MakeRearrangementDiagram(scenario)
    assert "estimation_gate" in {s.get_name() for s in diagram.GetSystems()}
    station = diagram.GetSubsystemByName("station")
    assert "estimation_enabled" in _port_names(station, "input")
    assert _port_names(diagram, "input") == set()  # connected inside, to the gate
    scenario.closed_loop.estimate_while_pushing = True
    assert "estimation_gate" not in {s.get_name() for s in MakeRearrangementDiagram(scenario).GetSystems()}


def test_the_diagram_rejects_a_bad_closed_loop_setting():
    from rearrange_drake.core.errors import InputError
    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.scenario import LoadScenario

    scenario = LoadScenario(filename="tiny")
    scenario.closed_loop.replan_time_s = 0.0
    with pytest.raises(InputError, match="closed_loop.replan_time_s"):
        MakeRearrangementDiagram(scenario)


def _closed_loop_in_drake(estimator, max_sim_s=60.0):
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.execution import SimulateRearrangement, run_report
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    scenario = LoadScenario(filename="tiny")
    scenario.estimator = estimator
    spec = ResolveStationSpec(scenario)
    diagram = MakeRearrangementDiagram(scenario, spec=spec)
    diagram.GetSubsystemByName("planner").warmup()
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    seen = []
    outcome = SimulateRearrangement(diagram, simulator, max_sim_s=max_sim_s,
                                    on_push=lambda loop: seen.append(sum(r.finished for r in loop.records)))
    return spec, outcome, seen, run_report(spec, outcome, header={"test": estimator})


@pytest.mark.parametrize("estimator", ["ground_truth", "apriltag"])
def test_a_short_closed_loop_in_drake_solves_the_tiny_scenario(estimator):
    spec, outcome, seen, log = _closed_loop_in_drake(estimator)
    st = outcome.status
    assert st.mode == "solved", st.reason
    assert not outcome.interrupted and outcome.sim_time_s < 60
    final = spec.to_problem(outcome.final_poses_m)
    assert Goals(spec.task).is_terminal(final)
    records = outcome.loop.records
    assert 1 <= st.pushes_sent == len(records) <= 12 and st.pushes_aborted == 0
    assert seen == sorted(seen) and seen[-1] == len(records)  # one callback per finished push
    assert all(r.finished and r.fault == "" for r in records)
    # the arm did about what the surrogate predicted
    assert max(r.error_max_m for r in records) < 0.01
    assert log["mode"] == "solved" and log["final_source"] == "ground_truth"
    assert log["final_objects_at_goal"] == 2 and [b["id"] for b in log["blocks"]] == [0, 1]
    assert all(b["at_goal"] and b["position_error_mm"] <= 35.0 for b in log["blocks"])
    # the true heights and tilts: both blocks lie flat on the table (half of a 25.4 mm cube up)
    assert all(abs(b["height_m"] - 0.0127) < 0.002 and b["tilt_deg"] < 2.0 for b in log["blocks"])
    assert log["blocks_not_flat"] == []


def test_a_greedy_head_starts_plans_with_a_greedy_push():
    from rearrange_drake.core.planning import Planner
    from rearrange_drake.robot.closed_loop_config import closed_loop_errors
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    task = load_problem("sorting-24").make_task(0)
    planner = Planner(task)

    def heads(algorithm, k):
        planner.algorithm = algorithm
        out = []
        for seed in range(10):
            r = planner.plan(rng=np.random.default_rng([seed, 1]), time_limit_s=None, max_iterations=150,
                             greedy_head_steps=k)
            out.append(r.steps[0].push.greedy)
        return out

    # the paper's annealing draws a random first push now and then (about 0.36 per plan)
    assert not all(heads("ils", 0))
    assert all(heads("ils", 3)) and all(heads("egreedy", 3))
    with pytest.raises(ValueError, match="greedy_head_steps"):
        planner.plan(greedy_head_steps=-1)
    with pytest.raises(ValueError, match="greedy_head_steps"):
        ReplanSettings(greedy_head_steps=-2)
    cfg = ClosedLoopConfig(greedy_head_steps=2)
    settings = replan_settings(cfg, meters_per_unit=0.00635, problem=task.problem,
                               table_xy_bounds_m=(-1.0, 1.0, -1.0, 1.0))
    assert settings.greedy_head_steps == 2
    assert closed_loop_errors(ClosedLoopConfig(greedy_head_steps=-1)) == [
        ("greedy_head_steps", "must be an integer >= 0, got -1")]


def test_a_greedy_headed_warm_start_drops_the_leading_random_pushes():
    task = load_problem("sorting-24").make_task(1)
    r = Replanner(task, ReplanSettings(greedy_head_steps=3))
    plan = r.planner.plan(seed=1, time_limit_s=None, max_iterations=400).steps
    k = next(i for i, st in enumerate(plan) if not st.push.greedy)
    x = task.initial_state if k == 0 else plan[k - 1].state
    rest = plan[k:]  # starts with a random push
    out = r._greedy_headed(x, rest)
    assert out and out[0].push.greedy
    # what is left is rolled out again from x, push by push
    again = r.resimulate(x, out)
    assert len(again) == len(out) and np.allclose(again[-1].state, out[-1].state)
    assert r._greedy_headed(x, [st for st in rest if not st.push.greedy]) == []


def test_a_random_push_the_plan_reaches_is_replanned_not_sent():
    from rearrange_drake.core.planning.replanning import LoopMemory

    task = load_problem("sorting-24").make_task(1)
    plan = Replanner(task).planner.plan(seed=1, time_limit_s=None, max_iterations=400).steps
    k = next(i for i, st in enumerate(plan) if i > 0 and not st.push.greedy)
    # the world did exactly what the plan predicted up to push k - 1; push k is random
    mem = LoopMemory(plan=tuple(plan[k:]), sent=plan[k - 1], planned_once=True, replans=1)
    observed = plan[k - 1].state
    follow = Replanner(task, ReplanSettings(greedy_head_steps=3, replan_time_s=1.0, max_iterations=300))
    d, _ = follow.after_push(observed, mem, aborted=False)
    assert d.kind == "follow" and d.step is plan[k] and not d.step.push.greedy
    last_resort = Replanner(task, ReplanSettings(greedy_head_steps=3, replan_time_s=1.0, max_iterations=300,
                                                 replan_at_random=True))
    d, mem2 = last_resort.after_push(observed, mem, aborted=False)
    assert d.kind == "replan" and mem2.replans == 2
    # a greedy push sampled from the observed state lowers the cost, so the one sent is greedy
    goals = last_resort.goals
    assert d.step.push.greedy and d.step.cost < goals.cost(observed)
    # a repair that would start with the random push is not taken either
    nudged = observed.copy()
    nudged[int(plan[k - 1].push.block), 0] += 3.0  # diverged: beyond the 2-unit deviation
    d, _ = last_resort.after_push(nudged, mem, aborted=False)
    assert d.kind == "replan" and d.step.push.greedy
    cfg = ClosedLoopConfig()
    assert cfg.replan_at_random is True
    from rearrange_drake.robot.closed_loop_config import closed_loop_errors
    assert closed_loop_errors(ClosedLoopConfig(replan_at_random="yes")) == [
        ("replan_at_random", "must be true or false, got 'yes'")]
