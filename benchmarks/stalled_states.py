"""Plan from where a closed-loop Drake run stopped: can the loop's planner finish from there?

A run log of ``rearrange run`` (``benchmarks/closed_loop_drake.py``) ends with each block's
last pose. This script builds the planner exactly as the run's ``RearrangementPlanner`` does
(the scenario's ``closed_loop`` settings: tightened goals, pusher region, margins; the run's
seed resolves the goals) and plans from that state, as one long replan would, for a fixed
number of policy steps (load-independent), once per planning seed, with the problem's planner
parameters and any ``--set KEY=VALUE`` overrides (e.g. ``kick_after_steps=2000``,
``kick_move=mixed``). Prints one JSON line per plan: TERMINAL reached, steps used, pushes,
objects at goal, cost, and whether the plan lowers the cost at all (a closed-loop replan whose
plan neither lowers the cost nor reaches TERMINAL counts as stalled). ``LOG`` may also be ``RESULTS.jsonl:N``, line N (1-based) of the
planar proxy's results (``benchmarks/closed_loop.py planar``): the run's true final state, with
the default scenario of its problem, as the proxy's ``RearrangementPlanner`` plans.

Usage (repository root)::

    python benchmarks/stalled_states.py \
        benchmarks/results/closed_loop_drake_runs/word-icra-apriltag-1-offsets-centre.json \
        --seeds 0-4 --max-iterations 30000 [--set kick_after_steps=2000 --set kick_move=mixed]
    python benchmarks/stalled_states.py benchmarks/results/closed_loop_planar.jsonl:700 --seeds 0-2 \
        --max-iterations 4000
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from rearrange_drake.core.planning.replanning import Replanner
    import yaml

    from rearrange_drake.bench.trial import planner_params
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec
    from rearrange_drake.robot.systems.rearrangement_planner import replan_settings

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", help="a run log (rearrange run --out)")
    ap.add_argument("--seeds", default="0-4", help="planning seeds, e.g. 0-4 or 1,3")
    ap.add_argument("--max-iterations", type=int, default=30000, help="policy steps per plan")
    ap.add_argument("--time-limit", type=float, default=None, metavar="S",
                    help="CPU seconds per plan instead of --max-iterations (how a replan's budget counts)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="planner parameter override")
    args = ap.parse_args(argv)

    path, _, line = args.log.rpartition(":") if args.log.rpartition(":")[2].isdigit() else (args.log, "", "")
    if line:  # a planar proxy record: its problem's default scenario, its true final state
        rec = json.loads(Path(path).read_text().splitlines()[int(line) - 1])
        log = {"problem_file": rec["problem_file"], "seed": rec["seed"], "pushes_sent": rec["pushes_sent"],
               "blocks": [{"pose": p} for p in rec["final_state"]]}
        scenario = LoadScenario(data=json.dumps({"problem": rec["problem_file"]}))
    else:
        log = json.loads(Path(args.log).read_text())
        scenario = LoadScenario(filename=log["scenario"])
    problem = load_problem(log["problem_file"])
    overrides = {k: yaml.safe_load(v) for k, _, v in (item.partition("=") for item in args.set)}
    task = problem.make_task(int(log["seed"]))  # the run's goals, resolved from its initial state
    task = replace(task, problem=replace(problem, planner=planner_params(problem.planner, overrides)))
    spec = ResolveStationSpec(scenario, task=task)
    settings = replan_settings(scenario.closed_loop, meters_per_unit=spec.meters_per_unit, problem=problem,
                               table_xy_bounds_m=spec.table_xy_bounds_m)
    settings = replace(settings, clock="cpu")
    replanner = Replanner(task, settings, seed=int(log["seed"]))
    replanner.warmup()
    x = np.array([b["pose"] for b in log["blocks"]], dtype=float)
    goals = replanner.goals
    at0, _ = goals.status(x)
    cost0 = float(goals.cost(x))
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi) + 1) if hi else [int(s) for s in args.seeds.split(",")]
    print(json.dumps({"log": args.log, "pushes_in_log": log["pushes_sent"], "objects_at_goal": int(at0.sum()),
                      "cost": round(float(goals.cost(x)), 3), "overrides": args.set}))
    for seed in seeds:
        t0 = time.process_time()
        replanner.planner.params = replanner._params[True]
        timed = args.time_limit is not None
        result = replanner.planner.plan(x, rng=np.random.default_rng([seed, 10**6]),
                                        time_limit_s=args.time_limit if timed else 1e9,
                                        max_iterations=None if timed else args.max_iterations,
                                        greedy_head_steps=settings.greedy_head_steps)
        end = result.steps[-1].state if result.steps else x
        at, _ = goals.status(end)
        print(json.dumps({"seed": seed, "terminal": bool(goals.is_terminal(end)), "iterations": result.iterations,
                          "pushes": len(result.steps), "objects_at_goal": int(at.sum()),
                          "cost": round(float(goals.cost(end)), 3),
                          "lowers_cost": bool(result.steps) and float(goals.cost(end)) < cost0 - 1e-12,
                          "cpu_s": round(time.process_time() - t0, 1)}),
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
