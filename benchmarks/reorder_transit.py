"""Robot time of open-loop plans before and after reordering their pushes for transit.

For each problem and seed: plan as ``rearrange plan`` does (the problem's settings, shortening
included), reorder that same plan (``rearrange_drake.core.planning.reorder``, a radian of fence
turn counted as ``--turn-cost`` metres), and time both plans with the Drake station's motion
planner alone (``benchmarks/push_cycle.py --kinematic``: each push's trajectory planned from
where the last ended, no plant), in the problem's scenario. Reported per plan: pushes, pushes
brought forward, quarter turns (fence turns over 45 degrees), summed transit cost, the kinematic
robot time and the planning and reordering seconds. The reordered plan is checked to end in the
same state (to 1e-6) and to reach TERMINAL when the plan did.

Usage (from the repository root)::

    python benchmarks/reorder_transit.py --problems sorting-32,word-icra --seeds 0-4 \\
        --json benchmarks/results/reorder_transit.json
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

QUARTER = np.pi / 4


def _quarter_turns(steps) -> int:
    from rearrange_drake.core.planning.transit import fence_turn_rad

    return sum(fence_turn_rad(a.push.direction, b.push.direction) > QUARTER for a, b in zip(steps, steps[1:]))


def _kinematic_s(scenario: str, plan_path: str) -> float:
    import push_cycle

    args = SimpleNamespace(run_log=None, scenario=scenario, plan=plan_path, set=[], ctl=[], pushes=100000)
    return float(push_cycle.run_kinematic(args)["sim_s"])


def one(problem_name: str, seed: int, turn_cost_m: float, tmp: str) -> dict:
    from rearrange_drake.core.files import write_json_atomic
    from rearrange_drake.core.plan_io import plan_to_json
    from rearrange_drake.core.planning import Planner
    from rearrange_drake.core.planning.reorder import reorder_for_transit
    from rearrange_drake.core.problem_file import load_problem

    problem = load_problem(problem_name)
    task = problem.make_task(seed)
    planner = Planner(task)
    result = planner.plan(seed=seed)
    goals = planner.engine.goals
    t0 = time.perf_counter()
    out = reorder_for_transit(planner.engine, goals, result.initial_state, result.steps,
                              turn_cost=turn_cost_m / problem.units.meters_per_unit)
    reorder_s = time.perf_counter() - t0
    row = {"problem": problem.name, "seed": seed, "solved": bool(result.solved), "pushes": result.num_pushes,
           "moves": out.moves, "checks": out.checks, "planning_s": round(result.planning_time_s + result.shortening_time_s, 2),
           "reorder_s": round(reorder_s, 3),
           "end_difference": float(np.abs(out.steps[-1].state - result.final_state).max()),
           "terminal_after": bool(goals.is_terminal(out.steps[-1].state))}
    for label, steps in (("before", result.steps), ("after", out.steps)):
        path = os.path.join(tmp, f"{problem.name}-{seed}-{label}.json")
        plan = plan_to_json(SimpleNamespace(**{**vars(result), "steps": steps}), task)
        write_json_atomic(plan, path)
        row[f"quarter_turns_{label}"] = _quarter_turns(steps)
        row[f"kinematic_s_{label}"] = round(_kinematic_s(problem.name, path), 2)
    row["transit_before"], row["transit_after"] = round(out.transit_before, 1), round(out.transit_after, 1)
    return row


def main(argv=None) -> int:
    from rearrange_drake.commands.options import int_list

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", default="sorting-32,word-icra", help="comma-separated problem (and scenario) names")
    ap.add_argument("--seeds", type=int_list("seeds"), default=[0, 1, 2], help="e.g. 0-4")
    ap.add_argument("--turn-cost", type=float, default=0.35, help="metres of transit per radian of fence turn")
    ap.add_argument("--json", help="write the rows and the machine here")
    args = ap.parse_args(argv)
    rows = []
    command = " ".join(["python", "benchmarks/reorder_transit.py"] + (argv if argv is not None else sys.argv[1:]))
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.problems.split(","):
            for seed in args.seeds:
                r = one(name, seed, args.turn_cost, tmp)
                rows.append(r)
                print(f"{r['problem']} seed {r['seed']}: {r['pushes']} pushes, {r['moves']} brought forward, quarter "
                      f"turns {r['quarter_turns_before']} -> {r['quarter_turns_after']}, robot time (kinematic) "
                      f"{r['kinematic_s_before']} -> {r['kinematic_s_after']} s, reorder {r['reorder_s']} s, "
                      f"end difference {r['end_difference']:.1e}, terminal {r['terminal_after']}", flush=True)
                if args.json:  # after every row, atomically: an interrupted run keeps what it did
                    from rearrange_drake.core.files import write_json_atomic

                    write_json_atomic({"command": command, "machine": {"cpu": platform.processor() or platform.machine(),
                                                                       "python": platform.python_version()},
                                       "turn_cost_m_per_rad": args.turn_cost, "rows": rows}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
