"""Which plans of one planar-proxy closed-loop run start with a random push, and were they
warm-started? (the diagnosis behind ``closed_loop.greedy_head_steps``, ``closed_loop.md``)

Runs one closed-loop proxy run (``closed_loop.py``'s ``run_one``) and records, for every plan
the replanner makes, the warm start's length and whether the plan's first push is greedy:

    python benchmarks/plan_heads.py sorting-24 3 greedy-head-0
    python benchmarks/plan_heads.py sorting-24 3 greedy-head-3 --json plans.json
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import closed_loop  # noqa: E402  (sets NUMBA_NUM_THREADS and DRAKE_ALLOW_NETWORK first)

from rearrange_drake.core.planning.planner import Planner  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("problem")
    p.add_argument("seed", type=int)
    p.add_argument("variant", choices=sorted(closed_loop.VARIANTS))
    p.add_argument("--json", help="write every plan's record here")
    args = p.parse_args()
    plans = []
    plan = Planner.plan

    def logged(self, state=None, **kw):
        r = plan(self, state, **kw)
        warm = kw.get("warm_start") or []
        plans.append({"warm_pushes": len(warm), "head_greedy": r.steps[0].push.greedy if r.steps else None,
                      "solved": bool(r.solved), "pushes": len(r.steps)})
        return r

    Planner.plan = logged
    rec = closed_loop.run_one({"problem": args.problem, "problem_file": args.problem, "seed": args.seed,
                               "mode": "closed", "variant": args.variant})
    heads = collections.Counter(("warm" if d["warm_pushes"] else "fresh",
                                 {True: "greedy head", False: "random head", None: "empty"}[d["head_greedy"]])
                                for d in plans)
    print(f"{args.problem} seed {args.seed} {args.variant}: solved {rec['solved']}, {rec['pushes_sent']} pushes, "
          f"{rec['random_pushes']} random; {len(plans)} plans: "
          + ", ".join(f"{k[0]} / {k[1]} {v}" for k, v in sorted(heads.items())))
    if args.json:
        Path(args.json).write_text(json.dumps(plans))
    return 0


if __name__ == "__main__":
    sys.exit(main())
