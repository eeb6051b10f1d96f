"""Closed-loop plan heads chosen for transit (``closed_loop.head_turn_cost_m_per_rad``) against the
paper's, on the planner's own surrogate as the world (no robot): pushes sent, runs solved and the
share of pushes with a quarter turn of the fence, on the tests' small 4- and 8-block sorts.

    python benchmarks/head_transit_planar.py --seeds 12

Cheap (seconds); the robot's figures are in ``benchmarks/push_cycle.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from conftest import two_class_sort_task  # noqa: E402
from test_closed_loop import run_planar, small_paper_problem  # noqa: E402

from rearrange_drake.core.planning.transit import fence_turn_rad  # noqa: E402
from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=12)
    args = ap.parse_args(argv)
    problems = [("4 blocks", lambda s: small_paper_problem().make_task(s)), ("8 blocks", two_class_sort_task)]
    print("| problem | heads | solved | pushes median / mean | quarter turns |")
    print("|---|---|---|---|---|")
    for name, make in problems:
        for turn_cost in (None, 0.35):
            pushes, turns, solved = [], 0, 0
            for seed in range(args.seeds):
                config = ClosedLoopConfig(first_plan_time_s=2.0, replan_time_s=1.0, max_iterations=300,
                                          head_turn_cost_m_per_rad=turn_cost)
                status, loop, _, _ = run_planar(make(seed), config=config, seed=seed, noise_m=0.0003, max_sim_s=600.0)
                recs = loop.records
                solved += status.mode == "solved"
                pushes.append(len(recs))
                turns += sum(1 for a, b in zip(recs, recs[1:]) if fence_turn_rad(a.direction, b.direction) > math.pi / 4)
            pairs = sum(pushes) - len(pushes)
            heads = "the paper's" if turn_cost is None else f"cheapest to reach ({turn_cost} m/rad)"
            print(f"| {name} | {heads} | {solved}/{args.seeds} | {np.median(pushes):.1f} / {np.mean(pushes):.1f} | "
                  f"{turns} of {pairs} ({100 * turns / max(pairs, 1):.0f} %) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
