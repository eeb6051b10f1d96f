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
    python benchmarks/closed_loop_drake.py disturbances benchmarks/results/closed_loop_drake_runs/word-icra-ground_truth-2.json
    python benchmarks/closed_loop_drake.py lengths benchmarks/results/closed_loop_drake_runs/word-icra-*-2*.json
    python benchmarks/closed_loop_drake.py motion benchmarks/results/closed_loop_drake_runs/sorting-32-apriltag-*.json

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
from types import SimpleNamespace

from rearrange_drake.commands.options import non_negative_number
from rearrange_drake.core.errors import InputError

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "closed_loop_drake.jsonl"
RUNS = HERE / "results" / "closed_loop_drake_runs"
PAPER = {"sorting-32": "5/5", "word-icra": "3/5"}


def _read_json(path) -> dict:
    """A run log (or another JSON file): a one-line InputError naming it if it is not JSON."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise InputError(str(path), "", f"not valid JSON ({exc})") from None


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
    except (OSError, ValueError):  # missing or not JSON: not a log to resume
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
        d = _read_json(log)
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
    extra = ["--max-sim-s", str(args.max_sim_s)] + (["--log-states"] if args.log_states else [])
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

    log = _read_json(args.log)
    task = load_problem(log["problem_file"]).make_task(int(log["seed"]))
    if args.push is not None:
        p = next((p for p in log["pushes"] if p.get("index") == args.push), None)
        if p is None or p.get("before") is None or p.get("observed") is None:
            print(f"{args.log}: pushes: push {args.push} has no logged states (run with --log-states)", file=sys.stderr)
            return 2
        title = (f"{log['target']} ({log['estimator']}, seed {log['seed']}), push {args.push} ({p['kind']}, "
                 f"{'greedy' if p['greedy'] else 'random'}): lost {p.get('lost')}, not predicted "
                 f"{p.get('lost_unpredicted')}, gained {p.get('gained')}")
        print(render_task(task, np.array(p["before"], dtype=float), np.array(p["observed"], dtype=float), args.png,
                          title=title, pushes=[p], labels=("decided from", "observed after"), pushes_on_first=True))
        return 0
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
    Logs that name the blocks each push took out of and brought into their goals (``lost``,
    ``gained``, ``lost_unpredicted``) count those blocks, and how many of the lost ones the
    surrogate's prediction still had at goal; older logs count the net change of each push
    (and the unpredicted losses of the pushes that name them). ``--first N``: only the first N pushes of each log (to compare
    runs of different lengths); ``--from N``: only the pushes from push N on (e.g. after the push a
    resumed copy of the run branched at). ``--by-algorithm``: split each kind by the algorithm that planned
    the push (the log's ``planned_by``; logs written before it was recorded: ``?``)."""
    print("| log | pushes counted | kind | pushes of the kind | net change at goal | gained | lost | pushes that lost | "
          "lost, not predicted |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in args.logs:
        log = _read_json(path)
        pushes = log.get("pushes", [])[:args.first] if args.first else log.get("pushes", [])
        prev, by, counted = 0, {}, 0
        for p in pushes:
            if p.get("objects_at_goal") is None:
                continue
            if p.get("index", 0) < args.start:
                prev = p["objects_at_goal"]
                continue
            counted += 1
            key = f"{'greedy' if p.get('greedy') else 'random'}, {p.get('kind')}"
            if args.by_algorithm:
                key += f", {p.get('planned_by') or '?'}"
            if isinstance(p.get("lost"), list):
                change = (len(p["gained"]), len(p["lost"]), len(p["lost_unpredicted"]))
            else:
                d = p["objects_at_goal"] - prev
                change = (max(d, 0), max(-d, 0), None)
            by.setdefault(key, []).append(change)
            prev = p["objects_at_goal"]
        for key, v in sorted(by.items()):
            gained, lost = sum(c[0] for c in v), sum(c[1] for c in v)
            logged = [c[2] for c in v if c[2] is not None]
            unpredicted = str(sum(logged)) if len(logged) == len(v) else (
                f"{sum(logged)} (of {len(logged)} pushes logged)" if logged else "–")
            print(f"| {Path(path).stem} | {counted} | {key} | {len(v)} | {gained - lost:+d} | {gained} | {lost} | "
                  f"{sum(1 for c in v if c[1] > 0)} | {unpredicted} |")
    return 0


def cmd_motion(args) -> int:
    """Per run log, the simulated time of each push's motion (``t_end_s - t_sent_s``: transit,
    descent, push, lift, back-offs), median / p90 / total, over all its pushes and split by the
    fence's turn from the push before (more than 45 degrees: a quarter turn of the wrist), and
    the transit between pushes (from where one ended to where the next started; problem units
    scaled by the log's ``units``). ``--fit``: a least-squares fit, over the pushes of all the
    logs that had no fault or back-off, of the motion time on the transit distance, the fence's
    turn and the distance pushed."""
    import math
    import statistics

    from types import SimpleNamespace

    from rearrange_drake.core.planning.transit import end_pose, fence_turn_rad, transit_cost

    def q(v, f):
        if not v:
            return "–"
        v = sorted(v)
        return f"{v[min(len(v) - 1, int(round(f * (len(v) - 1))))]:.2f}"

    rows, times = [], []  # (1, transit mm, turn rad, pushed mm), motion s: for --fit
    print("| log | pushes | motion median / p90 (s) | motion total (s) | quarter turns | "
          "same axis: median (s) | quarter turn: median (s) | transit median (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for path in args.logs:
        log = _read_json(path)
        pushes = [p for p in log.get("pushes", []) if p.get("t_end_s") is not None]
        if args.first:
            pushes = pushes[:args.first]
        mm = 1000.0 * float((log.get("units") or {}).get("meters_per_unit", 0.001))
        motion = [p["t_end_s"] - p["t_sent_s"] for p in pushes]
        same, turn, transit = [], [], []
        for a, b in zip(pushes, pushes[1:]):
            m = b["t_end_s"] - b["t_sent_s"]
            rad = fence_turn_rad(a["direction"], b["direction"])
            (turn if rad > math.pi / 4 else same).append(m)
            pa, pb = SimpleNamespace(**a), SimpleNamespace(**b)  # start, direction: as a Push
            transit.append(transit_cost(end_pose(pa, a["distance"]), pb, 0.0) * mm)
            if not b.get("fault") and not b.get("retries"):
                rows.append([1.0, transit[-1], rad, b["distance"] * mm])
                times.append(m)
        med = (lambda v: f"{statistics.median(v):.2f}" if v else "–")
        print(f"| {Path(path).stem} | {len(pushes)} | {med(motion)} / {q(motion, 0.9)} | {sum(motion):.1f} | "
              f"{len(turn)} of {len(turn) + len(same)} | {med(same)} | {med(turn)} | {med(transit)} |")
    if args.fit and len(rows) >= 4:
        import numpy as np
        c, *_ = np.linalg.lstsq(np.array(rows), np.array(times), rcond=None)
        resid = np.array(times) - np.array(rows) @ c
        print(f"\nleast squares over {len(rows)} pushes without faults or back-offs: motion (s) = {c[0]:.3f} "
              f"+ {c[1] * 100:.3f} per 100 mm of transit + {c[2]:.3f} per rad of fence turn "
              f"+ {c[3] * 100:.3f} per 100 mm pushed (residual std {resid.std():.3f} s)")
    return 0


LENGTH_BINS = (0.0, 10.0, 20.0, 35.0, 50.0, 70.0, 90.0, 101.0)


def cmd_lengths(args) -> int:
    """Greedy and random pushes of all the logs together by the distance the pusher travelled
    (problem units; the bins are ``--bins``): pushes, the largest block position error against
    the prediction (median and 90th percentile, mm), and the blocks they brought into and took
    out of their goals (logs that name them: ``gained`` / ``lost``). ``--by-kind`` splits the
    greedy pushes into those followed from a plan and those sent by a replan or a repair."""
    rows = []
    for path in args.logs:
        for p in _read_json(path).get("pushes", []):
            if (p.get("fault") or p.get("distance") is None or p.get("prediction_error_max_mm") is None
                    or not isinstance(p.get("lost"), list)):
                continue
            group = "greedy" if p.get("greedy") else "random"
            if args.by_kind and p.get("greedy"):
                group += ", followed" if p.get("kind") == "follow" else ", after a replan or repair"
            rows.append((group, float(p["distance"]), float(p["prediction_error_max_mm"]),
                         len(p["gained"]), len(p["lost"])))
    print("| pushes | distance (units) | count | largest error median / p90 (mm) | gained | lost | net per push |")
    print("|---|---|---|---|---|---|---|")
    for group in sorted({r[0] for r in rows}):
        for lo, hi in zip(args.bins[:-1], args.bins[1:]):
            sel = [r for r in rows if r[0] == group and lo <= r[1] < hi]
            if not sel:
                continue
            err = sorted(r[2] for r in sel)
            gained, lost = sum(r[3] for r in sel), sum(r[4] for r in sel)
            p90 = err[min(len(err) - 1, int(0.9 * len(err)))]
            print(f"| {group} | {lo:g}-{hi:g} | {len(sel)} | {err[len(err) // 2]:.1f} / {p90:.1f} | {gained} | {lost} | "
                  f"{(gained - lost) / len(sel):+.3f} |")
    return 0


SWEEP_CLASSES = ("engaged", "grazed", "near miss", "clear")


def sweep_classes(problem, before, push, *, graze: float = 3.0, near: float = 3.0) -> list[str]:
    """How the pusher's straight sweep of ``push`` (a run-log push: ``start``, ``direction``,
    ``distance``, problem units) meets each block of state ``before`` (n, 3): ``engaged`` (the
    face overlaps the block by ``graze`` or more across the direction of motion), ``grazed``
    (by less), ``near miss`` (the sweep passes within ``near`` of the block), else ``clear``.
    Blocks the sweep does not reach along the direction of motion are clear. The pusher only:
    blocks carried by other blocks are not counted."""
    import numpy as np

    from rearrange_drake.core.geometry import box_corners

    d = np.array(push["direction"][:2], dtype=float)
    n = np.array([-d[1], d[0]])
    s0 = np.array(push["start"][:2], dtype=float)
    half_l, half_t = 0.5 * problem.pusher.length, 0.5 * problem.pusher.thickness
    lo, hi = s0 @ d - half_t, s0 @ d + float(push["distance"]) + half_t
    c0 = s0 @ n
    out = []
    for pose, size in zip(np.asarray(before, dtype=float), problem.block_sizes):
        corners = box_corners(pose, size)
        a, b = corners @ d, corners @ n
        if a.max() <= lo or a.min() >= hi:
            out.append("clear")
            continue
        overlap = min(b.max(), c0 + half_l) - max(b.min(), c0 - half_l)
        out.append("engaged" if overlap >= graze else "grazed" if overlap > 0 else
                   "near miss" if overlap > -near else "clear")
    return out


def cmd_losses(args) -> int:
    """Over the pushes of run logs written with ``--log-states``: the blocks at goal before each
    push; the one the push is aimed at (the block the prediction moves most) on its own row, the
    others by how the pusher's sweep met them (:func:`sweep_classes`) and by whether the
    prediction moved them (by ``--still`` problem units or more); how many lost their goal, and
    how many of those the prediction still had at goal."""
    import numpy as np

    from rearrange_drake.core.goals import Goals
    from rearrange_drake.core.problem_file import load_problem

    counts: dict = {}
    for path in args.logs:
        log = _read_json(path)
        task = load_problem(log["problem_file"]).make_task(int(log["seed"]))
        goals = Goals(task)
        for p in log["pushes"]:
            if p.get("before") is None or p.get("observed") is None or p.get("predicted") is None or p.get("fault"):
                continue
            before, observed, predicted = (np.array(p[k], dtype=float) for k in ("before", "observed", "predicted"))
            at, after, kept = (goals.status(x)[0] for x in (before, observed, predicted))
            moved = np.linalg.norm(predicted[:, :2] - before[:, :2], axis=1)
            aimed = int(np.argmax(moved))
            for k, cls in enumerate(sweep_classes(task.problem, before, p, graze=args.graze, near=args.near)):
                if not at[k]:
                    continue
                keys = ((("pushed block", "aimed"),) if k == aimed else
                        (("sweep", cls), ("prediction", "moved" if moved[k] >= args.still else "still")))
                for key in keys:
                    c = counts.setdefault(key, [0, 0, 0])
                    c[0] += 1
                    c[1] += int(not after[k])
                    c[2] += int(not after[k] and kept[k])
    print(f"Blocks at goal before a push: the pushed block, and the others by how the pusher's sweep met them (grazed: "
          f"overlap under {args.graze:g}, near miss: within {args.near:g} problem units), and by whether the "
          f"prediction moved them ({args.still:g} units or more):", "",
          "| block-pushes | class | count | lost their goal | of those, the prediction kept at goal |",
          "|---|---|---|---|---|", sep="\n")
    for key in ([("pushed block", "aimed")] + [("sweep", c) for c in SWEEP_CLASSES]
                + [("prediction", "moved"), ("prediction", "still")]):
        n, lost, unpredicted = counts.get(key, [0, 0, 0])
        rate = f" ({100 * lost / n:.1f}%)" if n else ""
        print(f"| {key[0]} | {key[1]} | {n} | {lost}{rate} | {unpredicted} |")
    return 0


def cmd_disturbances(args) -> int:
    """Over the pushes of run logs written with ``--log-states``: each push rolled out again on
    the planner's surrogate from the state it was decided from, the blocks at goal it moves by
    more than a third of their tolerance (other than the block it moves most, taken as its
    target: the log does not name it), and what the push did to the count at goal in the plant.
    Then, for penalties c, the pushes a greedy step with ``disturb_penalty: c`` would not have
    executed (it lowered the surrogate's cost by less than c per disturbed block) and what those
    did in the plant. ``--kind`` keeps only greedy or random pushes; ``--alternatives K`` also
    samples, from each push's state, K random pushes as the planner's sampler would (seeded) and
    counts the states in which one of them disturbs no block at goal (``random_candidates``);
    ``--margin M`` also rolls each greedy push out again with its start shifted M problem units to
    either side across its direction (over the distance it travelled) and splits the pushes by
    the most blocks at goal any of the three disturbs (``closed_loop.head_disturb_margin_m``)."""
    import numpy as np

    from rearrange_drake.core.goals import Goals
    from rearrange_drake.core.planning.planner import Planner, set_regions
    from rearrange_drake.core.planning.policy import DISTURB_FRACTION, disturbance_distances, disturbed_blocks
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.core.surrogate.registry import make_engine

    rows = []  # (surrogate gain, disturbed count, gained, lost, disturbed with the margin or None)
    alternatives = []  # (valid alternatives, of those disturbing no block at goal)
    rng = np.random.default_rng(0)
    for path in args.logs:
        log = _read_json(path)
        task = load_problem(log["problem_file"]).make_task(int(log["seed"]))
        goals = Goals(task)
        engine = make_engine("quasistatic", task, block_region="workspace")
        anywhere = (-1e9, 1e9, -1e9, 1e9)  # the logged push as it was sent: no region caps it
        set_regions(engine, pusher_bounds=anywhere, block_bounds=anywhere)
        planner = Planner(task) if args.alternatives else None
        margined = Planner(task, engine=engine).policy if args.margin else None
        move = disturbance_distances(goals.arrays)
        for p in log["pushes"]:
            if p.get("before") is None or p.get("observed") is None or p.get("fault"):
                continue
            if args.kind != "all" and bool(p.get("greedy")) != (args.kind == "greedy"):
                continue
            before, observed = (np.array(p[k], dtype=float) for k in ("before", "observed"))
            r = engine.push(before, p["start"][:2], p["direction"][:2], float(p["distance"]), greedy=False)
            (at, target), after = goals.status(before), goals.status(observed)[0]
            aimed = int(np.argmax(np.hypot(*(r.state[:, :2] - before[:, :2]).T)))  # the log does not name it
            shifted = None
            if margined is not None and p.get("greedy"):
                push = SimpleNamespace(start=p["start"][:2], direction=p["direction"][:2], block=aimed)
                shifted = int(margined.disturbed_with_margin(before, at, r.state[None], [push],
                                                             np.array([float(p["distance"])]), margin=args.margin)[0])
            rows.append((float(goals.cost(before)) - r.cost, int(disturbed_blocks(before, at, r.state[None], [aimed],
                                                                                  move)[0]),
                         int(np.sum(~at & after)), int(np.sum(at & ~after)), shifted))
            if planner is not None:  # the policy's own random_candidates draw, without its choice
                pushes = planner.policy.candidates(before, at, target, rng, greedy=False, count=args.alternatives)
                b = planner.policy.rollouts(before, pushes, greedy=False) if pushes else None
                ok = np.zeros(0, dtype=bool) if b is None else b.valid & (b.distance > 0.0)
                calm = 0 if b is None else int(np.sum(ok & (disturbed_blocks(
                    before, at, b.states, [q.block for q in pushes], move) == 0)))
                alternatives.append((int(ok.sum()), calm))
    if not rows:
        print("no pushes with states (run logs written with --log-states)")
        return 1
    print(f"{args.kind} pushes: {len(rows)}")
    print("Pushes by the blocks at goal the surrogate has them disturb (moved by more than "
          f"{DISTURB_FRACTION:.2g} of their tolerance), and what they did in the plant:", "",
          "| blocks at goal disturbed | pushes | gained | lost | net per push |", "|---|---|---|---|---|", sep="\n")
    for k in range(4):
        sel = [r for r in rows if min(r[1], 3) == k]
        if sel:
            g, lost = sum(r[2] for r in sel), sum(r[3] for r in sel)
            print(f"| {k if k < 3 else '3 or more'} | {len(sel)} | {g} | {lost} | {(g - lost) / len(sel):+.3f} |")
    print("", "Pushes a greedy step with disturb_penalty c would not have executed (surrogate gain at most c per "
          "disturbed block):", "", "| c (cost units) | pushes | their gained / lost in the plant | net of the other "
          "pushes |", "|---|---|---|---|", sep="\n")
    for c in args.penalties:
        out = [r for r in rows if r[1] and r[0] <= c * r[1]]
        rest = [r for r in rows if not (r[1] and r[0] <= c * r[1])]
        print(f"| {c:g} | {len(out)} of {len(rows)} | {sum(r[2] for r in out)} / {sum(r[3] for r in out)} | "
              f"{sum(r[2] - r[3] for r in rest):+d} |")
    with_margin = [r for r in rows if r[4] is not None]
    if with_margin:
        print("", f"Greedy pushes by the blocks at goal they disturb as sent and with the start shifted "
              f"{args.margin:g} units to either side (the most of the three), and what they did in the plant:", "",
              "| disturbed as sent | disturbed with the margin | pushes | gained | lost | net per push |",
              "|---|---|---|---|---|---|", sep="\n")
        for nominal in (0, 1):
            for k in range(4):
                sel = [r for r in with_margin if min(r[1], 1) == nominal and min(r[4], 3) == k]
                if sel:
                    g, lost = sum(r[2] for r in sel), sum(r[3] for r in sel)
                    print(f"| {'0' if nominal == 0 else '1 or more'} | {k if k < 3 else '3 or more'} | {len(sel)} | "
                          f"{g} | {lost} | {(g - lost) / len(sel):+.3f} |")
        calm = [r for r in with_margin if r[4] == 0]
        rest = [r for r in with_margin if r[4] > 0]
        print("", f"None disturbed with the margin: {len(calm)} pushes, gained {sum(r[2] for r in calm)}, lost "
              f"{sum(r[3] for r in calm)}; the other {len(rest)}: gained {sum(r[2] for r in rest)}, lost "
              f"{sum(r[3] for r in rest)}", sep="\n")
    if alternatives:
        valid = np.array([a[0] for a in alternatives])
        calm = np.array([a[1] for a in alternatives])
        share = calm / np.maximum(valid, 1)
        print("", f"{args.alternatives} random pushes sampled from each push's state (seeded): valid median "
              f"{np.median(valid):g}; states with one that disturbs no block at goal: {int(np.sum(calm > 0))} of "
              f"{len(alternatives)}; share of the valid ones that disturb none: mean {share.mean():.2f}", sep="\n")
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
    r.add_argument("--log-states", action="store_true",
                   help="rearrange run --log-states: each push's block states in the run logs (render --push)")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report")
    p.add_argument("--out", default=str(RESULTS))
    p.set_defaults(func=cmd_report)
    g = sub.add_parser("render", help="draw a run log's initial and last states as a PNG")
    g.add_argument("log")
    g.add_argument("--png", required=True)
    g.add_argument("--pushes", action="store_true", help="draw the executed pushes on the last state")
    g.add_argument("--push", type=int, default=None, metavar="N",
                   help="draw push N instead: the state it was decided from (with the push) and the one observed "
                        "after it (logs written with --log-states)")
    g.set_defaults(func=cmd_render)
    q = sub.add_parser("progress", help="changes of the count at goal by kind of push (greedy / random; follow / "
                                        "repair / replan)")
    q.add_argument("logs", nargs="+")
    q.add_argument("--first", type=int, default=0, help="only each log's first N pushes (0: all)")
    q.add_argument("--from", dest="start", type=int, default=0, metavar="N",
                   help="only the pushes from push N on (0: all)")
    q.add_argument("--by-algorithm", action="store_true", help="split by the algorithm that planned each push")
    q.set_defaults(func=cmd_progress)
    n = sub.add_parser("lengths", help="pushes by the distance travelled: prediction error, blocks gained and lost")
    n.add_argument("logs", nargs="+")
    n.add_argument("--bins", type=lambda t: [float(v) for v in t.split(",")], default=list(LENGTH_BINS),
                   help="bin edges of the distance travelled (problem units, comma-separated)")
    n.add_argument("--by-kind", action="store_true", help="split greedy pushes into followed and replanned")
    n.set_defaults(func=cmd_lengths)
    o = sub.add_parser("motion", help="simulated time per push's motion, split by the fence's quarter turns")
    o.add_argument("logs", nargs="+")
    o.add_argument("--first", type=int, default=0, help="only each log's first N pushes (0: all)")
    o.add_argument("--fit", action="store_true", help="fit motion time to transit, fence turn and push distance")
    o.set_defaults(func=cmd_motion)
    w = sub.add_parser("losses", help="blocks at goal lost, by how the pusher's sweep met them and whether the "
                                      "prediction moved them (logs with --log-states)")
    w.add_argument("logs", nargs="+")
    w.add_argument("--graze", type=float, default=3.0, help="overlap (problem units) under which a contact is a graze")
    w.add_argument("--near", type=float, default=3.0, help="gap (problem units) under which a sweep is a near miss")
    w.add_argument("--still", type=float, default=0.5, help="predicted motion (problem units) under which a block "
                                                             "counts as still")
    w.set_defaults(func=cmd_losses)
    z = sub.add_parser("disturbances", help="pushes by the blocks at goal the surrogate has them move, and what they "
                                            "did in the plant (logs with --log-states)")
    z.add_argument("logs", nargs="+")
    z.add_argument("--penalties", type=lambda t: [float(v) for v in t.split(",")], default=[1.0, 3.0, 10.0],
                   help="disturb_penalty values to count the pushes of (cost units, comma-separated)")
    z.add_argument("--kind", choices=("all", "greedy", "random"), default="all", help="which pushes to count")
    z.add_argument("--alternatives", type=int, default=0, metavar="K",
                   help="also sample K random pushes from each push's state: in how many states does one disturb "
                        "no block at goal (0: skip)")
    z.add_argument("--margin", type=non_negative_number("problem units"), default=0.0, metavar="M",
                   help="also count, for greedy pushes, the blocks at goal each disturbs with its start shifted M "
                        "problem units to either side (0: skip)")
    z.set_defaults(func=cmd_disturbances)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:  # a log not JSON, or its problem file (relative to the repository root) not found
        hint = "" if Path(exc.source).exists() else " (run from the repository root)"
        print(f"closed_loop_drake.py: {exc}{hint}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. head
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (OSError, json.JSONDecodeError) as exc:  # a log or results file missing, or a results line not JSON
        print(f"closed_loop_drake.py: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
