"""Closed-loop runs in the Drake station: ``rearrange run`` on whole scenarios, resumable.

Each run is ``rearrange run SCENARIO --seed N --estimator E --out RUNS/SCENARIO-E-N.json`` in its
own process (the run log is rewritten after every push, so a run cut short keeps what it did);
when a run ends (solved, or not solved within the caps), one summary line is appended to the
results file. A (scenario, estimator, seed) already in the results file is not run again; one
whose run log was left by a stopped run (killed, interrupted) goes on from it
(``rearrange run --resume``), so that a run longer than one sitting can be finished in several.
Two runs at a time by default (one per core). Example, from the repository root::

    python benchmarks/closed_loop_drake.py run --scenarios sorting-32,word-icra --seeds 0-4
    python benchmarks/closed_loop_drake.py report > benchmarks/closed_loop_drake_table.md
    python benchmarks/closed_loop_drake.py render benchmarks/results/closed_loop_drake_runs/word-icra-apriltag-0.json \
        --png benchmarks/results/closed_loop_renders/word-icra-apriltag-0.png
    python benchmarks/closed_loop_drake.py progress benchmarks/results/closed_loop_drake_runs/word-icra-apriltag-*.json

The report compares with the paper's Table IV (real robot, epsilon-greedy, 30-minute cap:
Sorting-32 5/5, Word-IcRa 3/5).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "closed_loop_drake.jsonl"
RUNS = HERE / "results" / "closed_loop_drake_runs"
PAPER = {"sorting-32": "5/5", "word-icra": "3/5"}


def seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
    return out


def done_keys(path: Path) -> set[tuple]:
    if not path.is_file():
        return set()
    keys = set()
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by a kill: that run reruns
        keys.add((r["scenario"], r["estimator"], r["seed"]))
    return keys


def resumable(log: Path) -> bool:
    """Whether ``log`` is the log of a stopped run that ``rearrange run --resume`` can go on with."""
    try:
        d = json.loads(log.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and d.get("mode") not in ("solved", "failed") and isinstance(d.get("resume_state"), dict)


def one_run(scenario: str, estimator: str, seed: int, extra: list[str]) -> dict:
    RUNS.mkdir(parents=True, exist_ok=True)
    log = RUNS / f"{scenario}-{estimator}-{seed}.json"
    cmd = [sys.executable, "-m", "rearrange_drake", "run", scenario, "--seed", str(seed), "--estimator", estimator,
           "--out", str(log), "--quiet", *extra]
    if resumable(log):
        cmd += ["--resume", str(log)]
        print(f"{log.name}: resuming the stopped run", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rec = {"scenario": scenario, "estimator": estimator, "seed": seed, "exit_code": proc.returncode,
           "wall_s": round(wall, 1), "summary": proc.stdout.strip().splitlines()[-1:] or [""],
           "stderr_tail": proc.stderr.strip().splitlines()[-3:]}
    if log.is_file():
        d = json.loads(log.read_text())
        pushes = d.get("pushes", [])
        rec.update({k: d.get(k) for k in ("mode", "solved", "reason", "objects_at_goal", "num_objects", "pushes_sent",
                                          "pushes_done", "pushes_aborted", "replans", "repairs", "sim_time_s",
                                          "wall_time_s", "final_objects_at_goal", "goal_position_error_mm",
                                          "goal_yaw_error_deg")})
        rec["planning_wall_s"] = round(sum(p["planning_wall_s"] or 0 for p in pushes), 2)
        rec["segments"] = len(d.get("segments") or [None])  # more than 1: resumed
        if rec["segments"] > 1:  # all parts (this process ran only the last)
            rec["wall_s"] = d.get("wall_time_s", rec["wall_s"])
        rec["faults"] = sorted({p["fault"] for p in pushes if p["fault"]})
    return rec


def cmd_run(args) -> int:
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    have = done_keys(out)
    todo = [(s, e, n) for s in args.scenarios.split(",") for e in args.estimators.split(",") for n in seeds(args.seeds)
            if (s, e, n) not in have]
    print(f"{len(todo)} runs to do ({len(have)} already in {out})", file=sys.stderr, flush=True)
    extra = ["--max-sim-s", str(args.max_sim_s)]
    with ThreadPoolExecutor(max_workers=args.workers) as pool, out.open("a") as f:
        futures = [pool.submit(one_run, s, e, n, extra) for s, e, n in todo]
        for fut in futures:
            rec = fut.result()
            if rec.get("mode") not in ("solved", "failed"):  # stopped or crashed: no result (a stopped run resumes)
                print(json.dumps({k: rec.get(k) for k in ("scenario", "estimator", "seed", "exit_code", "mode",
                                                          "pushes_sent", "stderr_tail")}), file=sys.stderr, flush=True)
                continue
            rec["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
            f.write(json.dumps(rec) + "\n")
            f.flush()
            os.fsync(f.fileno())
            print(json.dumps({k: rec.get(k) for k in ("scenario", "estimator", "seed", "mode", "pushes_sent",
                                                      "sim_time_s", "wall_s")}), file=sys.stderr, flush=True)
    return 0


def cmd_report(args) -> int:
    rows = [json.loads(line) for line in Path(args.out).read_text().splitlines() if line.strip()]
    print("| scenario | estimator | seed | solved | at goal | pushes | replans | repairs | aborted | "
          "simulated s | wall s | goal error mean / max (mm) | yaw error mean (deg) | parts | reason |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["scenario"], r["estimator"], r["seed"])):
        pe = r.get("goal_position_error_mm") or {}
        ye = r.get("goal_yaw_error_deg") or {}
        fmt = (lambda v: "-" if v is None else f"{v:.1f}")
        print(f"| {r['scenario']} | {r['estimator']} | {r['seed']} | {'yes' if r.get('solved') else 'no'} | "
              f"{r.get('final_objects_at_goal')}/{r.get('num_objects')} | {r.get('pushes_sent')} | {r.get('replans')} | "
              f"{r.get('repairs')} | {r.get('pushes_aborted')} | {fmt(r.get('sim_time_s'))} | {fmt(r.get('wall_s'))} | "
              f"{fmt(pe.get('mean'))} / {fmt(pe.get('max'))} | {fmt(ye.get('mean'))} | {r.get('segments', 1)} | "
              f"{r.get('reason') or ''} |")
    by = {}
    for r in rows:
        by.setdefault((r["scenario"], r["estimator"]), []).append(bool(r.get("solved")))
    print()
    for (s, e), v in sorted(by.items()):
        print(f"- {s} ({e}): {sum(v)}/{len(v)} solved (paper, Table IV: {PAPER.get(s, '-')})")
    return 0


def cmd_render(args) -> int:
    """Draw a run log's task: the initial state next to the blocks' poses at the end of the log
    (``blocks``: the final estimate, or the simulator's poses with ``--estimator ground_truth``),
    with the executed pushes (grey greedy, red random)."""
    import numpy as np

    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.core.render import render_task

    log = json.loads(Path(args.log).read_text())
    task = load_problem(log["problem_file"]).make_task(int(log["seed"]))
    final = np.array([b["pose"] for b in log["blocks"]], dtype=float)
    pushes = [p for p in log["pushes"] if p.get("start") is not None and not p.get("fault")] if args.pushes else None
    title = (f"{log['target']} ({log['estimator']}, seed {log['seed']}): {log['mode']} after {log['pushes_sent']} pushes, "
             f"{log['sim_time_s']:.0f} simulated s; poses: {log.get('final_source', 'estimate')}")
    print(render_task(task, task.initial_state, final, args.png, title=title, pushes=pushes))
    return 0


def cmd_progress(args) -> int:
    """Per run log, how the count of objects at goal changed over the pushes of each kind: the
    push greedy or random, and sent by following the plan, by a repair or by a replan (the
    log's ``greedy`` and ``kind``): pushes, net change, gains, losses (and pushes that lost).
    ``--first N``: only the first N pushes of each log (to compare runs of different lengths)."""
    print("| log | pushes | kind | pushes of the kind | net change at goal | gained | lost | pushes that lost |")
    print("|---|---|---|---|---|---|---|---|")
    for path in args.logs:
        log = json.loads(Path(path).read_text())
        pushes = log.get("pushes", [])[:args.first] if args.first else log.get("pushes", [])
        prev, by = 0, {}
        for p in pushes:
            if p.get("objects_at_goal") is None:
                continue
            key = f"{'greedy' if p.get('greedy') else 'random'}, {p.get('kind')}"
            by.setdefault(key, []).append(p["objects_at_goal"] - prev)
            prev = p["objects_at_goal"]
        for key, v in sorted(by.items()):
            print(f"| {Path(path).stem} | {len(pushes)} | {key} | {len(v)} | {sum(v):+d} | {sum(x for x in v if x > 0)} | "
                  f"{-sum(x for x in v if x < 0)} | {sum(1 for x in v if x < 0)} |")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--scenarios", default="sorting-32,word-icra")
    r.add_argument("--estimators", default="apriltag")
    r.add_argument("--seeds", default="0-4")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--max-sim-s", type=float, default=1800.0)
    r.add_argument("--out", default=str(RESULTS))
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report")
    p.add_argument("--out", default=str(RESULTS))
    p.set_defaults(func=cmd_report)
    g = sub.add_parser("render", help="draw a run log's initial and last states as a PNG")
    g.add_argument("log")
    g.add_argument("--png", required=True)
    g.add_argument("--pushes", action="store_true", help="draw the executed pushes on the last state")
    g.set_defaults(func=cmd_render)
    q = sub.add_parser("progress", help="changes of the count at goal by kind of push (greedy / random; follow / "
                                        "repair / replan)")
    q.add_argument("logs", nargs="+")
    q.add_argument("--first", type=int, default=0, help="only each log's first N pushes (0: all)")
    q.set_defaults(func=cmd_progress)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
