"""Replan the pushes of closed-loop run logs on the push motion planner alone and report how far
any joint turns between two knots of each straight tip line (descent, push, lift).

A continuous line turns a joint a few hundredths of a radian per 5 mm knot; a jump of radians
means the IK left the arm's branch mid-line, which swings the fence across the table
(``push_motion.MAX_KNOT_STEP_RAD`` now refuses such lines). ``--without-check`` turns that
refusal off, to see what the code before it would have commanded for the same pushes.

The posture before each push is the end of the previous one as planned here (from home at the
start); back-off retries after fence landings are not replayed, so this is a reconstruction.

    python benchmarks/ik_continuity.py benchmarks/results/closed_loop_drake_runs/sorting-32-apriltag-{0,3}-ik-jump.json \\
        --without-check --json benchmarks/results/ik_continuity_without_check.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rearrange_drake.commands.targets import load_target  # noqa: E402
from rearrange_drake.core.files import write_json_atomic  # noqa: E402
from rearrange_drake.robot.station_spec import ResolveStationSpec  # noqa: E402
from rearrange_drake.robot.systems import push_motion  # noqa: E402
from rearrange_drake.robot.systems.push_controller import MakeArmControllerPlant, PushControllerParams  # noqa: E402

LINES = ("descend", "push", "lift")


def knot_steps(traj, phase: str) -> float:
    """The largest joint turn (rad) between consecutive knots of ``phase``."""
    t0, t1 = traj.phase_interval(phase)
    ts = np.asarray(traj.positions.get_segment_times())
    ts = ts[(ts >= t0 - 1e-12) & (ts <= t1 + 1e-12)]
    qs = np.array([traj.value(t).ravel() for t in ts])
    return float(np.abs(np.diff(qs, axis=0)).max()) if len(qs) > 1 else 0.0


def check_log(path: str, threshold: float) -> dict:
    log = json.loads(Path(path).read_text())
    spec = ResolveStationSpec(load_target(log["target"]))
    params = PushControllerParams.from_spec(spec)
    planner = push_motion.PushMotionPlanner(MakeArmControllerPlant(spec), params)
    q = np.asarray(params.home_positions_rad, float)
    worst = {name: 0.0 for name in LINES}
    jumps, refused = [], []
    for p in log["pushes"]:
        c = p["command"]
        try:
            traj = planner.plan_push(0.0, q, c["start_xy_m"], c["direction"], c["distance_m"])
        except push_motion.PushPlanError as e:
            refused.append({"push": p["index"], "fault": e.fault, "detail": e.detail})
            continue
        for name in LINES:
            step = knot_steps(traj, name)
            worst[name] = max(worst[name], step)
            if step > threshold:
                jumps.append({"push": p["index"], "line": name, "max_knot_step_rad": round(step, 3)})
        q = traj.end_positions_rad
    return {"log": path, "pushes": len(log["pushes"]), "max_knot_step_rad": {k: round(v, 4) for k, v in worst.items()},
            "jumps": jumps, "refused": refused}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", help="run logs from `rearrange run --out`")
    ap.add_argument("--without-check", action="store_true",
                    help="plan as the code before MAX_KNOT_STEP_RAD did (no line refused)")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    threshold = push_motion.MAX_KNOT_STEP_RAD
    if args.without_check:
        push_motion.MAX_KNOT_STEP_RAD = float("inf")
    results = [check_log(path, threshold) for path in args.logs]
    for r in results:
        m = r["max_knot_step_rad"]
        print(f"{r['log']}: {r['pushes']} pushes; largest joint turn per knot (rad): descend {m['descend']:.3f}, "
              f"push {m['push']:.3f}, lift {m['lift']:.3f}; lines over {threshold} rad: "
              f"{[(j['push'], j['line']) for j in r['jumps']] or 'none'}; refused: {len(r['refused'])}")
    if args.json:
        write_json_atomic({"command": " ".join(["python", "benchmarks/ik_continuity.py"] + (argv or sys.argv[1:])),
                           "check": not args.without_check, "threshold_rad": threshold, "runs": results}, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
