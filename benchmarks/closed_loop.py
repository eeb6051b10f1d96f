"""Closed loop vs open loop on the planar proxy: the surrogate plans, Box2D executes.

For each problem and trial seed (trial N uses seed N; ``character`` trial N plans letter
N mod 26, as ``rearrange bench`` does), in a :class:`PlanarPushWorld` with ``engine="box2d"``
(the robot and cameras stand-in: every push is rolled out by Box2D, the blocks are observed
with Gaussian noise of 0.3 mm and 0.005 rad, seeded with the trial seed):

- ``open``: ILS plans on the quasi-static surrogate from the task's initial state at the
  problem's time limit, and :class:`PlanPlayer` replays the plan push by push, whatever the
  blocks do;
- ``closed``: :class:`RearrangementPlanner` with the default :class:`ClosedLoopConfig` (or a
  variant's) plans from the first observation and follows / repairs / replans after every push.

The table and the pusher's margin beyond the workspace are the product's: the default
scenario's table for the problem (:func:`ResolveStationSpec`), and the open-loop plan uses the
same pusher region as the closed loop's plans, so the two differ only in the feedback.

Success is the world's TRUE final state being TERMINAL. One JSON line per run is appended
(and flushed) by the parent process to ``--out``; a (problem, seed, mode, variant) already
there is skipped, so an interrupted run resumes. ``report`` writes the Markdown section of
``benchmarks/closed_loop.md`` (the rest of that file is kept).

    python benchmarks/closed_loop.py planar --trials 20
    python benchmarks/closed_loop.py planar --trials 10 --problems sorting-24,singulate-33 --variant no-repair
    python benchmarks/closed_loop.py report
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one core per run
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from concurrent.futures import FIRST_COMPLETED, wait  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rearrange_drake.bench.executors import (Terminated, call_picklable, sigterm_raises, start_pool,  # noqa: E402
                                             stop_pool)
from rearrange_drake.bench.spec import PAPER_PROBLEMS, check_problems, trial_specs  # noqa: E402
from rearrange_drake.bench.stats import median, wilson_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "closed_loop_planar.jsonl"
DEFAULT_MD = HERE / "closed_loop.md"
RECORD_VERSION = 1
# The proxy's default observation noise: 10x the AprilTag estimator's error on rendered scenes
# (0.028 mm mean, benchmarks/perception.md; the apriltag-noise variant uses that), a margin
# for what a real camera adds; separate-25 is the problem it costs most (benchmarks/closed_loop.md).
NOISE_M = 0.0003
NOISE_RAD = 0.005
WORLD_ENGINE = "box2d"
PUSH_DURATION_S = 1.0
MODES = ("open", "closed")
VARIANTS = {
    # name: ClosedLoopConfig changes
    "default": {},
    # deviation 0 and no repair: every push after the first plan is a replan
    "replan-every-push": {"deviation_m": 0.0, "deviation_rad": 0.0, "repair": False},
    # the deviation test off (position): the plan is followed while yaw errors stay within 0.2 rad
    "deviation-inf": {"deviation_m": math.inf},
    "no-repair": {"repair": False},
    # default settings, less observation noise (what the noise costs):
    "noise-free": {},
    "noise-avg-10": {},  # sigma / sqrt(10): what averaging 10 frames of the resting blocks would give
    # default settings, the AprilTag estimator's measured error (benchmarks/perception.md:
    # 0.028 mm and 0.16 deg mean on rendered scenes) as the noise
    "apriltag-noise": {},
    # a single TERMINAL observation ends the run
    "no-confirm": {"confirm_s": 0.0},
    # decide from the average of the estimates of 0.5 s (5 frames) after each push settles
    "observe-0.5": {"observe_s": 0.5},
    # each replan may spend 3 s (not 1 s) shortening a TERMINAL plan
    "shorten-3": {"replan_shorten_time_s": 3.0},
    # the planning budgets in wall seconds (the default in simulation counts the process's CPU)
    "wall-clock": {"planning_clock": "wall"},
    # the push sent after a replan is random only when 3 greedy samples find no gain
    "greedy-head-3": {"greedy_head_steps": 3},
    # the paper's annealing from a plan's first step, and warm starts as they come (the default
    # before greedy_head_steps)
    "greedy-head-0": {"greedy_head_steps": 0},
    # a random push the plan reaches is replanned from the observed state, not sent (the
    # default since 2026-12-23), and the default before it: random pushes followed as planned
    "replan-at-random": {"replan_at_random": True},
    "follow-random": {"replan_at_random": False},
    # a letter's own block in one of its holes is not pushed out first (the problem's
    # clear_holes, false in the paper's files): the default before 2026-12-24
    "clear-holes-off": {"clear_holes": False},
    # greedy pushes of at most 40 mm (in Drake, Word-IcRa's greedy pushes of 50 mm or more lost
    # more blocks than they placed)
    "greedy-40mm": {"greedy_distance_m": 0.04},
    # the paper's epsilon-greedy policy rollouts (its real robot's planner, Table IV) instead of ILS
    "egreedy": {"algorithm": "egreedy"},
    # egreedy while its greedy pushes make progress, ILS after a stalled replan
    "egreedy-ils-on-stall": {"algorithm": "egreedy", "stall_algorithm": "ils"},
    # random pushes: the one of 16 sampled that disturbs the fewest placed blocks (in Drake the
    # random pushes that disturb placed blocks in the surrogate lost 95 and placed 11), alone and
    # with the 1 mm penalty on greedy pushes that disturb them
    "gentle-random": {"random_candidates": 16},
    "gentle-random-disturb": {"random_candidates": 16, "disturb_penalty_m": 0.001},
    # only the random push the loop sends (a plan's head) is the gentlest of 16, with the penalty
    "gentle-head-disturb": {"head_random_candidates": 16, "disturb_penalty_m": 0.001},
    # the 1 mm penalty with centred pushes (the Drake plant follows their turning far better)
    "centre-disturb": {"push_offsets": "centre", "disturb_penalty_m": 0.001},
    # a replan's first greedy push: of 8 sampled, the one the arm reaches soonest (a quarter
    # turn of the fence counted as 0.35 m of transit; the default since 2026-12-25), and the
    # default before it (every greedy push the paper's)
    "head-transit": {"head_turn_cost_m_per_rad": 0.35, "head_greedy_candidates": 8},
    "head-transit-off": {"head_turn_cost_m_per_rad": None},
    # a greedy push the loop would follow or repair that disturbs a placed block with its line
    # shifted 2 mm sideways is replanned, and the replan's head avoids such pushes where it can
    # (in the Drake Word-IcRa logs such greedy pushes lost more blocks than they placed), alone
    # and with the 1 mm penalty
    "disturb": {"disturb_penalty_m": 0.001},
    "head-margin": {"head_disturb_margin_m": 0.002},
    "head-margin-disturb": {"head_disturb_margin_m": 0.002, "disturb_penalty_m": 0.001},
}
NOISE_ABSOLUTE = {"apriltag-noise": (0.00003, 0.003)}  # variant -> (sigma_m, sigma_rad)
# Records of runs made with earlier code (ClosedLoopConfig as it was on 2026-12-16 13:00-15:00
# UTC: no goal margin, no plan shortening, no confirmation of a solved observation, the paper's
# sampler), kept in the results for comparison; they cannot be re-run with this code.
EARLIER_VARIANTS = ("earlier-default", "earlier-apriltag-noise")
# Records of commit 63e7200, whose confirmation started only from an observation inside the
# tightened tolerances (the tolerances less goal_margin_m), not inside the goals' own
TIGHT_TRIGGER_VARIANTS = ("tight-trigger", "apriltag-noise-tight-trigger")
# Records of the default and apriltag-noise variants made with the code of 2026-12-16 22:45 to
# 2026-12-17 01:45 UTC (wall-clock planning budgets, plans starting with the annealing's random
# pushes, random pushes followed as planned), renamed when the default rows were rerun on
# 2026-12-23.
DEC16_VARIANTS = ("default-2026-12-16", "apriltag-noise-2026-12-16")
NOISE_SCALE = {"noise-free": 0.0, "noise-avg-10": 1.0 / math.sqrt(10.0)}
# the variants of these two tables ran with the earlier code: their baseline is earlier-default
CONFIG_VARIANTS = ("earlier-default", "replan-every-push", "no-repair", "deviation-inf")
NOISE_VARIANTS = ("earlier-default", "earlier-apriltag-noise", "noise-avg-10", "noise-free")
PLANAR_BEGIN = "<!-- closed_loop.py report: planar begin -->"
PLANAR_END = "<!-- closed_loop.py report: planar end -->"
PLANAR_HEADING = "## Planar proxy (Box2D world)"
DRAKE_HEADING = "## Drake station runs"


# --------------------------------------------------------------------------- machine
def machine_info() -> dict:
    model = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        nproc = int(subprocess.run(["nproc"], capture_output=True, text=True, check=True).stdout.strip())
    except (OSError, ValueError, subprocess.CalledProcessError):
        nproc = os.cpu_count()
    return {"cpu": model, "nproc": nproc, "python": platform.python_version(), "system": platform.platform()}


# --------------------------------------------------------------------------- one run
def _config(variant: str):
    from rearrange_drake.robot.closed_loop_config import ClosedLoopConfig

    return dataclasses.replace(ClosedLoopConfig(), **VARIANTS[variant])


def _loop_kwargs(config) -> dict:
    return dict(settle_s=config.settle_s, first_estimate_timeout_s=config.first_estimate_timeout_s,
                max_unseen_s=config.max_unseen_s, max_pushes=config.max_pushes,
                max_sim_time_s=config.max_sim_time_s, period_s=config.period_s)


def _json_float(v: float, nd: int = 4):
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def run_one(spec: dict) -> dict:
    """Run one (problem, seed, mode, variant) and return its record."""
    from rearrange_drake.core.goals import Goals
    from rearrange_drake.core.planning.planner import Planner
    from rearrange_drake.core.planning.transit import end_pose, fence_turn_rad, transit_cost
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec
    from rearrange_drake.robot.systems.plan_player import PlanPlayer
    from rearrange_drake.robot.systems.planar_world import PlanarPushWorld, RunPlanarLoop
    from rearrange_drake.robot.systems.rearrangement_planner import RearrangementPlanner, replan_settings

    seed, mode, variant = int(spec["seed"]), spec["mode"], spec["variant"]
    problem = load_problem(spec["problem_file"])
    task = problem.make_task(seed)
    station = ResolveStationSpec(LoadScenario(data=json.dumps({"problem": spec["problem_file"]})), task=task)
    mpu, table = station.meters_per_unit, station.table_xy_bounds_m
    config = _config(variant)
    scale = NOISE_SCALE.get(variant, 1.0)
    noise_m, noise_rad = NOISE_ABSOLUTE.get(variant, (NOISE_M * scale, NOISE_RAD * scale))
    world = PlanarPushWorld(task=task, meters_per_unit=mpu, table_xy_bounds_m=table, engine=WORLD_ENGINE,
                            push_duration_s=PUSH_DURATION_S, noise_m=noise_m, noise_rad=noise_rad, seed=seed)
    compile_s = world.warmup()
    plan_info: dict = {}
    if mode == "open":
        rs = replan_settings(config, meters_per_unit=mpu, problem=problem, table_xy_bounds_m=table)
        planner = Planner(task, algorithm=config.algorithm, engine=config.engine, pusher_bounds=rs.pusher_bounds,
                          block_margin=rs.block_margin)
        compile_s += planner.warmup()
        t0 = time.perf_counter()
        result = planner.plan(seed=seed, time_limit_s=problem.planner.time_limit_s)
        plan_wall = time.perf_counter() - t0
        plan_info = {"plan_solved": bool(result.solved), "plan_pushes": result.num_pushes,
                     "plan_objects_at_goal": int(result.objects_at_goal)}
        loop = PlanPlayer(result.steps, task=task, meters_per_unit=mpu, table_xy_bounds_m=table,
                          **_loop_kwargs(config))
    else:
        loop = RearrangementPlanner(task=task, meters_per_unit=mpu, table_xy_bounds_m=table, config=config, seed=seed)
        compile_s += loop.warmup()
        plan_wall = 0.0
    t0 = time.perf_counter()
    status, ls, xf, sim_s = RunPlanarLoop(loop, world, max_sim_s=config.max_sim_time_s + 60.0)
    loop_wall = time.perf_counter() - t0
    goals = Goals(task)
    at_goal, _ = goals.status(xf)
    constrained = goals.arrays.block_group >= 0
    missing = [int(i) for i in np.flatnonzero(constrained & ~at_goal)]
    recs = ls.records
    errs = [r.error_max_m * 1e3 for r in recs if r.finished and math.isfinite(r.error_max_m)]
    planning_wall = plan_wall + sum(r.planning_wall_s for r in recs)
    kinds = Counter(r.kind for r in recs)
    faults = Counter(r.fault for r in recs if r.fault)
    return {
        "version": RECORD_VERSION,
        "problem": spec["problem"],
        "problem_file": spec["problem_file"],
        "letter": spec.get("letter"),
        "seed": seed,
        "mode": mode,
        "variant": variant,
        "solved": bool(goals.is_terminal(xf)),
        "loop_solved": status.mode == "solved",
        "objects_at_goal": int(goals.num_at_goal(xf)),
        "num_objects": int(goals.num_constrained),
        "num_blocks": problem.num_blocks,
        "pushes_sent": int(status.pushes_sent),
        "pushes_done": int(status.pushes_done),
        "aborted": int(status.pushes_aborted),
        "replans": int(status.replans),
        "repairs": int(status.repairs),
        "random_pushes": sum(1 for r in recs if not r.greedy),
        # pushes whose fence is turned by more than 45 degrees from the push sent before
        "quarter_turns": sum(1 for a, b in zip(recs, recs[1:]) if fence_turn_rad(a.direction, b.direction) > math.pi / 4),
        "transit_m": round(sum(transit_cost(end_pose(a, a.distance), b, 0.0) for a, b in zip(recs, recs[1:])) * mpu, 4),
        "unconfirmed": int(status.unconfirmed),
        "kinds": dict(kinds),
        "faults": dict(faults),
        "sim_s": round(float(sim_s), 2),
        "wall_s": round(plan_wall + loop_wall, 3),
        "planning_wall_s": round(planning_wall, 3),
        "first_plan_wall_s": round(plan_wall if mode == "open" else (recs[0].planning_wall_s if recs else 0.0), 3),
        "max_decision_wall_s": round(max([r.planning_wall_s for r in recs], default=0.0), 3),
        "err_median_mm": _json_float(float(np.median(errs)) if errs else math.nan, 3),
        "err_p90_mm": _json_float(float(np.percentile(errs, 90)) if errs else math.nan, 3),
        "final_mode": status.mode,
        "reason": status.reason,
        "missing_blocks": missing,
        "final_state": [[round(float(v), 4) for v in row] for row in xf],
        **plan_info,
        "time_limit_s": problem.planner.time_limit_s,
        "compile_s": round(compile_s, 3),
        "world": {"engine": WORLD_ENGINE, "noise_m": noise_m, "noise_rad": noise_rad,
                  "push_duration_s": PUSH_DURATION_S, "meters_per_unit": mpu, "table_xy_bounds_m": list(table)},
        "config": {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in dataclasses.asdict(config).items()},
        "config_inf": [k for k, v in dataclasses.asdict(config).items() if isinstance(v, float) and math.isinf(v)],
        "machine": machine_info(),
        "pid": os.getpid(),
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


# --------------------------------------------------------------------------- campaign
def run_key(rec: dict) -> tuple:
    return rec["problem"], int(rec["seed"]), rec["mode"], rec["variant"]


def read_records(path: Path) -> list[dict]:
    """The records of ``path`` (a last line cut short by a crash is ignored)."""
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    out = []
    for i, line in enumerate(data[:end].split(b"\n")[:-1], start=1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise SystemExit(f"{path}: line {i} is not valid JSON ({exc.msg})")
    return out


def _append(path: Path, rec: dict) -> None:
    line = json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n"
    with open(path, "a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def _cut_partial_line(path: Path) -> None:
    if path.exists():
        data = path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            with open(path, "r+b") as f:
                f.truncate(end)


def cmd_planar(args) -> int:
    problems = check_problems([p.strip() for p in args.problems.split(",") if p.strip()])
    if args.variant not in VARIANTS:
        raise SystemExit(f"unknown variant {args.variant!r} (one of {', '.join(VARIANTS)})")
    modes = [m.strip() for m in (args.modes or ("open,closed" if args.variant == "default" else "closed")).split(",")]
    for m in modes:
        if m not in MODES:
            raise SystemExit(f"unknown mode {m!r} (one of {', '.join(MODES)})")
    if "open" in modes and args.variant != "default":
        raise SystemExit("the open loop does not depend on the closed-loop variant: use --modes closed")
    seeds = list(range(args.first_seed, args.first_seed + args.trials))
    specs = []
    for t in trial_specs(problems, ["ils"], seeds, {}):
        for mode in modes:
            specs.append({"problem": t.problem, "problem_file": t.problem_file, "letter": t.letter, "seed": t.seed,
                          "mode": mode, "variant": args.variant})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _cut_partial_line(out)
    done = {run_key(r) for r in read_records(out)}
    todo = [s for s in specs if run_key(s) not in done]
    # quick problems first (results come early), each problem seed by seed
    weight = {"sorting-24": 2, "sorting-100": 4}
    todo.sort(key=lambda s: weight.get(s["problem"], 1))
    print(f"closed_loop planar: {len(specs) - len(todo)}/{len(specs)} runs already in {out}, {len(todo)} to run "
          f"on {args.workers} worker(s)", flush=True)
    if not todo:
        return 0
    try:
        with sigterm_raises():  # SIGTERM stops the workers on the way out; they also end if this process is killed
            return _run_pool(args, out, todo)
    except Terminated as exc:
        print(f"closed_loop planar: terminated (SIGTERM); finished runs are kept in {out}", flush=True)
        return 128 + exc.signum


def _run_pool(args, out: Path, todo: list[dict]) -> int:
    pool = start_pool(args.workers)
    t0 = time.monotonic()
    n_done = n_solved = 0
    errors = 0
    try:
        futures = {pool.submit(call_picklable, run_one, s): s for s in todo}
        pending_f = set(futures)
        while pending_f:
            finished, pending_f = wait(pending_f, return_when=FIRST_COMPLETED)
            for f in finished:
                s = futures[f]
                exc = f.exception()
                tag = f"{s['problem']}/{s['seed']}/{s['mode']}/{s['variant']}"
                if exc is not None:
                    errors += 1
                    print(f"  {tag}: ERROR {type(exc).__name__}: {exc}", flush=True)
                    continue
                rec = f.result()
                _append(out, rec)
                n_done += 1
                n_solved += rec["solved"]
                print(f"  [{n_done}/{len(todo)} {time.monotonic() - t0:.0f}s] {tag}: "
                      f"{'solved' if rec['solved'] else 'NOT solved'} {rec['objects_at_goal']}/{rec['num_objects']} "
                      f"pushes {rec['pushes_sent']} replans {rec['replans']} repairs {rec['repairs']} "
                      f"aborted {rec['aborted']} wall {rec['wall_s']:.0f}s"
                      + (f" ({rec['reason']})" if rec["reason"] else ""), flush=True)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
    print(f"closed_loop planar: {n_done} runs finished ({n_solved} solved), {errors} errors, "
          f"{time.monotonic() - t0:.0f} s", flush=True)
    return 1 if errors else 0


# --------------------------------------------------------------------------- report
def _med(values) -> float:
    values = [v for v in values if v is not None]
    return median(values) if values else math.nan


def _f(v: float, nd: int = 0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{nd}f}"


def succeeded(r: dict) -> bool:
    """The run's success: the TRUE final state is TERMINAL and, closed loop, the loop itself
    ended solved (a run that reached the caps is not a success even if the blocks happened to
    be at goal when it was stopped)."""
    return bool(r["solved"]) and (r["mode"] == "open" or bool(r.get("loop_solved")))


def _success(rs: list[dict]) -> str:
    k, n = sum(succeeded(r) for r in rs), len(rs)
    if not n:
        return "–"
    lo, hi = wilson_interval(k, n)
    return f"**{100 * k / n:.0f}%** ({k}/{n}) [{100 * lo:.0f}%, {100 * hi:.0f}%]"


def _problem_order(records: list[dict]) -> list[str]:
    names = sorted({r["problem"] for r in records})
    return [p for p in PAPER_PROBLEMS if p in names] + [p for p in names if p not in PAPER_PROBLEMS]


def _reason_class(r: dict) -> str:
    if succeeded(r):
        return "solved"
    reason = r.get("reason", "")
    if r["solved"]:
        return f"{_reason_class({**r, 'solved': False})}, true state TERMINAL"
    if r["mode"] == "open":
        return "plan replayed, true state not TERMINAL" if reason.startswith("plan finished") else (reason or "?")
    if r.get("loop_solved"):
        return "observation TERMINAL, true state not"
    for pat, name in ((r"^no push found", "stalled (no cost-lowering push)"), (r"^push cap", "push cap"),
                      (r"^simulated time cap", "simulated time cap (1800 s)"),
                      (r"left the table", "block left the table"), (r"^internal error", "internal error")):
        if re.search(pat, reason):
            return name
    return reason or "?"


_TASKS: dict = {}


def misses(r: dict) -> list[tuple[int, float]]:
    """(block, distance beyond its tolerance in mm) of every block not at goal in the run's
    true final state, worst first (weighted goal distance, problem units times metres per unit)."""
    from rearrange_drake.core.goals import Goals
    from rearrange_drake.core.problem_file import load_problem

    key = (r["problem_file"], int(r["seed"]))
    if key not in _TASKS:
        task = load_problem(r["problem_file"]).make_task(int(r["seed"]))
        _TASKS[key] = (task, Goals(task))
    task, goals = _TASKS[key]
    ga = goals.arrays
    x = np.asarray(r["final_state"], dtype=np.float64)
    at, target = goals.status(x)
    mpu = r["world"]["meters_per_unit"]
    out = []
    for i in np.flatnonzero((ga.block_group >= 0) & ~at):
        g = int(ga.block_group[i])
        w = ga.weights[g]
        d = x[i] - target[i]
        per = ga.period[i]
        dt = d[2] - per * math.floor(d[2] / per + 0.5)
        dist = math.sqrt(w[0] * d[0] ** 2 + w[1] * d[1] ** 2 + w[2] * dt ** 2)
        out.append((int(i), (dist - float(ga.tolerance[g])) * mpu * 1e3))
    return sorted(out, key=lambda t: -t[1])


def _variant_table(records: list[dict], problems: list[str], variants, note: str) -> list[str]:
    L = [note, "",
         "| problem | variant | success [95% Wilson] | median pushes | median replans | median repairs | "
         "median aborted | median planning wall (s) | median wall (s) | median simulated (s) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for p in problems:
        for v in variants:
            rs = [r for r in records if r["problem"] == p and r["mode"] == "closed" and r["variant"] == v
                  and r["seed"] < 10]
            if not rs:
                continue
            L.append(f"| {p} | {v} | {_success(rs)} | {_f(_med(r['pushes_sent'] for r in rs))} | "
                     f"{_f(_med(r['replans'] for r in rs))} | {_f(_med(r['repairs'] for r in rs))} | "
                     f"{_f(_med(r['aborted'] for r in rs))} | {_f(_med(r['planning_wall_s'] for r in rs), 1)} | "
                     f"{_f(_med(r['wall_s'] for r in rs), 1)} | {_f(_med(r['sim_s'] for r in rs))} |")
    return L


def planar_section(records: list[dict], out_path: Path) -> list[str]:
    recs = {}
    for r in records:
        recs.setdefault(run_key(r), r)
    records = list(recs.values())
    default = [r for r in records if r["variant"] == "default"]
    problems = _problem_order(default)
    machine = next((r["machine"] for r in records if "machine" in r), {})
    try:
        rel = out_path.resolve().relative_to(HERE.parent)
    except ValueError:
        rel = out_path
    L = [PLANAR_BEGIN, "",
         "Generated by `python benchmarks/closed_loop.py report` from "
         f"`{rel}` ({len(records)} runs).", "",
         "Commands (from the repository root; each resumes whatever the results file holds):", "",
         "```",
         "python benchmarks/closed_loop.py planar --trials 20 --workers 2",
         "python benchmarks/closed_loop.py planar --trials 10 --problems sorting-24,singulate-33 "
         "--variant replan-every-push",
         "python benchmarks/closed_loop.py planar --trials 10 --problems sorting-24,singulate-33 --variant no-repair",
         "python benchmarks/closed_loop.py planar --trials 10 --problems sorting-24,singulate-33 --variant deviation-inf",
         "python benchmarks/closed_loop.py planar --trials 10 --problems singulate-33,separate-25,character "
         "--variant noise-avg-10",
         "python benchmarks/closed_loop.py planar --trials 10 --problems singulate-33,separate-25,character "
         "--variant noise-free",
         "python benchmarks/closed_loop.py planar --trials 20 --problems singulate-33,separate-25,character,"
         "sorting-24 --variant apriltag-noise --modes closed",
         "python benchmarks/closed_loop.py planar --trials 20 --problems singulate-33,separate-25,character,"
         "sorting-24 --variant no-confirm",
         "python benchmarks/closed_loop.py planar --trials 20 --problems separate-25,character,singulate-33,"
         "sorting-24 --variant observe-0.5 --modes closed",
         "python benchmarks/closed_loop.py report",
         "```", "",
         f"- Machine: {machine.get('cpu', '?')}, {machine.get('nproc', '?')} cores (`nproc`), Python "
         f"{machine.get('python', '?')}; one or two worker processes, one run each, single-threaded "
         "(`NUMBA_NUM_THREADS=1`). Other development processes shared the 2 cores, so wall times are "
         "upper bounds. Planning budgets count the process's CPU seconds (`planning_clock`), so the load "
         "changes the wall time, not the search; rows made before that clock was adopted (the comparison "
         "\"the planning clock\" below) had wall-clock budgets, which bought fewer rollouts on a busy machine.",
         f"- World: `PlanarPushWorld(engine=\"box2d\")` (the quasi-static surrogate plans, Box2D executes), "
         f"push duration {PUSH_DURATION_S:g} s, observation noise σ = {NOISE_M * 1e3:g} mm per axis and "
         f"{NOISE_RAD:g} rad, independent per frame (10 times the AprilTag estimator's position error on rendered "
         "scenes: a stress test; the `apriltag-noise` rows use the measured error), seeded with the trial "
         "seed; the default scenario's table for the problem (`ResolveStationSpec`: 1.0 × 0.8 m, 6.35 mm per "
         "unit).",
         "- Open loop: ILS on the surrogate from the task's initial state at the problem's time limit (it stops "
         "at TERMINAL), with the closed loop's pusher region (workspace + `pusher_margin_m` = 4 cm, within the "
         "table), replayed push by push with `PlanPlayer`. Closed loop: `RearrangementPlanner` with the default "
         "`ClosedLoopConfig` (deviation 2 mm / 0.2 rad, repair on, first plan at the problem's time limit, "
         "replans 3 s, 3 stalled replans fail the run (the default is 5 since the Word-IcRa run of 2026-12-24 "
         "that stalled at 31/32; every row here ran with 3), caps 2000 pushes and 1800 simulated s).",
         "- Success: the world's TRUE final state is TERMINAL (`Goals(task).is_terminal`) and, closed loop, "
         "the loop ended solved (it stops at the first TERMINAL observation, confirmed by the average of the "
         "next second's estimates except in the no-confirm rows; a run stopped by a cap is not a success even "
         "when the blocks happen to be at goal; before this stop such runs counted). Trial N uses seed N; "
         "character trial N plans letter N mod 26. "
         "Intervals: 95% Wilson score. Medians over all runs of the row (solved or not).",
         "- Prediction error: per push, the largest block position error of the observation against the "
         "surrogate's prediction for that push (including the observation noise); the cell is the median over "
         "runs of each run's median / 90th percentile. Open loop compares against the plan's states, so its "
         "error accumulates along the plan; closed loop against the prediction from the last (re)plan or "
         "repair.", "",
         "### Open vs closed loop (default settings)", "",
         "Rows `closed, apriltag-noise`: the same closed loop with the estimator's error measured on rendered "
         f"scenes as the noise (σ = {NOISE_ABSOLUTE['apriltag-noise'][0] * 1e3:g} mm, "
         f"{NOISE_ABSOLUTE['apriltag-noise'][1]:g} rad). The default averages the estimates of the second after "
         "a TERMINAL observation and stops only if the average is TERMINAL too (`confirm_s`); rows `observe-0.5`: "
         "`observe_s = 0.5`, every decision from the average of the 5 estimates of the half second after the "
         "push settles (σ / √5); rows `no-confirm`: "
         "`confirm_s = 0`, a single TERMINAL observation ends the run; rows `tight-trigger`: commit 63e7200, whose "
         "confirmation started only from an observation inside the tightened tolerances (with noise "
         "comparable to `goal_margin_m` no single frame ever was, for 25 blocks at once). Rows `...-2026-12-16`: "
         "the default and apriltag-noise settings run with the code of 2026-12-16 22:45 to 2026-12-17 01:45 UTC (wall-clock "
         "planning budgets; plans that start with the annealing's random pushes, and random pushes followed as "
         "planned: before `planning_clock: cpu`, `greedy_head_steps` and `replan_at_random`). The `closed` rows "
         "of Singulate-33, Separate-25 and Sorting-24: commit b57a0d6 (2026-12-23 23:26 to 2026-12-24 "
         "01:19 UTC, one worker; the stall changes of the next commit act only after a stalled replan, and none of "
         "these runs ended on a stall); Sorting-100: with those changes. Character's `closed` row: the default "
         "`clear_holes: true` (a letter's own block in one of its holes is pushed out first): seeds 0-19 2026-12-24 "
         "05:14 to 05:39 UTC, one worker beside a Drake run, from a copy of the tree at e112285 whose planner "
         "default set `clear_holes` (the same search), seeds 20-32 at 0efe0ec (06:41 to 07:08 UTC); its "
         "`clear-holes-off` row: seeds 0-19 the default runs of commit b57a0d6, made before the closed loop set "
         "`clear_holes`, seeds 20-39 at 0efe0ec beside the seeds 20-32 with it. The `closed, apriltag-noise` rows: commit "
         "4a73067 (2026-12-24 02:09 to 03:26 UTC, one worker, beside a Drake run and other planar runs; CPU-second "
         "budgets). Rows `earlier-...` (and the open-loop "
         "rows, and the two variant tables below): runs made with the code of 2026-12-16 13:00-15:00 UTC "
         "(no `goal_margin_m`, no plan shortening, no confirmation, the paper's sampler), kept for "
         "comparison.", "",
         "| problem | mode | success [95% Wilson] | objects at goal | median pushes | median replans / repairs "
         "/ aborted | prediction error median / p90 (mm) | median planning wall (s) | median wall (s) | "
         "median simulated (s) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for p in problems:
        for mode, variant in (("open", "default"), ("closed", "default"), ("closed", "clear-holes-off"),
                              ("closed", "default-2026-12-16"),
                              ("closed", "observe-0.5"),
                              ("closed", "tight-trigger"),
                              ("closed", "earlier-default"), ("closed", "no-confirm"), ("closed", "apriltag-noise"),
                              ("closed", "apriltag-noise-2026-12-16"), ("closed", "earlier-apriltag-noise")):
            rs = sorted((r for r in records if r["problem"] == p and r["mode"] == mode and r["variant"] == variant),
                        key=lambda r: r["seed"])
            if not rs:
                continue
            if variant != "default":
                mode = f"closed, {variant}"
            og = sum(r["objects_at_goal"] for r in rs) / max(1, sum(r["num_objects"] for r in rs))
            L.append(f"| {p} | {mode} | {_success(rs)} | {100 * og:.1f}% | {_f(_med(r['pushes_sent'] for r in rs))} | "
                     f"{_f(_med(r['replans'] for r in rs))} / {_f(_med(r['repairs'] for r in rs))} / "
                     f"{_f(_med(r['aborted'] for r in rs))} | {_pooled_errors(rs)} | "
                     f"{_f(_med(r['planning_wall_s'] for r in rs), 1)} | {_f(_med(r['wall_s'] for r in rs), 1)} | "
                     f"{_f(_med(r['sim_s'] for r in rs))} |")
    opens = [(p, [r for r in default if r["problem"] == p and r["mode"] == "open"]) for p in problems]
    L += ["", "Open-loop plans that were TERMINAL on the surrogate (before Box2D executed them): "
          + "; ".join(f"{p} {sum(r.get('plan_solved', False) for r in rs)}/{len(rs)}" for p, rs in opens if rs)
          + "."]
    vprob = [p for p in ("sorting-24", "singulate-33")
             if any(r["problem"] == p and r["variant"] in CONFIG_VARIANTS[1:] for r in records)]
    if vprob:
        L += ["", "### Variants: what the loop's choices buy (closed loop, seeds 0–9)", ""]
        L += _variant_table(records, vprob, CONFIG_VARIANTS,
                            "`replan-every-push`: `deviation_m = 0`, `deviation_rad = 0`, `repair = False`, so "
                            "every push after the first plan comes from an ILS replan (3 s budget each, stopping "
                            "early at TERMINAL on the surrogate); `no-repair`: `repair = False` (a deviation goes "
                            "straight to a replan); `deviation-inf`: `deviation_m = inf`, which in `Replanner` "
                            "means the position test never fails: the plan is followed until a yaw error over "
                            "0.2 rad, an aborted push or the plan's end (the `ReplanSettings` docstring says inf "
                            "replans after every push; the code does the opposite); `earlier-default`: the "
                            "default config of the same earlier code (its seeds 0–9 from the table above). All "
                            "ran with the earlier code (see above).")
    nprob = [p for p in problems if any(r["problem"] == p and r["variant"] in NOISE_VARIANTS[1:] for r in records)]
    if nprob:
        L += ["", "### Variants: what the observation noise costs (closed loop, earlier code, seeds 0–9)", ""]
        am, ar = NOISE_ABSOLUTE["apriltag-noise"]
        L += _variant_table(records, nprob, NOISE_VARIANTS,
                            f"`apriltag-noise`: σ = {am * 1e3:g} mm, {ar:g} rad (the AprilTag estimator's error on "
                            "rendered scenes, benchmarks/perception.md: 0.028 mm and 0.16° mean); "
                            f"`noise-avg-10`: noise σ / √10 ({NOISE_M * 1e3 / math.sqrt(10):.2f} mm, "
                            f"{NOISE_RAD / math.sqrt(10):.4f} rad), what averaging 10 frames of the resting "
                            "blocks would give; `noise-free`: exact observations; `earlier-default`: σ = "
                            f"{NOISE_M * 1e3:g} mm, {NOISE_RAD:g} rad. All ran with the earlier code (see above).")
    fails = sorted((r for r in records if not succeeded(r)),
                   key=lambda r: (r["variant"] != "default", r["variant"], r["mode"], r["problem"], r["seed"]))
    L += ["", "### Runs not solved", ""]
    if not fails:
        L.append("None.")
    else:
        cls = Counter((r["variant"], r["mode"], r["problem"], _reason_class(r)) for r in fails)
        L += ["| variant | mode | problem | why | runs |", "|---|---|---|---|---|"]
        L += [f"| {v} | {m} | {p} | {c} | {n} |" for (v, m, p, c), n in sorted(cls.items())]
        closed = [r for r in fails if r["mode"] == "closed"]
        if closed:
            L += ["", "Closed-loop runs not solved: the blocks not at goal in the TRUE final state, with how far "
                  "beyond their tolerance they lie (mm; weighted goal distance).", "",
                  "| problem | letter | seed | variant | objects at goal | pushes | replans | aborted | "
                  "blocks not at goal: mm beyond tolerance | loop's reason |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
            for r in closed:
                m = misses(r)
                where = ", ".join(f"{i}: {e:.2f}" for i, e in m[:4]) + (f" +{len(m) - 4}" if len(m) > 4 else "")
                reason = (r.get("reason") or "observation TERMINAL").replace("|", "/")
                if len(reason) > 120:
                    reason = reason[:117] + "..."
                L.append(f"| {r['problem']} | {r.get('letter') or ''} | {r['seed']} | {r['variant']} | "
                         f"{r['objects_at_goal']}/{r['num_objects']} | {r['pushes_sent']} | {r['replans']} | "
                         f"{r['aborted']} | {where} | {reason} |")
    L += ["", PLANAR_END]
    return L


def _pooled_errors(rs: list[dict]) -> str:
    # per-run medians / p90s (the pooled per-push list is not stored): median over runs
    med = _med(r.get("err_median_mm") for r in rs)
    p90 = _med(r.get("err_p90_mm") for r in rs)
    return f"{_f(med, 1)} / {_f(p90, 1)}"


def cmd_report(args) -> int:
    out = Path(args.out)
    records = read_records(out)
    if not records:
        raise SystemExit(f"no records in {out}")
    body = planar_section(records, out)
    md = Path(args.md)
    if md.exists():
        text = md.read_text(encoding="utf-8")
        if PLANAR_BEGIN in text and PLANAR_END in text:
            a = text.index(PLANAR_BEGIN)
            b = text.index(PLANAR_END) + len(PLANAR_END)
            text = text[:a] + "\n".join(body) + text[b:]
        else:
            text = text.rstrip("\n") + "\n\n" + PLANAR_HEADING + "\n\n" + "\n".join(body) + "\n"
    else:
        text = "\n".join([
            "# Closed loop in one Drake diagram: benchmark", "",
            "The planner system (`RearrangementPlanner`: ILS on the quasi-static surrogate; follow the plan while "
            "the observed blocks stay within 2 mm / 0.2 rad of the prediction, else repair, else replan) against "
            "the open-loop replay of one plan (`PlanPlayer`).", "",
            PLANAR_HEADING, "", *body, "",
            DRAKE_HEADING, "",
            "_Placeholder: to be filled with the runs on the Drake station (arm, cameras, AprilTag estimator)._", ""])
    md.write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")
    print(f"wrote {md}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("planar", help="open vs closed loop on the planar Box2D world")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--problems", default=",".join(PAPER_PROBLEMS))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(DEFAULT_OUT))
    p.add_argument("--variant", default="default", help=f"closed-loop settings: {', '.join(VARIANTS)}")
    p.add_argument("--modes", default=None, help="open,closed (default; closed only for a non-default variant)")
    p.set_defaults(func=cmd_planar)
    r = sub.add_parser("report", help="write the Markdown section")
    r.add_argument("--out", default=str(DEFAULT_OUT), help="the results file")
    r.add_argument("--md", default=str(DEFAULT_MD))
    r.set_defaults(func=cmd_report)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
