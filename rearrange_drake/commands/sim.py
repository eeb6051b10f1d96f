"""``rearrange sim PROBLEM_OR_SCENARIO --plan plan.json``: execute a saved plan, open loop,
with the arm in the simulated Drake station.

Each plan push becomes a :class:`~rearrange_drake.robot.systems.push_controller.PushCommand` for
the PushController (move above, descend, push, lift, home). At the end the per-block errors
against the goals and against the surrogate's predicted final state (the plan's
``final_state``) are printed and, with ``--out``, written as JSON (atomically).
``--meshcat`` serves a live Meshcat (goal markers as translucent squares); ``--record``
writes a self-contained HTML replay. Exit code 0 when every push ran (done or a handled
fault), 2 for bad input.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from ..core.errors import InputError


def register(subparsers) -> None:
    from .options import output_path as _output_path, positive_seconds as _positive_float

    p = subparsers.add_parser(
        "sim", help="execute a saved plan with the arm in the Drake station",
        description="Execute the pushes of PLAN open loop in the simulated Drake station (an iiwa-style arm "
                    "with a fence pusher), then report each block's error against the goals and against the "
                    "surrogate's predicted final state. PROBLEM_OR_SCENARIO is a scenario (shipped name such "
                    "as smoke, sorting-32, word-icra, or a scenario YAML file) or a problem (library name or "
                    "problem file; the default scenario settings are used). Exit code 0 when the plan ran, "
                    "2 for bad input.")
    p.add_argument("target", metavar="PROBLEM_OR_SCENARIO", help="scenario name/file or problem name/file")
    p.add_argument("--plan", required=True, type=Path, metavar="PLAN.json", help="plan file from `rearrange plan --out`")
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view (prints its URL)")
    p.add_argument("--record", type=_output_path, metavar="OUT.html",
                   help="write a self-contained HTML replay of the run (Meshcat recording)")
    p.add_argument("--out", type=_output_path, metavar="ERRORS.json", help="write the per-block errors as JSON")
    p.add_argument("--realtime-rate", type=float, default=None, metavar="R",
                   help="target real-time rate (0: as fast as possible; default the scenario's "
                        "simulator_config.target_realtime_rate)")
    p.add_argument("--push-timeout", type=_positive_float, default=60.0, metavar="S",
                   help="simulated seconds after which a push that has not finished counts as timed out (60)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line; only the summary")
    p.set_defaults(func=cmd_sim)


# --------------------------------------------------------------------------- inputs
def load_target(target: str):
    """(Scenario, Problem) for a scenario name/file or a problem name/file."""
    from ..core.problem_file import load_problem
    from ..robot.scenario import LoadScenario, resolve_scenario_path

    path = Path(target)
    is_file = path.suffix in (".yaml", ".yml") or path.exists()
    if is_file:
        if not path.is_file():
            raise InputError(target, "", "no such scenario or problem file")
        import yaml

        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(target, "", f"cannot read file: {exc}") from None
        except yaml.YAMLError:
            data = None  # LoadScenario reports the YAML error
        if isinstance(data, dict) and "blocks" in data and "workspace" in data:
            return _scenario_for_problem(str(path.resolve())), load_problem(str(path))
        scenario = LoadScenario(filename=str(path))
    else:
        try:
            resolve_scenario_path(target)
            scenario = LoadScenario(filename=target)
        except InputError:
            load_problem(target)  # raises a one-line InputError for unknown names
            scenario = _scenario_for_problem(target)
    return scenario, load_problem(scenario.problem)


def _scenario_for_problem(problem: str):
    from ..robot.scenario import LoadScenario

    return LoadScenario(data=json.dumps({"problem": problem}))


def check_plan(plan: dict, problem, plan_path: str) -> None:
    """The plan must be for this problem: same name, block count and block sizes."""
    if plan["problem"] != problem.name:
        raise InputError(plan_path, "problem", f"plan is for problem {plan['problem']!r}, "
                                               f"the scenario's problem is {problem.name!r}")
    n = len(plan["initial_state"])
    if n != problem.num_blocks:
        raise InputError(plan_path, "initial_state", f"plan has {n} blocks, problem {problem.name!r} has "
                                                     f"{problem.num_blocks}")
    for i, (b, pb) in enumerate(zip(plan.get("blocks", []), problem.blocks)):
        if "size" in b and any(abs(float(u) - float(v)) > 1e-6 for u, v in zip(b["size"], pb.size)):
            raise InputError(plan_path, f"blocks[{i}].size", f"{b['size']} differs from the problem's "
                                                             f"{list(pb.size)}")


# --------------------------------------------------------------------------- meshcat
def add_goal_markers(meshcat, task, mpu: float, prefix: str = "goals") -> int:
    """Translucent squares at the goal slots (block-sized, the group's colour), plus a
    fainter square of the tolerance for single-slot goal regions. Returns the count."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    problem = task.problem
    count = 0
    for gi, g in enumerate(task.goals):
        color = problem.blocks[g.block_ids[0]].color if g.block_ids else "#888888"
        r, gr, b = (int(color.lstrip("#")[k:k + 2], 16) / 255 for k in (0, 2, 4))
        sx, sy = problem.blocks[g.block_ids[0]].size if g.block_ids else (1.0, 1.0)
        for si, (x, y, th) in enumerate(g.slots):
            path = f"{prefix}/{gi}/{si}"
            meshcat.SetObject(path, Box(sx * mpu, sy * mpu, 0.0008), Rgba(r, gr, b, 0.4))
            meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(float(th)),
                                                      [float(x) * mpu, float(y) * mpu, 0.0005]))
            count += 1
        if g.unlimited and len(g.slots) == 1:
            x, y, _ = g.slots[0]
            side = 2 * float(g.tolerance) * mpu
            path = f"{prefix}/{gi}/tolerance"
            meshcat.SetObject(path, Box(side, side, 0.0004), Rgba(r, gr, b, 0.15))
            meshcat.SetTransform(path, RigidTransform([float(x) * mpu, float(y) * mpu, 0.0002]))
            count += 1
    return count


# --------------------------------------------------------------------------- errors
def block_errors(task, final_state, predicted_state, mpu: float) -> dict:
    """Per-block errors (problem units and SI) against goals and the surrogate's prediction."""
    import numpy as np

    from ..core.goals import Goals
    from ..robot.systems.arm_sim import angle_error, block_periods

    final = np.asarray(final_state, float)
    pred = np.asarray(predicted_state, float)
    goals = Goals(task)
    at_goal, target = goals.status(final)
    period = block_periods(task.problem)
    constrained = goals.arrays.block_group >= 0
    angle_weighted = np.array([g >= 0 and goals.arrays.weights[g][2] > 0 for g in goals.arrays.block_group])
    rows = []
    for b in task.problem.blocks:
        k = b.id
        d_goal = float(np.hypot(*(final[k, :2] - target[k, :2])))
        d_pred = float(np.hypot(*(final[k, :2] - pred[k, :2])))
        rows.append({
            "id": k, "class": b.cls,
            "final": [round(float(v), 4) for v in final[k]],
            "predicted": [round(float(v), 4) for v in pred[k]],
            "goal": [round(float(v), 4) for v in target[k]] if constrained[k] else None,
            "at_goal": bool(at_goal[k]) if constrained[k] else None,
            "goal_position_error": round(d_goal, 4) if constrained[k] else None,
            "goal_position_error_m": round(d_goal * mpu, 6) if constrained[k] else None,
            "goal_angle_error_rad": round(float(angle_error(final[k, 2], target[k, 2], period[k])), 5)
            if angle_weighted[k] else None,
            "surrogate_position_error": round(d_pred, 4),
            "surrogate_position_error_m": round(d_pred * mpu, 6),
            "surrogate_angle_error_rad": round(float(angle_error(final[k, 2], pred[k, 2], period[k])), 5),
        })
    sp = np.array([r["surrogate_position_error_m"] for r in rows])
    sa = np.array([r["surrogate_angle_error_rad"] for r in rows])
    gp = np.array([r["goal_position_error_m"] for r in rows if r["goal_position_error_m"] is not None])
    summary = {
        "objects_at_goal": int(sum(1 for r in rows if r["at_goal"])),
        "num_constrained": int(constrained.sum()),
        "cost": round(float(goals.cost(final)), 4),
        "goal_position_error_m": _stats(gp),
        "surrogate_position_error_m": _stats(sp),
        "surrogate_angle_error_rad": _stats(sa),
    }
    return {"blocks": rows, "summary": summary}


def _stats(v) -> dict:
    import numpy as np

    if len(v) == 0:
        return {"mean": None, "p90": None, "max": None}
    return {"mean": round(float(np.mean(v)), 6), "p90": round(float(np.percentile(v, 90)), 6),
            "max": round(float(np.max(v)), 6)}


# --------------------------------------------------------------------------- command
def cmd_sim(args) -> int:
    from .options import check_writable
    from ..core.files import write_bytes_atomic, write_json_atomic
    from ..core.plan_io import read_plan, task_from_plan

    for opt, path in (("--out", args.out), ("--record", args.record)):
        if path is not None:
            check_writable(path, opt)
    if args.realtime_rate is not None and not (math.isfinite(args.realtime_rate) and args.realtime_rate >= 0):
        raise InputError("", "--realtime-rate", f"must be >= 0, got {args.realtime_rate}")
    plan = read_plan(args.plan)
    scenario, problem = load_target(args.target)
    check_plan(plan, problem, str(args.plan))
    task = task_from_plan(plan, problem_file=str(problem.source))

    from ..robot.systems.arm_sim import ArmPushSim

    meshcat = None
    if args.meshcat or args.record is not None:
        from pydrake.geometry import Meshcat

        try:
            meshcat = Meshcat()
        except RuntimeError as exc:
            raise InputError("", "--meshcat" if args.meshcat else "--record", " ".join(str(exc).split())) from None
        if args.meshcat and not args.quiet:
            print(f"meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
    rate = scenario.simulator_config.target_realtime_rate if args.realtime_rate is None else args.realtime_rate
    sim = ArmPushSim(scenario, task, meshcat=meshcat, realtime_rate=rate)
    if meshcat is not None:
        add_goal_markers(meshcat, task, sim.mpu)  # before recording: a recording keeps transforms only
    if args.record is not None:
        sim.visualizer.StartRecording(bool(args.meshcat))
    pushes = plan["pushes"]
    tty = sys.stderr.isatty()
    wall0 = time.perf_counter()
    last = [0.0]

    def progress(st, k):
        if args.quiet:
            return
        now = time.perf_counter()
        if tty and now - last[0] < 0.25:
            return
        last[0] = now
        wall = now - wall0
        line = (f"sim {sim.time_s:7.2f} s | pushes {st.pushes_done + st.pushes_aborted}/{len(pushes)} "
                f"(push {k + 1} {st.mode}) | {sim.time_s / max(wall, 1e-9):.2f}x real time")
        if tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)

    faults = []
    timed_out = 0
    for k, push in enumerate(pushes):
        st = sim.execute(sim.command_from_plan(k, push), t_max_s=args.push_timeout,
                         progress=lambda s, k=k: progress(s, k))
        if st.mode == "aborted":
            faults.append({"push": k, "fault": st.fault, "detail": st.detail, "retries": st.retries})
        elif st.mode != "done" or st.last_push_id != k:
            timed_out += 1
            faults.append({"push": k, "fault": "timeout", "detail": f"not finished after {args.push_timeout} s",
                           "retries": st.retries})
        elif st.retries:
            faults.append({"push": k, "fault": "", "detail": "done after fence-on-block back-offs",
                           "retries": st.retries})
        if not args.quiet and not tty:
            wall = time.perf_counter() - wall0
            print(f"sim {sim.time_s:7.2f} s | pushes {k + 1}/{len(pushes)} (push {k + 1} {st.mode}"
                  f"{' ' + st.fault if st.fault else ''}) | {sim.time_s / max(wall, 1e-9):.2f}x real time",
                  file=sys.stderr, flush=True)
    sim.settle(0.2)
    wall = time.perf_counter() - wall0
    if tty and not args.quiet:
        print(file=sys.stderr)
    if args.record is not None:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
        write_bytes_atomic(meshcat.StaticHtml().encode("utf-8"), args.record)

    final = sim.block_state()
    st = sim.status()
    report = {
        "format": "rearrange-sim-errors", "version": 1,
        "problem": problem.name, "scenario": scenario.source or "<default scenario>",
        "plan": str(args.plan), "units": {"length": problem.units.length, "meters_per_unit": sim.mpu,
                                          "angle": "rad"},
        "pushes": len(pushes), "pushes_done": st.pushes_done, "pushes_aborted": st.pushes_aborted,
        "pushes_timed_out": timed_out, "faults": faults,
        "sim_time_s": round(sim.time_s, 4), "wall_time_s": round(wall, 3),
        "real_time_rate": round(sim.time_s / max(wall, 1e-9), 4),
        "max_block_height_m": round(float(max(sim.block_heights_m())), 5),
    }
    report.update(block_errors(task, final, plan["final_state"], sim.mpu))
    if args.out is not None:
        write_json_atomic(report, args.out)
    _print_report(report, problem)
    return 0


def _print_report(report: dict, problem) -> None:
    u = problem.units.length
    print(f"{'id':>3} {'class':<10} {'at_goal':>7} {'goal_err':>9} {'goal_ang':>8} {'surr_err':>9} {'surr_ang':>8}")
    for r in report["blocks"]:
        ge = "-" if r["goal_position_error"] is None else f"{r['goal_position_error']:.2f}"
        ga = "-" if r["goal_angle_error_rad"] is None else f"{math.degrees(r['goal_angle_error_rad']):.1f}"
        ag = "-" if r["at_goal"] is None else ("yes" if r["at_goal"] else "no")
        print(f"{r['id']:>3} {r['class'][:10]:<10} {ag:>7} {ge:>9} {ga:>8} "
              f"{r['surrogate_position_error']:>9.2f} {math.degrees(r['surrogate_angle_error_rad']):>8.1f}")
    s = report["summary"]
    sp = s["surrogate_position_error_m"]
    print(f"sim: {report['pushes_done']}/{report['pushes']} pushes done, {report['pushes_aborted']} aborted; "
          f"{s['objects_at_goal']}/{s['num_constrained']} blocks at goal; surrogate error mean "
          f"{sp['mean'] * 1e3:.2f} mm, p90 {sp['p90'] * 1e3:.2f} mm (errors in {u}, angles in deg); "
          f"{report['sim_time_s']:.1f} s simulated in {report['wall_time_s']:.1f} s "
          f"({report['real_time_rate']:.2f}x real time)", flush=True)
