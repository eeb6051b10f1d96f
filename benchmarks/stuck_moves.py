"""What gets a stalled plan out of its stall: single greedy pushes, and a push out then greedy steps.

From the final state of a plan (``rearrange plan PROBLEM --seed N --max-iterations I
--time-limit 1000 --out PLAN.json``, a trial replayed exactly), for every block not at goal:

1. **single pushes**: the greedy push (stopping at the cost minimum along its path, up to
   ``greedy_distance``) of each direction of the problem's velocity set at every lateral offset
   from -30 to +30 length units (step 0.5) at which a pre-push pose is found; prints the best
   few cost gains (positive: the cost falls) and the block's yaw error after each.
2. **out and back**: a push of the block, centred, over ``--distances`` in each direction
   (executed in full, like a random push), then ``--greedy-steps`` greedy-only policy steps;
   prints the cost reached and whether it beats the stalled state.

Usage (repository root)::

    rearrange plan problems/suite/word-abc8.yaml --seed 0 --max-iterations 149746 --time-limit 1000 --out abc8.json
    python benchmarks/stuck_moves.py problems/suite/word-abc8.yaml abc8.json
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from rearrange_drake.core.goals import Goals
from rearrange_drake.core.planning.actions import PushSampler
from rearrange_drake.core.planning.policy import EpsilonGreedyPolicy
from rearrange_drake.core.problem_file import load_problem
from rearrange_drake.core.surrogate.registry import make_engine


class _Offset:
    """Stands in for the sampler's generator: its one lateral draw returns ``u`` (clipped)."""

    def __init__(self, u: float):
        self.u = u

    def uniform(self, low: float, high: float) -> float:
        return float(np.clip(self.u, low, high))


def _dir(v) -> str:
    return f"({v[0]:+.2f}, {v[1]:+.2f})"


def _yaw_error_deg(pose, target, period: float) -> float:
    d = (pose[2] - target[2] + period / 2) % period - period / 2
    return math.degrees(d)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("problem")
    p.add_argument("plan", help="plan JSON written by rearrange plan --out")
    p.add_argument("--distances", default="25,50", help="out-push distances, comma-separated (length units)")
    p.add_argument("--greedy-steps", type=int, default=400)
    p.add_argument("--seed", type=int, default=0, help="seed of the greedy steps' draws")
    args = p.parse_args()
    problem = load_problem(args.problem)
    with open(args.plan) as f:
        plan = json.load(f)
    task = problem.make_task(plan["seed"], initial_state=np.array(plan["initial_state"], dtype=float))
    goals = Goals(task)
    engine = make_engine("quasistatic", task, block_region=problem.planner.block_region)
    sampler = PushSampler(problem)
    policy = EpsilonGreedyPolicy(engine, sampler, greedy_distance=problem.planner.greedy_distance,
                                 random_distance=problem.planner.random_distance)
    stuck = np.array(plan["final_state"], dtype=float)
    at_goal, target = goals.status(stuck)
    c0 = goals.cost(stuck)
    periods = goals.arrays.period
    directions = sampler.velocities if sampler.velocities is not None else np.array(
        [[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)])
    print(f"stalled state: cost {c0:.3f}, {int(at_goal.sum())}/{goals.num_constrained} at goal")
    rng = np.random.default_rng(args.seed)
    for i in np.flatnonzero(~at_goal & (goals.arrays.block_group >= 0)):
        err = stuck[i, :2] - target[i, :2]
        print(f"block {i}: {np.hypot(*err):.2f} off its target ({err[0]:+.1f}, {err[1]:+.1f}), "
              f"yaw {_yaw_error_deg(stuck[i], target[i], periods[i]):+.1f} deg")
        single = []
        for v in directions:
            for u in np.arange(-30.0, 30.0 + 1e-9, 0.5):
                start = sampler._prepush(stuck, i, v, _Offset(u))
                if start is None:
                    continue
                r = engine.push(stuck, start, v, problem.planner.greedy_distance, greedy=True)
                if r.valid:
                    single.append((c0 - r.cost, _dir(v), u, r.distance,
                                   _yaw_error_deg(r.state[i], target[i], periods[i])))
        single.sort(key=lambda t: -t[0])
        for gain, v, u, dist, yaw in single[:3]:
            print(f"  single push: gain {gain:+.3f}, direction {v}, offset {u:+.1f}, travel {dist:.1f}, "
                  f"yaw after {yaw:+.1f} deg")
        for v in directions:
            for d in (float(s) for s in args.distances.split(",")):
                start = sampler._prepush(stuck, i, v, _Offset(0.0))
                if start is None:
                    continue
                r = engine.push(stuck, start, v, d, greedy=False)
                if not r.valid:
                    continue
                x, c = r.state, r.cost
                for _ in range(args.greedy_steps):
                    st = policy.step(x, c, 1.0, rng)
                    if st is not None:
                        x, c = st.state, st.cost
                mark = "  beats the stall" if c < c0 - 1e-9 else ""
                print(f"  out {_dir(v)} {d:g}: cost {r.cost:.1f} after it, {c:.2f} after "
                      f"{args.greedy_steps} greedy steps ({goals.num_at_goal(x)} at goal){mark}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
