"""The generality suite's table: success (95% Wilson), median time to solve and pushes per problem.

Reads one or more ``rearrange bench`` results folders over ``problems/suite`` and prints a
Markdown table, one row per problem in the suite's order (category by category). From the
repository root::

    rearrange bench --problems $(ls problems/suite/*.yaml | grep -v 'sort-[23]00' | paste -sd,) \\
        --algorithms ils --trials 10 --out benchmarks/results/generality
    python benchmarks/generality.py benchmarks/results/generality [more folders] > table.md

A problem counts as passing when at least 95% of its trials solved (10 of 10 for 10 trials);
with fewer than 10 trials it gets no verdict.
Median time to solve counts unsolved trials as never solving ('not solved' when half or more
did not); median pushes are over solved trials.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rearrange_drake.bench.results import read_trials  # noqa: E402
from rearrange_drake.bench.stats import censored_quantile, median, wilson_interval  # noqa: E402

MIN_TRIALS = 10  # fewer trials than this: no pass / fail verdict
ORDER = ("singulate", "separate", "reposition", "character", "word", "sort")


def rows(folders: list[str]) -> list[dict]:
    by_problem: dict[str, list[dict]] = defaultdict(list)
    for folder in folders:
        for r in read_trials(Path(folder) / "trials.jsonl"):
            by_problem[Path(r["problem"]).stem].append(r)
    out = []
    for name, trials in by_problem.items():
        solved = [t for t in trials if t.get("solved")]
        n, k = len(trials), len(solved)
        lo, hi = wilson_interval(k, n)
        times = [t.get("time_to_solve_s") if t.get("solved") else None for t in trials]
        med = censored_quantile(times, 0.5)
        out.append({
            "problem": name, "blocks": trials[0].get("num_blocks"), "objects": trials[0].get("num_objects"),
            "limit_s": trials[0].get("time_limit_s"), "solved": k, "trials": n, "lo": lo, "hi": hi,
            "median_time_s": med, "median_pushes": median([t["pushes"] for t in solved]) if solved else None,
            "at_goal": sum(t.get("objects_at_goal") or 0 for t in trials) / max(1, sum(t.get("num_objects") or 0
                                                                                     for t in trials)),
            "passes": k >= 0.95 * n if n >= MIN_TRIALS else None,
        })
    key = {c: i for i, c in enumerate(ORDER)}
    out.sort(key=lambda r: (next((key[c] for c in ORDER if r["problem"].startswith(c)), len(ORDER)),
                            r["blocks"] or 0, r["problem"]))
    return out


def verdict(passes: bool | None, trials: int) -> str:
    if passes is None:
        return f"– (only {trials} trials)"
    return "yes" if passes else "**no**"


def table(rs: list[dict]) -> str:
    lines = ["| problem | blocks (with goals) | limit (s) | success [95% Wilson] | median time to solve (s) | "
             "median pushes (solved) | % objects at goal | passes (>= 95%) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rs:
        med = "not solved" if r["median_time_s"] == float("inf") else f"{r['median_time_s']:.1f}"
        pushes = "–" if r["median_pushes"] is None else f"{r['median_pushes']:.0f}"
        lines.append(f"| {r['problem']} | {r['blocks']} ({r['objects']}) | {r['limit_s']:g} | "
                     f"{r['solved']}/{r['trials']} [{100 * r['lo']:.0f}%, {100 * r['hi']:.0f}%] | {med} | {pushes} | "
                     f"{100 * r['at_goal']:.1f}% | {verdict(r['passes'], r['trials'])} |")
    judged = [r for r in rs if r["passes"] is not None]
    lines.append("")
    lines.append(f"{sum(r['passes'] for r in judged)} of {len(judged)} problems with {MIN_TRIALS} or more trials pass"
                 + (f"; {len(rs) - len(judged)} had fewer trials." if len(judged) < len(rs) else "."))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", help="rearrange bench results folders")
    args = parser.parse_args(argv)
    print(table(rows(args.folders)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
