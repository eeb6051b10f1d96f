"""Extraction kicks (``kick_move: extract``): a stalled ILS pushes a block not at goal out of
where it sits, face centred, and searches on from there."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rearrange_drake.core.errors import ProblemError
from rearrange_drake.core.planning.actions import PushSampler
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.planning.policy import EXTRACT_SIDES, EpsilonGreedyPolicy
from rearrange_drake.core.problem_file import parse_problem

SIDE = 25.4
SUITE = Path(__file__).resolve().parent.parent / "problems" / "suite"


def _row_problem(**planner):
    """Three blocks in a row, 40 mm apart; block 1 (the middle one) is 40 degrees off its goal
    (out of tolerance: sqrt(31.75) x 0.70 rad = 3.9 > 3)."""
    return parse_problem({
        "name": "row", "units": {"length": "mm", "angle": "deg"},
        "workspace": {"size": [300, 300], "out_of_bounds": 20},
        "pusher": {"shape": "fence", "length": 19.05, "thickness": 6.0},
        "blocks": {"size": [SIDE, SIDE], "classes": [{"name": "a", "count": 3}]},
        "initial": {"poses": [[-40, 0, 0], [0, 0, 40], [40, 0, 0]]},
        "goals": [{"blocks": {"ids": [0, 1, 2]}, "type": "euclidean",
                   "points": [[-40, 0, 0], [0, 0, 0], [40, 0, 0]], "weights": [1, 1, 31.75], "tolerance": 3.0}],
        "planner": {"velocity_set": "nesw", "time_limit_s": 5, "shorten_time_s": 0.0, **planner},
    })


def test_extraction_pushes_are_centred_on_one_block_not_at_goal_and_run_two_sides():
    problem = _row_problem()
    state = problem.make_task(0).initial_state
    sampler = PushSampler(problem)
    at_goal = np.array([True, False, True])
    pushes = sampler.sample_extractions(state, at_goal, np.random.default_rng(0), sides=EXTRACT_SIDES)
    # one per direction of V_NESW: the row leaves room behind block 1 in each
    assert sorted(p.direction for p in pushes) == sorted([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (-0.0, -1.0)])
    for push in pushes:
        assert push.block == 1 and not push.greedy
        assert push.max_distance == pytest.approx(EXTRACT_SIDES * SIDE)
        v = np.array(push.direction)
        # the pusher's centre lies on the block's centre line along v, behind the block
        rel = state[1, :2] - np.array(push.start[:2])
        assert abs(rel[0] * -v[1] + rel[1] * v[0]) < 1e-9
        assert rel @ v > 0
        assert math.isclose(push.start[2], math.atan2(v[1], v[0]))


def test_no_extraction_push_when_every_block_is_at_goal():
    problem = _row_problem()
    state = problem.make_task(0).initial_state
    assert PushSampler(problem).sample_extractions(state, np.ones(3, dtype=bool), np.random.default_rng(0),
                                                   sides=EXTRACT_SIDES) == []


def test_the_extraction_kick_takes_the_direction_that_disturbs_least_and_turns_the_block_flush():
    """Block 1 sits turned between its two neighbours: pushed along the row it would carry one
    of them off its goal, so the kick pushes it across the row, and the fence's flat face
    turns it flush as it goes."""
    problem = _row_problem()
    task = problem.make_task(0)
    planner = Planner(task, params=problem.planner)
    state = task.initial_state
    step = planner.policy.extraction(state, np.random.default_rng(1))
    assert step is not None
    assert step.push.block == 1 and abs(step.push.direction[0]) < 1e-12  # across the row
    assert step.distance == pytest.approx(EXTRACT_SIDES * SIDE)
    np.testing.assert_allclose(step.state[[0, 2]], state[[0, 2]], atol=1e-9)  # the neighbours stay
    turn = abs(math.remainder(step.state[1, 2], math.pi / 2))
    assert turn < math.radians(2) < abs(math.remainder(state[1, 2], math.pi / 2))
    # the kick's state is the engine's own rollout of the push
    r = planner.engine.push(state, step.push.start, step.push.direction, step.push.max_distance, greedy=False)
    np.testing.assert_allclose(r.state, step.state)


def test_kick_move_is_checked_and_random_by_default():
    assert _row_problem().planner.kick_move == "random"
    assert _row_problem(kick_move="extract").planner.kick_move == "extract"
    for bad in ("out", 1, None):
        with pytest.raises(ProblemError, match="kick_move"):
            _row_problem(kick_move=bad)


def test_mixed_kicks_alternate_extraction_and_random_kicks(monkeypatch):
    """singulate-2-corners seed 3 stalls at 32/33 within a few hundred steps; with kicks after
    500 steps without progress, ``mixed`` kicks extract first and then alternate."""
    from rearrange_drake.core.planning import search
    from rearrange_drake.core.problem_file import load_problem

    kinds = []
    real_extraction, real_local = EpsilonGreedyPolicy.extraction, search.local_search

    def extraction(self, *args, **kwargs):
        kinds.append("extract")
        return real_extraction(self, *args, **kwargs)

    def local(policy, state, cost, rng, *, rho0, **kwargs):
        if rho0 == search.KICK_RHO_FACTOR * problem.planner.rho0:
            kinds.append("random")
        return real_local(policy, state, cost, rng, rho0=rho0, **kwargs)

    monkeypatch.setattr(EpsilonGreedyPolicy, "extraction", extraction)
    monkeypatch.setattr(search, "local_search", local)
    problem = load_problem(str(SUITE / "singulate-2-corners.yaml"))
    params = replace(problem.planner, kick_after_steps=500, kick_move="mixed", shorten_time_s=0.0)
    out = Planner(problem.make_task(3), params=params).plan(seed=3, time_limit_s=600, max_iterations=6000)
    assert len(kinds) >= 4, kinds
    assert kinds == ["extract", "random"] * (len(kinds) // 2) + ["extract"] * (len(kinds) % 2)
    assert out.iterations == 6000 or out.solved


def test_mixed_kicks_solve_word_robot_seed_2_where_the_papers_ils_stalls():
    """word-robot seed 2 (the suite's word files set mixed kicks after 2000 steps): solved within
    30,000 policy steps with them (29,426 in the benchmark), not without (39/43 at 60,000); both
    without the detours the files also set (with them the seed solves either way)."""
    from rearrange_drake.core.problem_file import load_problem

    problem = load_problem(str(SUITE / "word-robot.yaml"))
    assert (problem.planner.kick_after_steps, problem.planner.kick_move) == (2000, "mixed")
    task = problem.make_task(2)
    outcomes = {}
    for kick_after_steps in (0, 2000):
        params = replace(problem.planner, kick_after_steps=kick_after_steps, shorten_time_s=0.0, detours=False)
        outcomes[kick_after_steps] = Planner(task, params=params).plan(seed=2, time_limit_s=600,
                                                                       max_iterations=30000)
    assert outcomes[2000].solved
    assert not outcomes[0].solved and outcomes[0].iterations == 30000
