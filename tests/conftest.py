import os

import numpy as np
import pytest

os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")

from rearrange_drake.core.problem_file import parse_problem  # noqa: E402


def default_sigint() -> None:
    """``preexec_fn`` for a subprocess that a test interrupts with SIGINT: Ctrl-C handled as
    in a terminal even when the test run itself ignores SIGINT (started in the background)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def make_problem(blocks, goals, *, initial=None, workspace=(40, 40), oob=2, pusher=None, planner=None,
                 surrogate=None, size=(4, 4)):
    """A small problem in paper units from plain data (for tests)."""
    data = {
        "name": "test",
        "units": {"length": "unit", "meters_per_unit": 0.00635, "angle": "deg"},
        "workspace": {"size": list(workspace), "out_of_bounds": oob},
        "pusher": pusher or {"shape": "fence", "length": 3, "thickness": 0.5},
        "blocks": {"size": list(size), "classes": blocks},
        "initial": initial or {"random": {"region": "inner"}},
        "goals": goals,
    }
    if planner:
        data["planner"] = planner
    if surrogate:
        data["surrogate"] = surrogate
    return parse_problem(data, source="<test>")


TWO_CLASS_SORT = [{"name": "red", "count": 4}, {"name": "blue", "count": 4}]
TWO_CLASS_GOALS = [{"blocks": {"class": "red"}, "type": "euclidean", "points": [[9, 0, 0]], "weights": [1, 1, 0],
                    "tolerance": 9},
                   {"blocks": {"class": "blue"}, "type": "euclidean", "points": [[-9, 0, 0]], "weights": [1, 1, 0],
                    "tolerance": 9}]


def two_class_sort_task(seed=0, **planner):
    """Four red and four blue blocks sorted to regions of radius 9 at (+-9, 0) (d_g 20, d_r 4, no
    plan shortening unless ``planner`` sets it), for planner tests."""
    return make_problem(TWO_CLASS_SORT, TWO_CLASS_GOALS, planner={"greedy_distance": 20, "random_distance": 4,
                                                                  "shorten_time_s": 0, **planner}).make_task(seed)


def improving_greedy_draws(planner, x, rng, count=8):
    """The ``count`` greedy pushes a greedy policy step from ``x`` samples with a copy of its
    ``rng`` (taken before the step), rolled out one by one on the planner's engine: the pushes
    that lower the cost, with their results, in the order drawn (what the step chose among)."""
    policy = planner.policy
    rng.random()  # the step's greedy-or-random draw
    cost = policy.goals.cost(x)
    at_goal, target = policy.goals.status(x)
    out = []
    for _ in range(count):
        p = policy.sampler.sample(x, at_goal, target, rng, greedy=True, greedy_distance=policy.greedy_distance,
                                  random_distance=policy.random_distance)
        if p is None:
            continue
        r = planner.engine.push(x, p.start, p.direction, p.max_distance, greedy=True)
        if r.valid and r.distance > 0 and r.cost < cost - 1e-12:
            out.append((p, r))
    return out


def record_plan_calls(replanner, key):
    """Wrap ``replanner.planner.plan`` so that each call's keyword ``key`` is appended to the
    returned list (what the loop passed the planner)."""
    seen, plan = [], replanner.planner.plan

    def recording(*args, **kwargs):
        seen.append(kwargs.get(key))
        return plan(*args, **kwargs)

    replanner.planner.plan = recording
    return seen


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
