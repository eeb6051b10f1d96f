"""``rearrange sim PROBLEM_OR_SCENARIO --plan plan.json``: a saved plan replayed open loop by the
simulated robot.

The diagram is the closed loop's (:func:`rearrange_drake.robot.diagram.MakeRearrangementDiagram`)
with a PlanPlayer in place of the planner: every push of the plan is sent as planned (move above,
descend, push, lift), whatever the blocks did. At the end each block's error against the goals
and against the surrogate's predicted final state (the plan's ``final_state``) is printed and,
with ``--out``, written as JSON (atomically; the per-push log is written after every push).
``--meshcat`` serves a live Meshcat (goal markers as translucent squares); ``--record`` writes a
self-contained HTML replay. Exit code 0 when the plan ran to its end (every push done or a
handled fault), 1 when the simulated-time cap ended it first, 2 for bad input, 130 interrupted.
A plan made for another problem (name, blocks or problem fingerprint differ, see
:func:`rearrange_drake.core.plan_io.check_plan_problem`) is bad input.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ..core.errors import InputError


def register(subparsers) -> None:
    from .options import output_path, positive_seconds

    p = subparsers.add_parser(
        "sim", help="execute a saved plan with the arm in the Drake station",
        description="Execute the pushes of PLAN open loop in the simulated Drake station (an iiwa-style arm "
                    "with a fence pusher), then report each block's error against the goals and against the "
                    "surrogate's predicted final state. PROBLEM_OR_SCENARIO is a scenario (shipped name such "
                    "as smoke, sorting-32, word-icra, or a scenario YAML file) or a problem (library name or "
                    "problem file; the default scenario settings are used). Exit code 0 when the plan ran, "
                    "1 when the time cap ended it, 2 for bad input, 130 when interrupted.")
    p.add_argument("target", metavar="PROBLEM_OR_SCENARIO", help="scenario name/file or problem name/file")
    p.add_argument("--plan", required=True, metavar="PLAN.json", help="plan file from `rearrange plan --out`")
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view (prints its URL)")
    p.add_argument("--record", type=output_path, metavar="OUT.html",
                   help="write a self-contained HTML replay of the run (Meshcat recording)")
    p.add_argument("--out", type=output_path, metavar="ERRORS.json", help="write the run log and per-block errors")
    p.add_argument("--realtime-rate", type=float, default=None, metavar="R",
                   help="target real-time rate (0: as fast as possible; default the scenario's "
                        "simulator_config.target_realtime_rate)")
    p.add_argument("--max-sim-s", type=positive_seconds, default=None, metavar="S",
                   help="cap on simulated seconds (default: the scenario's closed_loop.max_sim_time_s)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line; only the summary")
    p.set_defaults(func=cmd_sim)


def surrogate_errors(task, final_state, predicted_state, meters_per_unit: float) -> dict:
    """Per-block errors (problem units and SI) against the goals and the surrogate's prediction."""
    from ..core.geometry import wrap_angle
    from ..core.goals import Goals

    final = np.asarray(final_state, float)
    pred = np.asarray(predicted_state, float)
    goals = Goals(task)
    at_goal, target = goals.status(final)
    ga = goals.arrays
    constrained = ga.block_group >= 0
    rows = []
    for b in task.problem.blocks:
        k = b.id
        g = int(ga.block_group[k])
        d_goal = float(np.hypot(*(final[k, :2] - target[k, :2])))
        d_pred = float(np.hypot(*(final[k, :2] - pred[k, :2])))
        angle_weighted = g >= 0 and ga.weights[g][2] > 0
        rows.append({
            "id": k, "class": b.cls,
            "final": [round(float(v), 4) for v in final[k]],
            "predicted": [round(float(v), 4) for v in pred[k]],
            "goal": [round(float(v), 4) for v in target[k]] if constrained[k] else None,
            "at_goal": bool(at_goal[k]) if constrained[k] else None,
            "goal_position_error": round(d_goal, 4) if constrained[k] else None,
            "goal_position_error_m": round(d_goal * meters_per_unit, 6) if constrained[k] else None,
            "goal_angle_error_rad": round(abs(float(wrap_angle(final[k, 2] - target[k, 2], ga.period[k]))), 5)
            if angle_weighted else None,
            "surrogate_position_error": round(d_pred, 4),
            "surrogate_position_error_m": round(d_pred * meters_per_unit, 6),
            "surrogate_angle_error_rad": round(abs(float(wrap_angle(final[k, 2] - pred[k, 2], ga.period[k]))), 5),
        })
    sp = np.array([r["surrogate_position_error_m"] for r in rows])
    sa = np.array([r["surrogate_angle_error_rad"] for r in rows])
    gp = np.array([r["goal_position_error_m"] for r in rows if r["goal_position_error_m"] is not None])
    summary = {"objects_at_goal": int(sum(1 for r in rows if r["at_goal"])), "num_constrained": int(constrained.sum()),
               "cost": round(float(goals.cost(final)), 4), "goal_position_error_m": _stats(gp),
               "surrogate_position_error_m": _stats(sp), "surrogate_angle_error_rad": _stats(sa)}
    return {"blocks": rows, "summary": summary}


def _stats(v) -> dict:
    if len(v) == 0:
        return {"mean": None, "p90": None, "max": None}
    return {"mean": round(float(np.mean(v)), 6), "p90": round(float(np.percentile(v, 90)), 6),
            "max": round(float(np.max(v)), 6)}


def cmd_sim(args) -> int:
    from ..core.plan_io import read_plan, task_from_plan
    from ..core.problem_file import load_problem
    from ..robot.station_spec import ResolveStationSpec
    from .run import execute
    from .targets import load_target

    if args.realtime_rate is not None and not (math.isfinite(args.realtime_rate) and args.realtime_rate >= 0):
        raise InputError("", "--realtime-rate", f"must be >= 0, got {args.realtime_rate}")
    plan = read_plan(args.plan)
    scenario = load_target(args.target)
    problem = load_problem(scenario.problem)
    # refuses a plan made for another problem, even one of the same name (plan_io.check_plan_problem)
    task = task_from_plan(plan, problem_file=str(problem.source), source=str(args.plan))
    if "problem_fingerprint" not in plan:
        print(f"rearrange: warning: {args.plan} has no problem_fingerprint (an older plan file): checked against "
              f"the problem by name and blocks only", file=sys.stderr, flush=True)
    if args.realtime_rate is not None:
        scenario.simulator_config.target_realtime_rate = float(args.realtime_rate)
    if args.max_sim_s is not None:
        scenario.closed_loop.max_sim_time_s = float(args.max_sim_s)
    spec = ResolveStationSpec(scenario, task=task)
    header = {"format": "rearrange-sim", "version": 2, "command": "sim", "target": args.target,
              "scenario": scenario.source or "<default scenario>", "problem": problem.name,
              "problem_file": str(problem.source), "plan": str(args.plan), "plan_pushes": len(plan["pushes"]),
              "estimator": scenario.estimator, "seed": plan.get("seed")}

    def extend(log, outcome, diagram, context):
        if outcome.final_poses_m is None:
            return
        final = spec.to_problem(outcome.final_poses_m)
        log.update(surrogate_errors(task, final, plan["final_state"], spec.meters_per_unit))
        plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
        pctx = plant.GetMyContextFromRoot(context)
        heights = [plant.EvalBodyPoseInWorld(pctx, plant.GetBodyByName(f"block_{b.id}")).translation()[2]
                   for b in problem.blocks]
        log["max_block_height_m"] = round(float(max(heights)), 5)

    outcome, log = execute(args, scenario, plan=plan, spec=spec, header=header, extend=extend)
    _print_report(log, problem, len(plan["pushes"]))
    if outcome.interrupted:
        return 130
    finished = outcome.status.pushes_done + outcome.status.pushes_aborted >= len(plan["pushes"]) or outcome.status.mode == "solved"
    return 0 if finished else 1


def _print_report(report: dict, problem, planned: int) -> None:
    u = problem.units.length
    if "blocks" in report and report["blocks"] and "surrogate_position_error" in report["blocks"][0]:
        print(f"{'id':>3} {'class':<10} {'at_goal':>7} {'goal_err':>9} {'goal_ang':>8} {'surr_err':>9} {'surr_ang':>8}")
        for r in report["blocks"]:
            ge = "-" if r["goal_position_error"] is None else f"{r['goal_position_error']:.2f}"
            ga = "-" if r["goal_angle_error_rad"] is None else f"{math.degrees(r['goal_angle_error_rad']):.1f}"
            ag = "-" if r["at_goal"] is None else ("yes" if r["at_goal"] else "no")
            print(f"{r['id']:>3} {r['class'][:10]:<10} {ag:>7} {ge:>9} {ga:>8} "
                  f"{r['surrogate_position_error']:>9.2f} {math.degrees(r['surrogate_angle_error_rad']):>8.1f}")
    s = report.get("summary", {})
    sp = s.get("surrogate_position_error_m", {}) or {}
    err = (f"surrogate error mean {sp['mean'] * 1e3:.2f} mm, p90 {sp['p90'] * 1e3:.2f} mm (errors in {u}, angles "
           f"in deg); " if sp.get("mean") is not None else "")
    print(f"sim: {report['pushes_done']}/{planned} pushes done, {report['pushes_aborted']} aborted; "
          f"{s.get('objects_at_goal', report['objects_at_goal'])}/{s.get('num_constrained', report['num_objects'])} "
          f"blocks at goal; {err}{report['sim_time_s']:.1f} s simulated in {report['wall_time_s']:.1f} s "
          f"({report['real_time_rate']:.2f}x real time)", flush=True)
