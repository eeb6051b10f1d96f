"""The Box2D engine (the paper's simulator) behind the PushEngine interface."""

import math

import numpy as np
import pytest

pytest.importorskip("Box2D")

from conftest import make_problem  # noqa: E402
from rearrange_drake.core.planning.actions import PushSampler  # noqa: E402
from rearrange_drake.core.problem_file import load_problem  # noqa: E402
from rearrange_drake.core.surrogate import QuasiStaticEngine, make_engine  # noqa: E402
from rearrange_drake.core.surrogate.box2d_engine import Box2DEngine  # noqa: E402


def single_goal():
    return [{"blocks": "all", "type": "euclidean", "points": [[15, 15, 0]], "weights": [1, 1, 0],
             "tolerance": 1}]


def task_for(poses, **kw):
    p = make_problem([{"name": "a", "count": len(poses)}], single_goal(), initial={"poses": poses}, **kw)
    return p.make_task(0)


@pytest.fixture(scope="module")
def packed():
    """Singulate-33 and 12 sampled greedy pushes from its initial state."""
    task = load_problem("singulate-33").make_task(3)
    eng = Box2DEngine(task)
    eng.warmup()
    sampler = PushSampler(task.problem)
    rng = np.random.default_rng(11)
    at_goal, target = eng.goals.status(task.initial_state)
    pushes = []
    while len(pushes) < 12:
        p = sampler.sample(task.initial_state, np.zeros(33, bool), target, rng, greedy=True,
                           greedy_distance=12, random_distance=8)
        if p is not None:
            pushes.append(p)
    return task, eng, pushes


def test_make_engine_and_name():
    task = task_for([[0, 0, 0]])
    eng = make_engine("box2d", task)
    assert isinstance(eng, Box2DEngine) and eng.name == "box2d"


def test_effective_frictions_are_the_parameters():
    task = task_for([[0, 0, 0]], surrogate={"pusher_friction": 0.5, "block_friction": 0.2})
    eng = Box2DEngine(task)
    fb = eng._bodies[0].fixtures[0].friction
    fp = eng._pusher.fixtures[0].friction
    assert math.sqrt(fb * fb) == pytest.approx(0.2, rel=1e-6)  # Box2D mixes sqrt(f1 f2)
    assert math.sqrt(fp * fb) == pytest.approx(0.5, rel=1e-6)


def test_push_that_misses_moves_nothing():
    task = task_for([[0, 0, 0], [8, 0, 0.3]])
    eng = Box2DEngine(task)
    s = task.initial_state
    r = eng.push(s, (-10, 10), (1, 0), 20, greedy=False)
    assert r.status == 0 and r.distance == pytest.approx(20)
    np.testing.assert_array_equal(r.state, s)
    assert eng.rollouts == 1 and eng.substeps > 0


def test_straight_push_moves_the_block_the_pushed_distance_minus_the_gap():
    task = task_for([[0, 0, 0]])
    eng = Box2DEngine(task)
    s = task.initial_state
    gap = 0.5
    start_x = -2 - 0.25 - gap
    r = eng.push(s, (start_x, 0), (1, 0), 10.5, greedy=False)
    assert r.status == 0
    assert r.state[0, 0] == pytest.approx(10.5 - gap, abs=0.05)
    assert abs(r.state[0, 1]) < 1e-3 and abs(r.state[0, 2]) < 1e-3
    assert eng.pusher_pose()[0] == pytest.approx(start_x + 10.5, abs=1e-4)
    # diagonal: the block follows the direction
    r = eng.push(s, (-3, -3), (1, 1), 8, greedy=False)
    d = r.state[0, :2] - s[0, :2]
    assert d[0] == pytest.approx(d[1], abs=0.05) and d[0] > 4


def test_start_in_collision_and_out_of_bounds():
    task = task_for([[0, 0, 0], [14, 0, 0]])
    eng = Box2DEngine(task)
    s = task.initial_state
    r = eng.push(s, (0, 0), (1, 0), 5, greedy=False)
    assert r.status == 1 and not r.valid and r.distance == 0
    np.testing.assert_array_equal(r.state, s)
    r = eng.push(s, (11.5, 0), (1, 0), 10, greedy=False)  # carries the right block out
    assert r.status == 2 and not r.valid
    np.testing.assert_array_equal(r.state, s)
    # the same push, greedy: keeps the best state before the block left
    g = eng.push(s, (11.5, 0), (1, 0), 10, greedy=True)
    assert g.status == 2 and g.valid
    # the pusher may not leave the workspace: travel capped, status 3
    r = eng.push(s, (-10, 10), (1, 0), 100, greedy=False)
    assert r.status == 3 and r.distance == pytest.approx(20 - 0.25 + 10)


def test_greedy_cost_is_the_state_cost_and_never_worse(packed):
    task, eng, pushes = packed
    s = task.initial_state
    c0 = eng.goals.cost(s)
    improved = 0
    for p in pushes[:6]:
        r = eng.push(s, p.start[:2], p.direction, p.max_distance, greedy=True)
        assert r.cost == pytest.approx(eng.goals.cost(r.state), rel=1e-12)
        assert r.cost <= c0 + 1e-12
        assert 0.0 <= r.distance <= p.max_distance + 1e-9
        if r.distance == 0:
            np.testing.assert_array_equal(r.state, s)
        else:
            improved += 1
    assert improved >= 1


def test_push_batch_agrees_with_push_and_is_order_independent(packed):
    task, eng, pushes = packed
    s = task.initial_state
    ps = pushes[:5]
    starts = np.array([p.start[:2] for p in ps])
    dirs = np.array([p.direction for p in ps])
    dists = np.array([p.max_distance for p in ps])
    greedy = np.array([True, False, True, False, True])
    b = eng.push_batch(s, starts, dirs, dists, greedy)
    for i in reversed(range(len(ps))):  # other order: no state carries over between pushes
        r = eng.push(s, starts[i], dirs[i], dists[i], greedy=bool(greedy[i]))
        np.testing.assert_array_equal(r.state, b.states[i])
        assert r.cost == b.cost[i] and r.distance == b.distance[i] and r.status == b.status[i]


@pytest.mark.parametrize("start,direction,distance", [
    ((-2.75, 0.0), (1.0, 0.0), 10.5),  # centred
    ((-2.75, 0.8), (1.0, 0.0), 8.0),  # off centre, fence still under the centre: translates
    ((-3.0, -3.0), (math.sqrt(0.5), math.sqrt(0.5)), 8.0),  # diagonal onto a corner
])
def test_engines_agree_on_a_simple_single_block_push(start, direction, distance):
    task = task_for([[0, 0, 0]])
    s = task.initial_state
    rq = QuasiStaticEngine(task).push(s, start, direction, distance, greedy=False)
    rb = Box2DEngine(task).push(s, start, direction, distance, greedy=False)
    assert rq.status == rb.status == 0
    side = 4.0
    assert np.hypot(*(rq.state[0, :2] - rb.state[0, :2])) < 0.03 * side
    assert abs(rq.state[0, 2] - rb.state[0, 2]) < math.radians(3)


@pytest.mark.parametrize("mu_p,mu_b", [(0.5, 0.2), (0.4, 0.0)])
def test_contact_frictions_in_the_world(mu_p, mu_b):
    """The contacts Box2D actually solves carry exactly the configured frictions (also with
    frictionless blocks, where a contact listener sets the pusher's)."""
    task = task_for([[0, 0, 0], [4.1, 0, 0]], surrogate={"pusher_friction": mu_p, "block_friction": mu_b})
    eng = Box2DEngine(task)
    eng.push(task.initial_state, (-2.6, 0.0), (1, 0), 3.0, greedy=False)
    seen = {"pusher": None, "blocks": None}
    for c in eng.world.contacts:
        if not c.touching:
            continue
        key = "pusher" if eng._pusher in (c.fixtureA.body, c.fixtureB.body) else "blocks"
        seen[key] = c.friction
    assert seen["pusher"] == pytest.approx(mu_p, rel=1e-6)
    assert seen["blocks"] == pytest.approx(mu_b, abs=1e-7)


def test_touching_blocks_are_at_rest():
    """Blocks touching in the true geometry (as the surrogate leaves them) do not move by
    themselves: the engine compensates Box2D's polygon skin."""
    task = task_for([[0, 0, 0], [4.0, 0, 0], [0, 4.0, 0], [8.0, 0.5, 0]])
    eng = Box2DEngine(task)
    s = task.initial_state
    r = eng.push(s, (-10, 15), (1, 0), 20, greedy=False)
    assert r.status == 0
    np.testing.assert_allclose(r.state, s, atol=1e-5)
    # a centred push of the row moves every block of it by the travel after contact (with
    # the default, coarser pusher advance, Box2D chains compress by a few hundredths)
    fine = Box2DEngine(task, advance=0.1)
    r = fine.push(s, (-2.75, 0), (1, 0), 3.5, greedy=False)
    np.testing.assert_allclose(r.state[[0, 1, 3], 0] - s[[0, 1, 3], 0], 3.0, atol=0.03)


def test_box2d_overlap_jitter_of_untouched_blocks_does_not_invalidate_a_push():
    """Box2D separates slightly overlapping blocks at its first step; a block so nudged
    past the inner region by far less than 1% of a side must not void an unrelated push."""
    from rearrange_drake.core.surrogate.registry import make_engine

    # two blocks overlapping by 0.01, the right one touching the inner boundary x = 18
    poses = [[12.01, 0, 0], [16.0, 0, 0], [-10, -10, 0]]
    p = make_problem([{"name": "a", "count": 3}], single_goal(), initial={"poses": [[11.0, 0, 0], [16.0, 0, 0],
                                                                                     [-10, -10, 0]]})
    task = p.make_task(0)
    state = np.array(poses, dtype=float)
    eng = make_engine("box2d", task, block_region="inner")
    r = eng.push(state, (-13.0, -10.0), (1.0, 0.0), 4.0, greedy=False)  # pushes only the far block
    assert r.valid and r.state[2, 0] > -10 + 0.5
    assert abs(r.state[1, 0] - 16.0) < 0.04  # the nudged block barely moved
