"""Success rates of several campaign folders side by side (what each planner change was worth).

    python benchmarks/ablation.py FOLDER1:LABEL1 FOLDER2:LABEL2 ... > benchmarks/ablation.md

Prints a Markdown table: per problem and algorithm, the solved fraction with its 95%
Wilson interval and the median time to solve, for each folder.
"""

from __future__ import annotations

import argparse
import sys

from rearrange_drake.bench.report import _groups, _problem_order, summarize
from rearrange_drake.bench.results import load_campaign
from rearrange_drake.core.errors import InputError


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+", metavar="FOLDER[:LABEL]", help="rearrange bench results folders")
    args = parser.parse_args(argv)
    runs = []
    for arg in args.folders:
        folder, _, label = arg.partition(":")
        try:
            meta, records = load_campaign(folder)
        except InputError as e:
            print(f"ablation.py: {e}", file=sys.stderr)
            return 2
        runs.append((label or folder, folder, meta, _groups(records), records))
    problems = _problem_order([r for run in runs for r in run[4]])
    head = "| problem | algorithm | " + " | ".join(f"{label}" for label, *_ in runs) + " |"
    print(head)
    print("|---|---|" + "---|" * len(runs))
    for p in problems:
        for a in ("ils", "egreedy"):
            cells = []
            for _, _, _, groups, _ in runs:
                rs = groups.get((p, a))
                if not rs:
                    cells.append("–")
                    continue
                s = summarize(rs)
                lo, hi = s["wilson"]
                t = s["median_time_s"]
                ts = "not solved" if t == float("inf") else f"{t:.1f} s"
                cells.append(f"{100 * s['rate']:.0f}% ({s['solved']}/{s['trials']}) [{100 * lo:.0f}, {100 * hi:.0f}], "
                             f"median {ts}")
            print(f"| {p} | {a} | " + " | ".join(cells) + " |")
    print()
    for label, folder, meta, _, _ in runs:
        print(f"- {label}: `{folder}`, command `{meta.get('command', '?')}`" +
              (f". {meta['note']}" if meta.get("note") else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
