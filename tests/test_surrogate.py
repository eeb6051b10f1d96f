"""Physics invariants of the quasi-static surrogate and the object-centric sampler."""

import math

import numpy as np
import pytest

from conftest import make_problem
from rearrange_drake.core.geometry import boxes_overlap, max_overlap
from rearrange_drake.core.planning.actions import PushSampler
from rearrange_drake.core.problem_file import load_problem
from rearrange_drake.core.surrogate import QuasiStaticEngine

OVERLAP_TOL = 0.02  # length units (4-unit blocks): 0.5% of a side


def single_goal(n=1):
    return [{"blocks": "all", "type": "euclidean", "points": [[15, 15, 0]], "weights": [1, 1, 0],
             "tolerance": 1}]


def engine_for(poses, block_region="workspace", **kw):
    """An engine for a few blocks; physics tests let blocks use the whole workspace."""
    p = make_problem([{"name": "a", "count": len(poses)}], single_goal(), initial={"poses": poses}, **kw)
    t = p.make_task(0)
    return QuasiStaticEngine(t, block_region=block_region), t.initial_state


@pytest.fixture(scope="module")
def packed():
    """Singulate-33 (packing factor 0.41) and 60 sampled pushes from its initial state."""
    task = load_problem("singulate-33").make_task(3)
    eng = QuasiStaticEngine(task)
    sampler = PushSampler(task.problem)
    rng = np.random.default_rng(7)
    at_goal, target = eng.goals.status(task.initial_state)
    pushes = []
    while len(pushes) < 60:
        push = sampler.sample(task.initial_state, np.zeros(33, bool), target, rng, greedy=len(pushes) % 2 == 0,
                              greedy_distance=20, random_distance=8)
        if push is not None:
            pushes.append(push)
    return task, eng, pushes


def test_push_that_misses_moves_nothing():
    eng, s = engine_for([[0, 0, 0], [8, 0, 0.3]])
    r = eng.push(s, (-10, 10), (1, 0), 20, greedy=False)
    assert r.status == 0 and r.distance == pytest.approx(20)
    np.testing.assert_array_equal(r.state, s)


def test_straight_centred_push_translates_without_rotation():
    eng, s = engine_for([[0, 0, 0]])
    start_x = -2 - 0.25 - 0.5  # half block, half pusher thickness, 0.5 gap
    r = eng.push(s, (start_x, 0), (1, 0), 10.5, greedy=False)
    assert r.state[0, 0] == pytest.approx(10.0, abs=0.05)
    assert r.state[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert r.state[0, 2] == pytest.approx(0.0, abs=1e-9)


def test_push_propagates_through_a_chain():
    eng, s = engine_for([[0, 0, 0], [4.2, 0, 0], [8.4, 0, 0]])
    r = eng.push(s, (-2.5, 0), (1, 0), 10.25, greedy=False)
    moved = r.state[:, 0] - s[:, 0]
    assert np.all(moved > 9.0), moved  # every block in the row moved with the pusher
    assert max_overlap(r.state, eng.sizes) < OVERLAP_TOL


def test_off_centre_push_turns_the_block():
    eng, s = engine_for([[0, 0, 0]])
    r = eng.push(s, (-2.5, 1.8), (1, 0), 6, greedy=False)  # fence covers only the block's upper edge
    assert r.state[0, 0] > 1.0
    assert r.state[0, 2] < -0.05  # pushed above its centre: turns clockwise


def test_fence_aligns_a_tilted_block():
    eng, s = engine_for([[0, 0, math.radians(8)]], pusher={"shape": "fence", "length": 6, "thickness": 0.5})
    r = eng.push(s, (-3, 0), (1, 0), 8, greedy=False)
    wrapped = (r.state[0, 2] + math.pi / 4) % (math.pi / 2) - math.pi / 4
    assert abs(wrapped) < math.radians(1.5)  # two-point contact: the face lies flat on the fence


def test_invariants_on_a_packed_scene(packed):
    task, eng, pushes = packed
    s = task.initial_state
    sizes = task.problem.block_sizes
    valid = 0
    for p in pushes:
        r = eng.push(s, p.start, p.direction, p.max_distance, greedy=p.greedy)
        if not r.valid:
            continue
        valid += 1
        v = np.array(p.direction)
        disp = r.state[:, :2] - s[:, :2]
        assert np.all(disp @ v >= -1e-9), "a block moved against the push"
        assert max_overlap(r.state, sizes) < OVERLAP_TOL
        assert 0.0 <= r.distance <= p.max_distance + 1e-9
        assert r.cost == pytest.approx(eng.goals.cost(r.state), rel=1e-9)
        # nothing moves after a push ends: a zero-length push changes nothing
        again = eng.push(r.state, p.start, p.direction, 0.0, greedy=False)
        np.testing.assert_allclose(again.state, r.state, atol=1e-6)
    assert valid >= 40


def test_greedy_stops_at_the_cost_minimum_along_the_push(packed):
    task, eng, pushes = packed
    s = task.initial_state
    c0 = eng.goals.cost(s)
    checked = 0
    for p in [q for q in pushes if q.greedy][:8]:
        g = eng.push(s, p.start, p.direction, p.max_distance, greedy=True)
        assert g.cost <= c0 + 1e-9
        # the same push run to a grid of fixed distances never does better than the steered one
        costs = [eng.push(s, p.start, p.direction, d, greedy=False).cost for d in np.linspace(0.5, p.max_distance, 20)]
        assert g.cost <= min(costs) + 0.02 * len(s)
        if g.distance > 0:
            checked += 1
            full = eng.push(s, p.start, p.direction, g.distance, greedy=False)
            assert full.cost == pytest.approx(g.cost, abs=0.05)
    assert checked >= 2


def test_determinism_and_batch_agree_with_single(packed):
    task, eng, pushes = packed
    s = task.initial_state
    starts = np.array([p.start[:2] for p in pushes])
    dirs = np.array([p.direction for p in pushes])
    dists = np.array([p.max_distance for p in pushes])
    greedy = np.array([p.greedy for p in pushes])
    b1 = eng.push_batch(s, starts, dirs, dists, greedy)
    b2 = eng.push_batch(s, starts, dirs, dists, greedy)
    np.testing.assert_array_equal(b1.states, b2.states)
    for i, p in enumerate(pushes):
        r = eng.push(s, p.start, p.direction, p.max_distance, greedy=p.greedy)
        np.testing.assert_array_equal(r.state, b1.states[i])
        assert r.cost == b1.cost[i] and r.distance == b1.distance[i] and r.status == b1.status[i]


def test_start_in_collision_and_out_of_bounds():
    eng, s = engine_for([[0, 0, 0], [14, 0, 0]])
    r = eng.push(s, (0, 0), (1, 0), 5, greedy=False)
    assert r.status == 1 and not r.valid
    np.testing.assert_array_equal(r.state, s)
    # pushing the right block towards the wall: a random push that would carry it out is invalid
    r = eng.push(s, (11.5, 0), (1, 0), 10, greedy=False)
    assert r.status == 2 and not r.valid
    np.testing.assert_array_equal(r.state, s)


def test_sampled_prepush_poses_are_collision_free_and_hit_their_block(packed):
    task, eng, pushes = packed
    s = task.initial_state
    sizes = task.problem.block_sizes
    pusher = task.problem.pusher
    for p in pushes:
        pose = np.array(p.start)
        for j in range(len(s)):
            assert not boxes_overlap(pose, (pusher.thickness, pusher.length), s[j], sizes[j], 1e-9)
        # the swept pusher reaches the target: its lateral span overlaps the block's, block ahead
        v = np.array(p.direction)
        lat = np.array([-v[1], v[0]])
        rel = s[p.block, :2] - pose[:2]
        half_extent_lat = 2 * (abs(math.cos(s[p.block, 2]) * lat[0] + math.sin(s[p.block, 2]) * lat[1])
                               + abs(-math.sin(s[p.block, 2]) * lat[0] + math.cos(s[p.block, 2]) * lat[1]))
        assert abs(rel @ lat) < half_extent_lat + pusher.length / 2
        assert rel @ v > 0
        # and a long enough push of it actually moves the target block
        r = eng.push(s, p.start, p.direction, rel @ v + 4.0, greedy=False)
        if r.valid:
            assert np.hypot(*(r.state[p.block, :2] - s[p.block, :2])) > 1e-3


def test_centred_offsets_put_the_pusher_face_across_the_block_centre_line():
    """push_offsets: centre samples only pushes whose face spans the target's centre line (less the
    hit margin); the paper's full range also meets blocks on a corner."""
    task = load_problem("singulate-33").make_task(3)
    s = task.initial_state
    half_length = task.problem.pusher.length / 2
    offsets = {}
    for mode in ("full", "centre"):
        sampler = PushSampler(task.problem, offsets=mode)
        rng = np.random.default_rng(7)
        out = []
        while len(out) < 200:
            p = sampler.sample(s, np.zeros(33, bool), s, rng, greedy=False, greedy_distance=20, random_distance=8)
            if p is not None:
                v = np.array(p.direction)
                out.append(abs((s[p.block, :2] - np.array(p.start[:2])) @ np.array([-v[1], v[0]])))
        offsets[mode] = np.array(out)
    assert offsets["centre"].max() <= half_length - sampler.hit_margin + 1e-9
    assert (offsets["full"] > half_length).mean() > 0.2
    with pytest.raises(ValueError, match="offsets must be one of full, centre"):
        PushSampler(task.problem, offsets="middle")


@pytest.mark.parametrize("engine_name", ["quasistatic", "box2d"])
def test_block_region_inner_keeps_blocks_out_of_the_band_but_not_the_pusher(engine_name):
    from rearrange_drake.core.surrogate.registry import make_engine

    # 40 x 40 workspace, band 2: the inner region ends at x = 18. A block at x = 14 (right face 16)
    p = make_problem([{"name": "a", "count": 1}], single_goal(), initial={"poses": [[14, 0, 0]]})
    t = p.make_task(0)
    s = t.initial_state
    inner = make_engine(engine_name, t, block_region="inner")
    whole = make_engine(engine_name, t, block_region="workspace")
    # a random push to the right by 4: the block would end at 18..20 (in the band)
    r_in = inner.push(s, (11.5, 0), (1, 0), 4, greedy=False)
    r_ws = whole.push(s, (11.5, 0), (1, 0), 4, greedy=False)
    assert r_in.status == 2 and not r_in.valid
    assert r_ws.valid and r_ws.state[0, 0] > 16.5
    # the pusher itself may enter the band: from x = 19 (in the band) push the block left
    r = inner.push(s, (18.9, 0), (-1, 0), 4, greedy=False)  # fence front at 18.65, block face at 16
    assert r.valid and r.state[0, 0] == pytest.approx(14 - 1.35, abs=0.05)
    with pytest.raises(ValueError, match="unknown block region"):
        make_engine(engine_name, t, block_region="band")


def test_planner_params_block_region_reaches_the_engine():
    from dataclasses import replace

    from rearrange_drake.core.planning import Planner

    task = load_problem("sorting-24").make_task(0)
    assert Planner(task).engine.block_region == "inner"  # the default
    params = replace(task.problem.planner, block_region="workspace")
    eng = Planner(task, params=params).engine
    np.testing.assert_array_equal(eng.block_bounds, task.problem.workspace.bounds)


@pytest.mark.parametrize("engine_name", ["quasistatic", "box2d"])
def test_a_block_already_past_its_region_can_be_pushed_back_but_not_further_out(engine_name):
    from rearrange_drake.core.surrogate.registry import make_engine

    # inner region ends at x = 18; this block reaches 18.5 (e.g. left there by settling)
    p = make_problem([{"name": "a", "count": 1}], single_goal(), initial={"poses": [[16.5, 0, 0]]})
    t = p.make_task(0)
    s = t.initial_state
    eng = make_engine(engine_name, t, block_region="inner")
    back = eng.push(s, (19.6, 0), (-1, 0), 3, greedy=False)  # from the band, towards the centre
    assert back.valid and back.state[0, 0] < 16.5 - 1.0
    further = eng.push(s, (13.5, 0), (1, 0), 3, greedy=False)
    assert further.status == 2 and not further.valid


def test_push_status_codes_are_shared_by_both_engines():
    from rearrange_drake.core.surrogate import kernels
    from rearrange_drake.core.surrogate.base import STATUS_NAMES, RolloutStatus

    assert [kernels.STATUS_OK, kernels.STATUS_START_IN_COLLISION, kernels.STATUS_BLOCK_OUT_OF_BOUNDS,
            kernels.STATUS_PUSHER_AT_BOUNDARY] == [int(s) for s in RolloutStatus]
    assert STATUS_NAMES == {0: "ok", 1: "start_in_collision", 2: "block_out_of_bounds", 3: "pusher_at_boundary"}


def test_engine_registry_names_the_command_line_choices():
    from rearrange_drake.cli import build_parser
    from rearrange_drake.core.surrogate.registry import ENGINES, make_engine

    assert list(ENGINES) == ["quasistatic", "box2d"]
    with pytest.raises(ValueError, match="choose from quasistatic, box2d"):
        make_engine("mujoco", None)
    plan = build_parser()._subparsers._group_actions[0].choices["plan"]
    engine = next(a for a in plan._actions if a.dest == "engine")
    assert tuple(engine.choices) == tuple(ENGINES)


def test_the_contact_grid_of_many_blocks_gives_exactly_the_all_pairs_result(packed):
    # Singulate-33's packed scene alone (every contact pair checked) and with free blocks far
    # away added, enough to switch on the grid of contact candidates (kernels.GRID_MIN_BLOCKS):
    # every push must give bit-identical poses, travel, cost and status
    from rearrange_drake.core.surrogate.kernels import GRID_MIN_BLOCKS

    task, _, pushes = packed
    x33 = np.asarray(task.initial_state)
    x33 = np.column_stack([x33[:, :2], np.degrees(x33[:, 2])])  # the problem files' angles are degrees
    far = [[60.0 + 6.0 * (k % 5), 60.0 + 6.0 * (k // 5), 0.1 * k] for k in range(GRID_MIN_BLOCKS - 33 + 8)]
    goal = [{"blocks": {"class": "a"}, "type": "euclidean", "points": [[15, 15, 0]], "weights": [1, 1, 0],
             "tolerance": 1}]
    small = make_problem([{"name": "a", "count": 33}], goal, initial={"poses": x33.tolist()}, workspace=(200, 200))
    big = make_problem([{"name": "a", "count": 33}, {"name": "free", "count": len(far)}], goal,
                       initial={"poses": x33.tolist() + far}, workspace=(200, 200))
    es = QuasiStaticEngine(small.make_task(0), block_region="workspace")
    eb = QuasiStaticEngine(big.make_task(0), block_region="workspace")
    x33 = np.asarray(es.task.initial_state)
    xb = np.asarray(eb.task.initial_state)
    assert np.array_equal(xb[:33], x33)
    assert len(xb) >= GRID_MIN_BLOCKS > len(x33)
    moved = 0
    for p in pushes:
        for greedy in (True, False):
            rs = es.push(x33, p.start[:2], p.direction, 12.0, greedy=greedy)
            rb = eb.push(xb, p.start[:2], p.direction, 12.0, greedy=greedy)
            assert (rs.status, rs.distance, rs.cost) == (rb.status, rb.distance, rb.cost)
            assert np.array_equal(rs.state, rb.state[:33])
            assert np.array_equal(rb.state[33:], xb[33:])
            moved += int(np.any(rs.state != x33))
    assert moved >= 60  # the pushes did move blocks (chains through the packed cluster)
