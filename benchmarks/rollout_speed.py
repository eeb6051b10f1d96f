"""Surrogate rollout speed: milliseconds per push rollout on states the planner meets.

For each problem: the task of seed 0, ILS run for 150 policy steps (no shortening), and from the
state a third of the way along that plan, 400 pushes sampled by the planner's own sampler (half
greedy, half random) rolled out as one batch (`QuasiStaticEngine.push_batch`), timed ``--repeats``
times (median). Everything is seeded and capped by iterations, not time, so the states and the
pushes are the same on every run and on every version of the code: ``digest`` (a hash of the
batch's resulting states, costs and travel) must match between versions whose physics is the
same. To compare two versions, run this file from a checkout of each (for example a
`git worktree` of the older commit, with ``PYTHONPATH`` set to it) in alternation.

    python benchmarks/rollout_speed.py problems/sorting-24.yaml problems/suite/sort-300.yaml --json out.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np

PUSHES = 400
PLAN_STEPS = 150


def bench(path: str, repeats: int) -> dict:
    from rearrange_drake.core.planning.planner import Planner
    from rearrange_drake.core.problem_file import load_problem

    problem = load_problem(path)
    task = problem.make_task(0)
    planner = Planner(task, params=replace(problem.planner, shorten_time_s=0.0))
    eng = planner.engine
    eng.warmup()
    res = planner.plan(seed=0, max_iterations=PLAN_STEPS, time_limit_s=1e6)
    state = res.steps[len(res.steps) // 3].state if res.steps else task.initial_state
    rng = np.random.default_rng(1)
    at_goal, target = eng.goals.status(state)
    pushes, tries = [], 0
    while len(pushes) < PUSHES and tries < 100 * PUSHES:
        tries += 1
        p = planner.sampler.sample(state, at_goal, target, rng, greedy=len(pushes) % 2 == 0,
                                   greedy_distance=problem.planner.greedy_distance,
                                   random_distance=problem.planner.random_distance)
        if p is not None:
            pushes.append(p)
    starts = np.array([p.start[:2] for p in pushes])
    dirs = np.array([p.direction for p in pushes])
    dist = np.array([p.max_distance for p in pushes])
    greedy = np.array([p.greedy for p in pushes])
    times = []
    for _ in range(repeats):
        s0 = eng._stats.copy()
        t0 = time.perf_counter()
        b = eng.push_batch(state, starts, dirs, dist, greedy)
        times.append(time.perf_counter() - t0)
    digest = hashlib.sha1(np.ascontiguousarray(b.states).tobytes() + b.cost.tobytes()
                          + b.distance.tobytes()).hexdigest()[:12]
    return {"problem": path, "blocks": problem.num_blocks, "pushes": len(pushes),
            "ms_per_rollout": round(1e3 * float(np.median(times)) / len(pushes), 4),
            "substeps_per_rollout": round(float((eng._stats - s0)[0]) / len(pushes), 1), "digest": digest}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="append one JSON line per problem to this file")
    ap.add_argument("--label", default="", help="stored with each line (e.g. the commit measured)")
    args = ap.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    for path in args.problems:
        r = bench(path, args.repeats)
        r.update({"label": args.label, "python": platform.python_version(),
                  "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        print(f"{os.path.basename(path):24s} {r['blocks']:4d} blocks  {r['ms_per_rollout']:7.3f} ms/rollout  "
              f"{r['substeps_per_rollout']:6.1f} substeps  digest {r['digest']}", flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
