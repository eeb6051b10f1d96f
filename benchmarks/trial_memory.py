"""Peak memory of single benchmark trials, each in a fresh Python process.

    python benchmarks/trial_memory.py [--problem sorting-100] [--seeds 4,7] [--algorithms ils,egreedy]

Each trial runs `rearrange_drake.bench.trial.run_trial` at the paper's time limit in its
own child process; the peak resident set size (ru_maxrss) of that child is the trial's
peak memory, interpreter, numpy, numba and the loaded kernels included. Writes
benchmarks/results/trial_memory.json and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, resource, sys
from rearrange_drake.bench.spec import TrialSpec
from rearrange_drake.bench.trial import run_trial
spec = TrialSpec(sys.argv[1], sys.argv[1], sys.argv[2], int(sys.argv[3]), None, {})
rec = run_trial(spec)
rec.pop("trace")
rec["ru_maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps(rec))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="sorting-100")
    ap.add_argument("--seeds", default="4,7")
    ap.add_argument("--algorithms", default="ils,egreedy")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "trial_memory.json"))
    args = ap.parse_args()
    rows = []
    for algorithm in args.algorithms.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            out = subprocess.run([sys.executable, "-c", CHILD, args.problem, algorithm, str(seed)],
                                 check=True, capture_output=True, text=True).stdout
            rec = json.loads(out.strip().splitlines()[-1])
            rows.append({k: rec[k] for k in ("problem", "algorithm", "seed", "solved", "planning_time_s", "pushes",
                                              "rollouts", "ru_maxrss_mb")})
            print(f"{algorithm} seed {seed}: solved {rec['solved']}, {rec['planning_time_s']:.1f} s, "
                  f"{rec['pushes']} pushes, peak RSS {rec['ru_maxrss_mb']:.0f} MB", flush=True)
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    result = {"command": "python benchmarks/trial_memory.py " + " ".join(sys.argv[1:]),
              "machine": {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}, "trials": rows}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print("\n| algorithm | seed | solved | planning time (s) | pushes | rollouts | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['algorithm']} | {r['seed']} | {r['solved']} | {r['planning_time_s']:.1f} | {r['pushes']} | "
              f"{r['rollouts']} | {r['ru_maxrss_mb']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
