"""Where the pushes of a plan go: how much each push lowers the cost to goal.

Plans one problem (ILS, shortening off unless ``--set shorten_time_s=...``) and counts its
pushes by cost gain (cost units: the goals' weighted length). The diagnosis behind
``planner.greedy_min_gain`` (``plan_length.md``): half of a Word-IcRa plan's pushes gained
less than 0.5 mm each.

    python benchmarks/plan_gains.py word-icra --seeds 0,3
    python benchmarks/plan_gains.py word-icra --seeds 0,3 --set greedy_min_gain=1.0
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from rearrange_drake.bench.trial import planner_params
from rearrange_drake.commands.bench import parse_setting
from rearrange_drake.core.goals import Goals
from rearrange_drake.core.planning.planner import Planner
from rearrange_drake.core.problem_file import load_problem

BINS = (0.0, 0.5, 1.0, 2.0, 5.0, 20.0)
"""Lower edges of the gain bins (cost units); pushes that raise the cost (random ones) come first."""


def gains(problem_name: str, seed: int, overrides: dict) -> dict:
    """Plan ``problem_name`` for ``seed`` and bin its pushes by cost gain."""
    problem = load_problem(problem_name)
    params = planner_params(problem.planner, {"shorten_time_s": 0.0, **overrides})
    task = problem.make_task(seed)
    result = Planner(task, params=params).plan(seed=seed)
    cost = np.array([Goals(task).cost(task.initial_state)] + [st.cost for st in result.steps])
    gain = -np.diff(cost)
    edges = (-np.inf,) + BINS + (np.inf,)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (gain >= lo) & (gain < hi)
        rows.append({"gain_from": lo, "gain_to": hi, "pushes": int(m.sum()), "total_gain": float(gain[m].sum())})
    return {"problem": problem_name, "seed": seed, "solved": bool(result.solved), "pushes": result.num_pushes,
            "random_pushes": int(sum(not st.push.greedy for st in result.steps)),
            "planning_time_s": round(result.planning_time_s, 2), "bins": rows}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("problem")
    p.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    p.add_argument("--set", dest="settings", type=parse_setting, action="append", default=[],
                   metavar="KEY=VALUE", help="planner setting, as for rearrange bench")
    p.add_argument("--json", help="write the records here")
    args = p.parse_args()
    overrides = dict(args.settings)
    try:
        planner_params(load_problem(args.problem).planner, overrides)
    except ValueError as exc:
        p.error(str(exc))
    records = []
    for seed in (int(s) for s in args.seeds.split(",")):
        r = gains(args.problem, seed, overrides)
        records.append(r)
        print(f"{r['problem']} seed {seed}: solved {r['solved']}, {r['pushes']} pushes "
              f"({r['random_pushes']} random), {r['planning_time_s']} s")
        for b in r["bins"]:
            print(f"  gain [{b['gain_from']:g}, {b['gain_to']:g}): {b['pushes']:4d} pushes, "
                  f"total gain {b['total_gain']:.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"overrides": overrides, "records": records}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
