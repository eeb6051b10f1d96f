"""Simulated time per push of the Drake station executing a Sorting-32 plan open loop.

The rearrangement diagram (``rearrange_drake.robot.diagram.MakeRearrangementDiagram`` with
``plan=``: a PlanPlayer sends the plan's pushes to the PushController, the ground-truth
estimator closes the loop, as ``rearrange sim``) runs the first ``--pushes`` pushes of a plan
(default: ``rearrange plan sorting-32`` with seed 0, made here if ``--plan`` is not given) on the
``sorting-32`` scenario. A push's *cycle* is the simulated time from the moment its command is
sent to the moment the next one is sent (transit, descent, dwell, push, settle, lift, the
loop's ``closed_loop.settle_s`` wait for a fresh estimate); its *motion* (what item 2 of issue 11 counts:
transit, descent, push, lift) ends with the controller's last trajectory for it (retries
included), read from the controller's state. Reported: the median and 90th percentile of the cycle
(s, simulated), the total simulated time, wall and CPU time of the process (one core), the
outcome of every push (done / aborted: fault) and the final block poses (m, rad), so that two
runs can be compared push for push (``--compare A.json B.json``).

``--kinematic`` plans the same pushes' trajectories one after the other with the controller's
motion planner alone (no plant, no physics: each push starts where the previous one ended,
``closed_loop.settle_s`` plus one control period after it): the cycle time the station would
take if no push landed on a block, cheap enough for every push of the plan. With ``--run-log
RUN.json`` (a ``rearrange run`` log) it times the commands that closed-loop run sent instead, in
the run's scenario, and prints the log's own motion median beside it (as the loop saw each push
end: up to one ``closed_loop.period_s`` late; retries included).

``--set KEY=VALUE`` overrides a scenario field (dotted path, value parsed as YAML), e.g.
``--set pusher.return_home=true`` or ``--set plant_config.time_step=0.004``.

Usage (from the repository root)::

    nice -n 10 taskset -c 1 python benchmarks/push_cycle.py --pushes 40 \\
        --json benchmarks/results/push_cycle.json
    python benchmarks/push_cycle.py --compare benchmarks/results/push_cycle.json other.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time


def _set(obj, dotted: str, text: str) -> None:
    import yaml

    *head, last = dotted.split(".")
    for k in head:
        obj = getattr(obj, k)
    if not hasattr(obj, last):
        raise SystemExit(f"push_cycle: no scenario field {dotted}")
    setattr(obj, last, yaml.safe_load(text))


def _ctl(args) -> dict:
    import yaml

    return {k: yaml.safe_load(v) for k, _, v in (item.partition("=") for item in args.ctl)}


def _plan(path: str | None) -> tuple[dict, str]:
    from rearrange_drake.core.plan_io import read_plan

    if path is None:
        path = os.path.join(tempfile.gettempdir(), "push_cycle_sorting-32.json")
        if not os.path.exists(path):
            subprocess.run(["rearrange", "plan", "sorting-32", "--seed", "0", "--quiet", "--out", path], check=True)
    return read_plan(path), path


def _apply_sets(scenario, items) -> None:
    """Apply ``--set KEY=VALUE`` items to ``scenario``."""
    for item in items:
        key, _, value = item.partition("=")
        _set(scenario, key, value)


def _setup(args):
    """The plan, its path, the scenario with ``--set`` applied, and the plan's task."""
    from rearrange_drake.core.plan_io import task_from_plan
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.scenario import LoadScenario

    plan, plan_path = _plan(args.plan)
    scenario = LoadScenario(filename=args.scenario)
    _apply_sets(scenario, args.set)
    problem = load_problem(scenario.problem)
    return plan, plan_path, scenario, task_from_plan(plan, problem_file=str(problem.source), source=plan_path)


def run(args) -> dict:
    import numpy as np
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    plan, plan_path, scenario, task = _setup(args)
    plan = dict(plan, pushes=plan["pushes"][:args.pushes])
    n = len(plan["pushes"])
    spec = ResolveStationSpec(scenario, task=task)
    diagram = MakeRearrangementDiagram(scenario, spec=spec, plan=plan, controller=_ctl(args))
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    planner = diagram.GetSubsystemByName("planner")
    pctx = planner.GetMyContextFromRoot(context)
    ctrl = diagram.GetSubsystemByName("push_controller")
    cctx = ctrl.GetMyContextFromRoot(context)
    traj_end = {}  # push id -> end time (s) of the last trajectory the controller planned for it
    simulator.Initialize()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while not planner.get_loop_state(pctx).status.finished and context.get_time() < args.max_sim_s:
        simulator.AdvanceTo(context.get_time() + 0.05)
        st = cctx.get_abstract_state(0).get_value()
        if st.traj is not None and st.status.mode == "busy":
            traj_end[st.status.last_push_id] = st.traj.end_time_s
    wall, cpu, sim_s = time.perf_counter() - wall0, time.process_time() - cpu0, context.get_time()
    records = planner.get_loop_state(pctx).records
    sent = [r.t_sent_s for r in records]
    # the motion ends when the controller's last trajectory for the push does (the loop
    # notices it at its next period_s update, which t_end_s records)
    ends = [traj_end.get(r.command.id, r.t_end_s) for r in records]
    cycles = [b - a for a, b in zip(sent, sent[1:])]
    motions = [e - s for s, e in zip(sent, ends)]
    poses = np.asarray(diagram.GetOutputPort("block_poses").Eval(context)).reshape(-1, 3)
    params = diagram.GetSubsystemByName("push_controller").params if _has(diagram, "push_controller") else None
    return {
        "command": " ".join(["python", "benchmarks/push_cycle.py"] + sys.argv[1:]),
        "scenario": args.scenario, "overrides": args.set + args.ctl, "plan": plan_path, "pushes_run": n,
        "controller": {k: v for k, v in vars(params).items()} if params is not None else None,
        "machine": _machine(), "sim_s": sim_s, "wall_s": wall, "cpu_s": cpu,
        "wall_per_sim_s": wall / sim_s, "cpu_per_sim_s": cpu / sim_s,
        "cycle_median_s": float(np.median(cycles)) if cycles else None,
        "cycle_p90_s": float(np.percentile(cycles, 90)) if cycles else None,
        "cycle_mean_s": float(np.mean(cycles)) if cycles else None,
        "motion_median_s": float(np.median(motions)),
        "motion_p90_s": float(np.percentile(motions, 90)),
        "cycles_s": cycles, "t_sent_s": sent, "t_end_s": ends, "t_end_seen_by_loop_s": [r.t_end_s for r in records],
        "outcomes": [("aborted:" + r.fault if r.fault else "done") if r.finished else "unfinished" for r in records],
        "final_poses": poses.tolist(),
    }


def run_kinematic(args) -> dict:
    """Trajectory durations only (see the module docstring)."""
    import numpy as np

    from rearrange_drake.robot.station_spec import ResolveStationSpec
    from rearrange_drake.robot.systems.push_controller import MakeArmControllerPlant, PushControllerParams
    from rearrange_drake.robot.systems.push_motion import PushMotionPlanner

    if args.run_log:  # the commands (SI) a closed-loop run sent, in its scenario
        log = json.loads(open(args.run_log).read())
        from rearrange_drake.robot.scenario import LoadScenario

        scenario, plan_path = LoadScenario(filename=log["scenario"]), args.run_log
        _apply_sets(scenario, args.set)
        spec = ResolveStationSpec(scenario)
        commands = [(p["command"]["start_xy_m"], p["command"]["direction"], p["command"]["distance_m"])
                    for p in log["pushes"] if p.get("command")]
        observed = [p["t_end_s"] - p["t_sent_s"] for p in log["pushes"][:args.pushes]
                    if p.get("command") and p.get("t_end_s") is not None]  # not the push a cap cut short
    else:
        plan, plan_path, scenario, task = _setup(args)
        spec = ResolveStationSpec(scenario, task=task)
        mpu = spec.meters_per_unit
        commands = [(np.asarray(p["start"][:2]) * mpu, p["direction"], float(p["distance"]) * mpu)
                    for p in plan["pushes"]]
        observed = None
    params = PushControllerParams.from_spec(spec, **_ctl(args))
    planner = PushMotionPlanner(MakeArmControllerPlant(spec), params)
    wait = scenario.closed_loop.settle_s + params.control_period_s
    q, t, sent, phases = np.asarray(params.home_positions_rad, float), 0.0, [], {}
    wall0 = time.perf_counter()
    for start, direction, distance in commands[:args.pushes]:
        d = np.asarray(direction, float)
        traj = planner.plan_push(t, q, np.asarray(start, float), d / np.linalg.norm(d), float(distance))
        for name, t0, t1 in traj.phases:
            phases.setdefault(name, []).append(t1 - t0)
        sent.append(t)
        q, t = traj.end_positions_rad, traj.end_time_s + wait
    cycles = list(np.diff(sent + [t]))
    return {"mode": "kinematic", "scenario": log["scenario"] if args.run_log else args.scenario,
            "overrides": args.set + args.ctl, "plan": plan_path,
            "pushes_run": len(sent), "controller": dict(vars(params)), "sim_s": t, "wall_s": time.perf_counter() - wall0,
            "cycle_median_s": float(np.median(cycles)), "cycle_p90_s": float(np.percentile(cycles, 90)),
            "cycle_mean_s": float(np.mean(cycles)), "cycles_s": cycles,
            "motion_median_s": float(np.median(cycles)) - wait, "motion_p90_s": float(np.percentile(cycles, 90)) - wait,
            "loop_wait_s": wait, "phase_median_s": {k: float(np.median(v)) for k, v in phases.items()},
            "run_log_motion_median_s": None if observed is None else float(np.median(observed))}


def _has(diagram, name: str) -> bool:
    try:
        diagram.GetSubsystemByName(name)
        return True
    except RuntimeError:
        return False


def _machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "load_average": os.getloadavg()}
    try:
        from importlib.metadata import version

        info["drake"] = version("drake")
    except Exception:  # pragma: no cover
        pass
    return info


def compare(a_path: str, b_path: str) -> None:
    """Final block pose difference (position mean / max, mm; yaw max, deg) and push outcome changes."""
    import math

    import numpy as np

    a, b = (json.load(open(p)) for p in (a_path, b_path))
    pa, pb = np.asarray(a["final_poses"]), np.asarray(b["final_poses"])
    d = np.linalg.norm(pa[:, :2] - pb[:, :2], axis=1) * 1e3
    dyaw = np.abs((pa[:, 2] - pb[:, 2] + math.pi / 4) % (math.pi / 2) - math.pi / 4)
    changed = [i for i, (x, y) in enumerate(zip(a["outcomes"], b["outcomes"])) if x != y]
    print(f"pushes {len(a['outcomes'])} / {len(b['outcomes'])}; final block position difference mean {d.mean():.3f} mm, "
          f"max {d.max():.3f} mm; yaw max {math.degrees(dyaw.max()):.2f} deg; outcome changes: {changed or 'none'}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sorting-32")
    parser.add_argument("--plan", default=None, help="plan file (default: rearrange plan sorting-32, seed 0)")
    parser.add_argument("--pushes", type=int, default=40, help="run the plan's first N pushes")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--ctl", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a PushControllerParams field (value parsed as YAML)")
    parser.add_argument("--max-sim-s", type=float, default=1000.0)
    parser.add_argument("--kinematic", action="store_true", help="trajectory durations only, no plant")
    parser.add_argument("--run-log", default=None, metavar="RUN.json",
                        help="with --kinematic: the pushes a closed-loop run sent (rearrange run --out), in its "
                             "scenario, instead of a plan's")
    parser.add_argument("--json", default=None)
    parser.add_argument("--compare", nargs=2, default=None, metavar=("A.json", "B.json"))
    args = parser.parse_args(argv)
    if args.compare:
        compare(*args.compare)
        return 0
    if args.kinematic:
        out = run_kinematic(args)
        print(f"{out['pushes_run']} pushes (kinematic): cycle median {out['cycle_median_s']:.3f} s, p90 "
              f"{out['cycle_p90_s']:.3f} s, motion median {out['motion_median_s']:.3f} s, total {out['sim_s']:.1f} s; "
              "phase medians "
              + ", ".join(f"{k} {v:.3f}" for k, v in out["phase_median_s"].items())
              + ("" if out["run_log_motion_median_s"] is None else
                 f"; the run log's motion median (as the loop saw it): {out['run_log_motion_median_s']:.3f} s"),
              flush=True)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1, default=str)
        return 0
    out = run(args)
    cycle = ("cycle median -" if out["cycle_median_s"] is None else  # one push: no cycle between two
             f"cycle median {out['cycle_median_s']:.3f} s, p90 {out['cycle_p90_s']:.3f} s")
    print(f"{out['pushes_run']} pushes: {cycle}, "
          f"motion median {out['motion_median_s']:.3f} s, p90 {out['motion_p90_s']:.3f} s (simulated); {out['sim_s']:.1f} s simulated in {out['wall_s']:.1f} s wall, {out['cpu_s']:.1f} s CPU "
          f"({out['wall_per_sim_s']:.2f} wall s / sim s); outcomes: "
          f"{sum(o == 'done' for o in out['outcomes'])} done, {sum(o.startswith('aborted') for o in out['outcomes'])} aborted",
          flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
