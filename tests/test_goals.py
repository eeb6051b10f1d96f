"""Distance functions against brute force."""

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from conftest import make_problem
from rearrange_drake.core.goals import Goals, hungarian


def wdist(p, g, w, m):
    period = 2 * math.pi / m
    d = (p[2] - g[2]) % period
    d = min(d, period - d)
    return math.sqrt(w[0] * (p[0] - g[0]) ** 2 + w[1] * (p[1] - g[1]) ** 2 + w[2] * d * d)


def random_state(rng, n, spread=15.0):
    s = np.zeros((n, 3))
    s[:, :2] = rng.uniform(-spread, spread, (n, 2))
    s[:, 2] = rng.uniform(-math.pi, math.pi, n)
    return s


def test_symmetry_wrapping_square_and_rectangle():
    p = make_problem([{"name": "a", "count": 1}],
                     [{"blocks": "all", "type": "euclidean", "points": [[0, 0, 0]], "weights": [0, 0, 1],
                       "tolerance": 0.1}], initial={"poses": [[0, 0, 0]]})
    g = Goals(p.make_task(0))
    for deg, expect in [(0, 0), (90, 0), (-90, 0), (180, 0), (45, 45), (30, 30), (-30, 30), (100, 10), (359, 1)]:
        s = np.array([[0.0, 0.0, math.radians(deg)]])
        assert g.cost(s) == pytest.approx(math.radians(expect), abs=1e-9), deg
    # a 4 x 2 rectangle has 2-fold symmetry: 90 degrees off is the farthest
    p2 = make_problem([{"name": "a", "count": 1}],
                      [{"blocks": "all", "type": "euclidean", "points": [[0, 0, 0]], "weights": [0, 0, 1],
                        "tolerance": 0.1}], initial={"poses": [[0, 0, 0]]}, size=(4, 2))
    g2 = Goals(p2.make_task(0))
    assert g2.cost(np.array([[0, 0, math.radians(90)]])) == pytest.approx(math.pi / 2)
    assert g2.cost(np.array([[0, 0, math.radians(180)]])) == pytest.approx(0, abs=1e-9)


def test_weighted_euclidean_per_block_goals(rng):
    pts = [[-12, 0, 0], [0, 0, 10], [12, 0, 45]]
    p = make_problem([{"name": "a", "count": 3}],
                     [{"blocks": {"ids": [0, 1, 2]}, "type": "euclidean", "points": pts, "weights": [1, 2, 5],
                       "tolerance": 1.0}], initial={"poses": [[-12, 10, 0], [0, 10, 0], [12, 10, 0]]})
    g = Goals(p.make_task(0))
    goals = [np.array([x, y, math.radians(t)]) for x, y, t in pts]
    for _ in range(20):
        s = random_state(rng, 3)
        brute = sum(wdist(s[i], goals[i], (1, 2, 5), 4) for i in range(3))
        assert g.cost(s) == pytest.approx(brute, rel=1e-12)
        at = sum(wdist(s[i], goals[i], (1, 2, 5), 4) <= 1.0 for i in range(3))
        assert g.num_at_goal(s) == at
    s = np.array(goals)
    assert g.cost(s) == pytest.approx(0, abs=1e-12) and g.is_terminal(s)


@pytest.mark.parametrize("n,k,capacity", [(4, 4, 1), (5, 5, 1), (3, 6, 1), (4, 2, 2)])
def test_assignment_against_all_permutations(rng, n, k, capacity):
    pts = rng.uniform(-15, 15, (k, 2)).round(3).tolist()
    pts = [[x, y, float(a)] for (x, y), a in zip(pts, rng.uniform(0, 90, k).round(2))]
    p = make_problem([{"name": "a", "count": n}],
                     [{"blocks": "all", "type": "assignment", "points": pts, "weights": [1, 1, 5],
                       "tolerance": 4.0, "capacity": capacity}])
    g = Goals(p.make_task(0))
    slots = [np.array([x, y, math.radians(t)]) for x, y, t in pts for _ in range(capacity)]
    for trial in range(15):
        s = random_state(rng, n)
        if trial % 3 == 0:  # put some blocks near slots so that tolerances matter
            for i in range(n // 2 + 1):
                s[i] = slots[i] + np.r_[rng.normal(0, 1.5, 2), 0.1]
        C = np.array([[wdist(s[i], sl, (1, 1, 5), 4) for sl in slots] for i in range(n)])
        brute = min(sum(C[i, perm[i]] for i in range(n)) for perm in itertools.permutations(range(len(slots)), n))
        assert g.cost(s) == pytest.approx(brute, rel=1e-9)
        r, c = linear_sum_assignment(C)
        assert g.cost(s) == pytest.approx(C[r, c].sum(), rel=1e-9)
        # objects at goal: the most blocks within tolerance of distinct slots at once
        within = C <= 4.0
        best = max(sum(within[i, perm[i]] for i in range(n))
                   for perm in itertools.permutations(range(len(slots)), n))
        assert g.num_at_goal(s) == best
        assert g.is_terminal(s) == (best == n)


def test_unlimited_capacity_is_nearest_point(rng):
    pts = [[9, 9, 0], [-9, 9, 0], [9, -9, 0], [-9, -9, 0]]
    p = make_problem([{"name": "a", "count": 6}],
                     [{"blocks": "all", "type": "assignment", "points": pts, "capacity": "unlimited",
                       "weights": [1, 1, 0], "tolerance": 9}])
    g = Goals(p.make_task(0))
    for _ in range(10):
        s = random_state(rng, 6)
        d = [min(wdist(x, np.array(q, float), (1, 1, 0), 4) for q in pts) for x in s]
        assert g.cost(s) == pytest.approx(sum(d))
        assert g.num_at_goal(s) == sum(v <= 9 for v in d)


def test_status_targets_follow_the_optimal_assignment():
    p = make_problem([{"name": "a", "count": 2}],
                     [{"blocks": "all", "type": "assignment", "points": [[-10, 0, 0], [10, 0, 0]],
                       "weights": [1, 1, 0], "tolerance": 0.5}],
                     initial={"poses": [[8, 5, 0], [-8, 5, 0]]})
    t = p.make_task(0)
    g = Goals(t)
    at_goal, target = g.status(t.initial_state)
    assert not at_goal.any()
    np.testing.assert_allclose(target[:, 0], [10, -10])


def test_batch_agrees_with_single(rng):
    p = make_problem([{"name": "a", "count": 5}, {"name": "b", "count": 3}],
                     [{"blocks": {"class": "a"}, "type": "assignment",
                       "points": [[x, 0, 0] for x in (-8, -4, 0, 4, 8)], "weights": [1, 1, 5], "tolerance": 1},
                      {"blocks": {"class": "b"}, "type": "euclidean", "points": [[0, 10, 0]], "tolerance": 6}])
    g = Goals(p.make_task(0))
    states = np.array([random_state(rng, 8) for _ in range(7)])
    np.testing.assert_allclose(g.cost(states), [g.cost(s) for s in states])
    np.testing.assert_array_equal(g.num_at_goal(states), [g.num_at_goal(s) for s in states])


def test_hungarian_rectangular(rng):
    for n, m in [(1, 1), (2, 5), (6, 6), (7, 10)]:
        C = rng.uniform(0, 10, (n, m))
        assign = np.empty(n, dtype=np.int64)
        total = hungarian(C, assign)
        r, c = linear_sum_assignment(C)
        assert total == pytest.approx(C[r, c].sum())
        assert len(set(assign.tolist())) == n
        assert total == pytest.approx(C[np.arange(n), assign].sum())


@pytest.mark.parametrize("region_dead_zone", [0.0, 0.5])
def test_incremental_tracker_matches_full_cost(rng, region_dead_zone):
    from rearrange_drake.core.goals import total_cost, tracker_init, tracker_update

    p = make_problem([{"name": "a", "count": 6}, {"name": "b", "count": 5}],
                     [{"blocks": {"class": "a"}, "type": "assignment",
                       "points": [[x, y, 0] for x in (-8, 0, 8) for y in (-4, 4)], "weights": [1, 1, 5],
                       "tolerance": 1},
                      {"blocks": {"class": "b"}, "type": "assignment", "points": [[9, 9, 0], [-9, -9, 0]],
                       "capacity": "unlimited", "tolerance": 6}])
    ga = Goals(p.make_task(0), region_dead_zone=region_dead_zone).arrays
    assert ga.dead_zone.tolist() == [0.0, 6.0 * region_dead_zone]
    s = random_state(rng, 11)
    n, M, S, G = 11, len(ga.members), len(ga.slots), len(ga.unlimited)
    bval, u, v = np.empty(n), np.empty(M + G), np.empty(S + G)
    assign, gcost = np.empty(M, dtype=np.int64), np.empty(G)
    assert tracker_init(s, ga, bval, u, v, assign, gcost) == pytest.approx(total_cost(s, ga), rel=1e-12)
    moved = np.zeros(n, dtype=np.bool_)
    for _ in range(300):  # small random motions of one or two blocks, as during a push
        for b in rng.choice(n, size=rng.integers(1, 3), replace=False):
            s[b] += np.r_[rng.normal(0, 0.7, 2), rng.normal(0, 0.05)]
            moved[b] = True
        tracked = tracker_update(s, ga, moved, bval, u, v, assign, gcost)
        assert tracked == pytest.approx(total_cost(s, ga), rel=1e-10, abs=1e-10)
        assert not moved.any()


def test_wrap_angle_is_one_formula_for_numpy_and_kernels():
    from rearrange_drake.core.geometry import wrap_angle, wrap_angle_kernel

    d = np.linspace(-20.0, 20.0, 4001)
    for period in (2 * math.pi, math.pi / 2):
        w = wrap_angle(d, period)
        assert np.all(w >= -period / 2) and np.all(w < period / 2)
        np.testing.assert_allclose(np.cos(2 * math.pi * (w - d) / period), 1.0, atol=1e-9)
        assert [wrap_angle_kernel(float(x), period) for x in d[::97]] == [float(x) for x in w[::97]]
