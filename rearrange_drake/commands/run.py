"""``rearrange run SCENARIO``: the closed loop in the simulated station.

The planner system plans from the estimated block poses (AprilTags seen by the scenario's
cameras by default), sends one push at a time to the arm's PushController, and after each push
follows, repairs or replans (see :mod:`rearrange_drake.core.planning.replanning`). A live line
shows simulated time, pushes, objects at goal, replans and the real-time rate. ``--out`` writes
the run log (JSON, atomically, after every push, so an interrupted run keeps what was done).
Exit code 0 solved, 1 not solved within the caps, 2 bad input, 130 interrupted.
``--resume RUN.json`` goes on with a simulated run that was stopped (killed, interrupted, or the
machine went away) from the last push boundary in its log (:mod:`rearrange_drake.robot.resume`).
``--hardware`` runs the same loop against the arm over LCM
(:mod:`rearrange_drake.commands.run_hardware`).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from ..core.errors import InputError
from ..core.planning import ALGORITHMS
from ..robot.scenario import ESTIMATORS
from .progress import ProgressLine


def register(subparsers) -> None:
    from .options import int_at_least, output_path, positive_seconds

    p = subparsers.add_parser(
        "run", help="rearrange the blocks closed loop with the simulated robot",
        description="Close the loop in the simulated Drake station: estimate the block poses, plan pushes on "
                    "the planar surrogate (ILS by default), execute them one at a time with the arm, re-estimate, "
                    "and follow, repair or replan until every block is at its goal. SCENARIO is a scenario "
                    "(shipped name such as smoke, sorting-32, word-icra, or a scenario YAML file) or a problem "
                    "(library name or problem file, in the default scenario). Exit code 0 when solved, 1 when "
                    "not solved within the caps, 2 for bad input, 130 when interrupted.")
    p.add_argument("target", metavar="SCENARIO", help="scenario name/file or problem name/file")
    p.add_argument("--estimator", choices=ESTIMATORS, default="apriltag",
                   help="block poses from AprilTags in the cameras' images (default) or the simulator's ground truth")
    p.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                   help="planner (default: the scenario's closed_loop.algorithm, ils)")
    p.add_argument("--seed", type=int_at_least(0), default=None, metavar="N",
                   help="seed of the initial state and of the planner (default: the scenario's seed)")
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view (prints its URL)")
    p.add_argument("--record", type=output_path, metavar="OUT.html",
                   help="write a self-contained HTML replay of the run (Meshcat recording)")
    p.add_argument("--max-sim-s", type=positive_seconds, default=None, metavar="S",
                   help="cap on simulated seconds (default: the scenario's closed_loop.max_sim_time_s, 1800)")
    p.add_argument("--replan-time", type=positive_seconds, default=None, metavar="S",
                   help="planning budget of each replan in wall seconds (default: the scenario's, 3)")
    p.add_argument("--max-iterations", type=int_at_least(1), default=None, metavar="N",
                   help="cap each plan at N policy steps (with generous budgets: repeatable for a seed)")
    p.add_argument("--realtime-rate", type=float, default=None, metavar="R",
                   help="target real-time rate (0: as fast as possible; default the scenario's simulator_config)")
    p.add_argument("--out", type=output_path, metavar="RUN.json", help="write the run log as JSON (after every push)")
    p.add_argument("--resume", metavar="RUN.json", default=None,
                   help="go on with the stopped simulated run logged in RUN.json (same scenario, --seed, --estimator "
                        "and --algorithm), from its last push boundary; the log is extended (in --out, default "
                        "RUN.json itself)")
    p.add_argument("--log-states", action="store_true",
                   help="also write each push's block states to the run log (decided from, predicted, observed; "
                        "9 numbers per block per push), to render pushes afterwards")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line; only the summary")
    h = p.add_argument_group("hardware", "the real arm over LCM (see docs/real_robot.md)")
    h.add_argument("--hardware", action="store_true",
                   help="run against the arm over LCM (IIWA_COMMAND / IIWA_STATUS) and the hardware cameras "
                        "(the scenario's hardware.cameras, else its cameras' images over LCM), in real time")
    h.add_argument("--dry-run", action="store_true",
                   help="with --hardware: plan and check the next push, print it and draw it in Meshcat "
                        "(--meshcat, --record), sending no command at all")
    h.add_argument("--lcm-url", default=None, metavar="URL",
                   help="LCM URL of the arm (and LCM cameras), e.g. udpm://239.255.76.67:7667?ttl=0 "
                        "(default: the scenario's lcm_buses)")
    h.add_argument("--status-timeout-s", type=positive_seconds, default=None, metavar="S",
                   help="refuse to start when no IIWA_STATUS arrives within S wall seconds, and stop when it is "
                        "lost for that long (default: the scenario's hardware.status_timeout_s, 3)")
    h.add_argument("--video", action="append", default=[], metavar="NAME=SOURCE",
                   help="read camera NAME from OpenCV VideoCapture SOURCE (a device index, URL, video file or "
                        "image pattern) instead of the scenario's source (repeatable)")
    p.set_defaults(func=cmd_run)


def configure(scenario, args):
    """Apply the command-line overrides to ``scenario`` (in place)."""
    if args.seed is not None:
        scenario.seed = int(args.seed)
    scenario.estimator = args.estimator
    hardware_cameras = bool(getattr(args, "hardware", False) and scenario.hardware.cameras)
    if args.estimator == "apriltag" and not scenario.cameras and not hardware_cameras:
        raise InputError(scenario.source or "<scenario>", "cameras",
                         "the apriltag estimator needs at least one camera (or use --estimator ground_truth)")
    loop = scenario.closed_loop
    if args.algorithm is not None:
        loop.algorithm = args.algorithm
    if args.max_sim_s is not None:
        loop.max_sim_time_s = float(args.max_sim_s)
    if args.replan_time is not None:
        loop.replan_time_s = float(args.replan_time)
    if args.max_iterations is not None:
        loop.max_iterations = int(args.max_iterations)
    if getattr(args, "hardware", False):
        from .run_hardware import configure_hardware

        configure_hardware(scenario, args)
    elif args.realtime_rate is not None:
        if not (math.isfinite(args.realtime_rate) and args.realtime_rate >= 0):
            raise InputError("", "--realtime-rate", f"must be >= 0, got {args.realtime_rate}")
        scenario.simulator_config.target_realtime_rate = float(args.realtime_rate)


def execute(args, scenario, *, plan=None, spec=None, header: dict, extend=None, resume=None):
    """Build the diagram for ``scenario`` (closed loop, or ``plan`` replayed), run it with the
    command's options (``meshcat``, ``record``, ``out``, ``quiet``) and write ``--out`` (after
    every push and at the end) and ``--record``. ``extend(log, outcome, diagram, context)`` may
    add to the final log. ``resume``: a :class:`~rearrange_drake.robot.resume.Resume` to go on
    from (``spec`` already from :func:`~rearrange_drake.robot.resume.ResumedSpec`); the log then
    covers the whole run. Returns (RunOutcome, log)."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from ..core.files import write_bytes_atomic, write_json_atomic
    from ..robot.diagram import MakeRearrangementDiagram
    from ..robot.execution import AddGoalMarkers, SimulateRearrangement, run_report
    from ..robot.station_spec import ResolveStationSpec
    from .targets import open_meshcat

    for opt, path in (("--out", args.out), ("--record", args.record)):
        if path is not None:
            from .options import check_writable

            check_writable(path, opt)
    spec = spec if spec is not None else ResolveStationSpec(scenario)
    meshcat = open_meshcat("--meshcat" if args.meshcat else "--record", args.quiet) \
        if (args.meshcat or args.record is not None) else None
    diagram = MakeRearrangementDiagram(scenario, meshcat=meshcat, plan=plan, spec=spec,
                                       so_far=None if resume is None else resume.so_far)
    planner = diagram.GetSubsystemByName("planner")
    if hasattr(planner, "warmup"):
        compile_s = planner.warmup()
        if not args.quiet:
            print(f"surrogate kernels {'compiled' if compile_s > 5 else 'loaded'} in {compile_s:.2f} s",
                  file=sys.stderr, flush=True)
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    viz = None
    if meshcat is not None:
        AddGoalMarkers(meshcat, spec.task, spec.meters_per_unit)
        # look at the table from the side opposite the arm, a little above it
        x0, x1, y0, y1 = spec.table_xy_bounds_m
        meshcat.SetCameraPose(np.array([0.0, y1 + 0.35, 0.55]), np.array([0.0, 0.0, 0.0]))
        viz = diagram.GetSubsystemByName("meshcat_visualizer")
        if args.record is not None:
            viz.StartRecording(bool(args.meshcat))

    from ..robot.execution import RunOutcome, block_heights_tilts, block_transforms, not_flat_ids
    from ..robot.resume import resume_state, shift_segment_log

    # when blocks stop lying flat (tipped, rolled onto a side, lifted), after which push: from the
    # simulator's true poses (not on hardware), so that a run log says which push did it
    heights = block_heights_tilts(diagram, simulator.get_context())
    tracks_flat = heights is not None
    flat_events: list[dict] = []
    not_flat_before: list[int] = not_flat_ids(heights) if tracks_flat else []  # (a resumed run may start tipped)
    boundary: dict = {}  # the true block poses at the last push boundary (resume_state)

    def report(outcome_like) -> dict:
        log = run_report(spec, outcome_like, header=header, states=bool(getattr(args, "log_states", False)))
        if tracks_flat:
            log["not_flat_events"] = list(flat_events)
        if boundary:
            log["resume_state"] = dict(boundary)
        if resume is not None:
            return shift_segment_log(resume, log)
        log["segments"] = [{"first_push": 0, "sim_time_s": 0.0, "wall_time_s": 0.0}]
        return log

    def write(outcome_like):
        if args.out is not None:
            write_json_atomic(report(outcome_like), args.out)

    wall0 = time.perf_counter()

    def on_push(loop):
        nonlocal not_flat_before
        t = simulator.get_context().get_time()
        last = max((r.index for r in loop.records if r.finished), default=None)
        poses = block_transforms(diagram, simulator.get_context())
        if poses is not None:
            boundary.update(resume_state(poses, after_push=last, sim_time_s=t))
        if tracks_flat:
            now = not_flat_ids(block_heights_tilts(diagram, simulator.get_context()))
            if now != not_flat_before:
                flat_events.append({"after_push": last, "t_s": round(t, 3),
                                    "newly_not_flat": sorted(set(now) - set(not_flat_before)),
                                    "flat_again": sorted(set(not_flat_before) - set(now))})
                not_flat_before = now
        write(RunOutcome(loop.status, loop, None, t, time.perf_counter() - wall0))

    progress = ProgressLine(sys.stderr, enabled=not args.quiet)
    on_progress, sim_cap_s = progress, scenario.closed_loop.max_sim_time_s + 1.0
    if resume is not None:  # the live line and the cap count the whole run
        from dataclasses import replace

        n0, t0, w0 = resume.so_far.pushes_sent, resume.so_far.sim_time_s, resume.wall_time_s
        sim_cap_s = max(sim_cap_s - t0, 0.0)

        def on_progress(status, sim_s, wall_s):
            progress(replace(status, pushes_sent=status.pushes_sent + n0), sim_s + t0, wall_s + w0)
    try:
        outcome = SimulateRearrangement(diagram, simulator, max_sim_s=sim_cap_s,
                                        on_push=on_push, on_progress=on_progress)
    finally:
        progress.close()
    log = report(outcome)
    if extend is not None:
        extend(log, outcome, diagram, simulator.get_context())
    if args.out is not None:
        write_json_atomic(log, args.out)
    if viz is not None and args.record is not None:
        viz.StopRecording()
        viz.PublishRecording()
        write_bytes_atomic(meshcat.StaticHtml().encode("utf-8"), args.record)
        if not args.quiet:
            print(f"wrote {args.record}", file=sys.stderr, flush=True)
    return outcome, log


def _print_summary(log: dict, spec) -> None:
    pe = log.get("goal_position_error_mm", {}) or {}
    ye = log.get("goal_yaw_error_deg", {}) or {}
    err = (f"; final error vs goal mean {pe['mean']:.1f} mm, max {pe['max']:.1f} mm"
           if pe.get("mean") is not None else "")
    if ye.get("mean") is not None:
        err += f", yaw mean {ye['mean']:.1f} deg"
    reason = f" ({log['reason']})" if log.get("reason") else ""
    print(f"{'solved' if log['solved'] else 'NOT solved'}{reason}: {spec.problem.name} seed {log.get('seed')}, "
          f"{log.get('final_objects_at_goal', log['objects_at_goal'])}/{log['num_objects']} objects at goal, "
          f"{log['pushes_sent']} pushes ({log['pushes_aborted']} aborted), {log['replans']} replans, "
          f"{log['repairs']} repairs{err}; {log['sim_time_s']:.1f} s simulated in {log['wall_time_s']:.1f} s",
          flush=True)


def cmd_run(args) -> int:
    from .targets import load_target

    if args.hardware and args.resume is not None:
        raise InputError("", "--resume", "only for simulated runs (a real table's state is whatever it is now)")
    if not args.hardware:
        for option, given in (("--dry-run", args.dry_run), ("--lcm-url", args.lcm_url is not None),
                              ("--status-timeout-s", args.status_timeout_s is not None), ("--video", args.video)):
            if given:
                raise InputError("", option, "only with --hardware")
    scenario = load_target(args.target)
    configure(scenario, args)
    header = {"format": "rearrange-run", "version": 1, "command": "run", "target": args.target,
              "scenario": scenario.source or "<default scenario>", "problem": None,
              "estimator": scenario.estimator, "algorithm": scenario.closed_loop.algorithm, "seed": scenario.seed}
    from ..robot.station_spec import ResolveStationSpec

    spec = ResolveStationSpec(scenario)
    header["problem"] = spec.problem.name
    header["problem_file"] = str(spec.problem.source)
    if args.hardware:
        from .run_hardware import execute_hardware

        code, log = execute_hardware(args, scenario, spec, header)
        if not args.dry_run:
            _print_summary(log, spec)
        return code
    resume = None
    if args.resume is not None:
        from pathlib import Path

        from ..robot.resume import LoadRunLog, ResumedSpec

        resume = LoadRunLog(args.resume, header=header, num_blocks=len(spec.blocks),
                            table_xy_bounds_m=spec.table_xy_bounds_m)
        if resume.so_far.sim_time_s >= scenario.closed_loop.max_sim_time_s:
            raise InputError(str(args.resume), "resume_state.sim_time_s",
                             f"the run already used its {scenario.closed_loop.max_sim_time_s:.0f} simulated s "
                             f"({resume.so_far.sim_time_s:.1f} s); raise --max-sim-s to go on")
        spec = ResumedSpec(spec, resume)
        if args.out is None:
            args.out = Path(args.resume)
        if not args.quiet:
            print(f"resuming {args.resume} after push {resume.so_far.pushes_sent - 1} "
                  f"({resume.so_far.sim_time_s:.1f} s simulated)", file=sys.stderr, flush=True)
    outcome, log = execute(args, scenario, spec=spec, header=header, resume=resume)
    _print_summary(log, spec)
    if outcome.interrupted:
        return 130
    return 0 if log["solved"] else 1


__all__ = ["cmd_run", "configure", "execute", "register"]
