"""A first look at the planners on the paper's five simulated problems.

Runs ``Planner.plan`` (the same code path as ``rearrange plan``) at the paper's time
limits for a few seeds per problem and algorithm, one trial at a time on one core, and
writes ``benchmarks/first_look.md`` and ``benchmarks/results/first_look.jsonl``.
Trial N of both algorithms uses seed N (the same initial state); Character takes the
letters in turn (seed N -> letter N mod 26, in the order of ``LETTERS``).

    python benchmarks/first_look.py --seeds 4 --sorting100-seeds 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import string
import time
from pathlib import Path

import numba

from rearrange_drake.core.planning import Planner
from rearrange_drake.core.problem_file import load_problem

HERE = Path(__file__).resolve().parent
PROBLEMS = ["singulate-33", "separate-25", "character", "sorting-24", "sorting-100"]
PAPER_ILS = {"singulate-33": 95, "separate-25": 100, "character": 96, "sorting-24": 97, "sorting-100": 100}
PAPER_EGREEDY = {"singulate-33": 96, "separate-25": 100, "character": 54, "sorting-24": 89, "sorting-100": 60}
LETTERS = "MWNHEAKXRGBSDUTPOQVZYFLCIJ"  # a mixed order, so a few seeds see hard and easy letters
assert sorted(LETTERS) == list(string.ascii_uppercase)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run_trial(name: str, algorithm: str, seed: int) -> dict:
    problem_name = f"character-{LETTERS[seed % 26]}" if name == "character" else name
    task = load_problem(problem_name).make_task(seed)
    planner = Planner(task, algorithm=algorithm)
    planner.warmup()
    r = planner.plan(seed=seed)
    return {"problem": name, "file": problem_name, "algorithm": algorithm, "seed": seed, "solved": r.solved,
            "objects_at_goal": r.objects_at_goal, "num_objects": r.num_objects, "pushes": r.num_pushes,
            "time_s": round(r.planning_time_s, 3), "time_limit_s": task.problem.planner.time_limit_s,
            "rollouts": r.rollouts, "rollouts_per_s": round(r.rollouts / max(r.planning_time_s, 1e-9), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--sorting100-seeds", type=int, default=2)
    ap.add_argument("--problems", default=",".join(PROBLEMS))
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (default: the first allowed)")
    ap.add_argument("--name", default="first_look", help="output file stem")
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0)) if args.cpu is None else args.cpu})
    except (AttributeError, OSError):
        pass
    out = HERE / "results" / f"{args.name}.jsonl"
    out.parent.mkdir(exist_ok=True)
    rows = []
    with out.open("w") as f:
        for name in args.problems.split(","):
            seeds = args.sorting100_seeds if name == "sorting-100" else args.seeds
            for seed in range(seeds):
                for algorithm in ("ils", "egreedy"):
                    row = run_trial(name, algorithm, seed)
                    rows.append(row)
                    f.write(json.dumps(row) + "\n")
                    f.flush()
                    print(json.dumps(row), flush=True)
    write_markdown(rows, args)


def write_markdown(rows: list[dict], args) -> None:
    lines = [
        "# First look: ILS and epsilon-greedy on the paper's problems",
        "",
        f"Command: `python benchmarks/first_look.py --seeds {args.seeds} --sorting100-seeds {args.sorting100_seeds} "
        f"--problems {args.problems} --name {args.name}`",
        f"(date {time.strftime('%Y-%m-%d')}; one trial at a time pinned to one core of a {os.cpu_count()}-core "
        f"{cpu_model()}; Python {platform.python_version()}, numba {numba.__version__}; the paper used a "
        "16-thread i7-7820X). Paper time limits: 20, 20, 20, 30, 600 s. Seed N = trial N for both algorithms.",
        "This is a handful of trials, not the statistical reproduction of Tables II/III (next issue).",
        "",
        "| problem | algorithm | solved | objects at goal | median pushes | median time to solve (s) | rollouts/s | paper success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["problem"] for r in rows):
        for alg in ("ils", "egreedy"):
            rs = [r for r in rows if r["problem"] == name and r["algorithm"] == alg]
            if not rs:
                continue
            solved = [r for r in rs if r["solved"]]
            at = sum(r["objects_at_goal"] for r in rs) / sum(r["num_objects"] for r in rs)
            pushes = statistics.median(r["pushes"] for r in rs)
            tsolve = f"{statistics.median(r['time_s'] for r in solved):.2f}" if solved else "-"
            rate = statistics.median(r["rollouts_per_s"] for r in rs)
            paper = (PAPER_ILS if alg == "ils" else PAPER_EGREEDY)[name]
            letters = ""
            if name == "character":
                letters = " (" + ", ".join(f"{r['file'][-1]}{'' if r['solved'] else ' x'}" for r in rs) + ")"
            lines.append(f"| {name}{letters} | {alg} | {len(solved)}/{len(rs)} | {100 * at:.1f}% | {pushes:g} | "
                         f"{tsolve} | {rate:.0f} | {paper}% |")
    lines += ["", f"Raw rows: `benchmarks/results/{args.name}.jsonl`. An `x` after a letter marks an unsolved trial.", ""]
    (HERE / f"{args.name}.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
