"""``rearrange run SCENARIO --hardware [--dry-run]``: the closed loop against the arm over LCM.

The same diagram as in simulation (planner, PushController, AprilTag estimator), with the LCM
station, the hardware cameras and the CommandGuard
(:mod:`rearrange_drake.robot.hardware.command_guard`), simulated in real time and never faster
(after a stall, e.g. the process starved of CPU, it resumes where it was rather than catching
up, which would send the arm the lost time's motion in a burst). Before anything
is built to move, the first ``IIWA_STATUS`` must arrive within ``--status-timeout-s`` (else exit 2:
the run cannot start, like a camera that cannot be opened). ``--dry-run`` builds no command
publisher at all: it plans the next push, checks its whole arm motion against the limits, prints
it and draws it in Meshcat (``--meshcat``, ``--record``). Exit codes: 0 solved (dry run: a push
that passes the checks, or nothing to do), 1 not solved, stopped by a safety check or a lost
``IIWA_STATUS`` (the arm held its position; the reason is printed), 2 bad input or no robot, 130
interrupted (the arm held its position first).
"""

from __future__ import annotations

import sys
import time

from ..core.errors import InputError


def parse_video(items) -> dict:
    """``NAME=SOURCE`` strings -> {name: source}; InputError naming ``--video`` otherwise."""
    out = {}
    for text in items or ():
        name, sep, source = str(text).partition("=")
        if not sep or not name or not source:
            raise InputError("", "--video", f"must be NAME=SOURCE (a device index, URL, video file or image "
                                            f"pattern), got {text!r}")
        out[name] = source
    return out


def configure_hardware(scenario, args) -> None:
    """Apply the hardware options to ``scenario`` (in place); InputError for a bad combination."""
    from pydrake.lcm import DrakeLcmParams

    if scenario.estimator != "apriltag":
        raise InputError("", "--estimator", "on hardware the block poses come from the cameras: use apriltag "
                                            "(ground_truth needs the simulated station)")
    if args.realtime_rate is not None and args.realtime_rate != 1.0:
        raise InputError("", "--realtime-rate", f"must be 1 on hardware (the arm lives in real time), "
                                                f"got {args.realtime_rate:g}")
    scenario.simulator_config.target_realtime_rate = 1.0
    if args.lcm_url is not None:
        scenario.lcm_buses[scenario.arm.driver.lcm_bus] = DrakeLcmParams(lcm_url=args.lcm_url)
        for cam in scenario.hardware.cameras.values():
            scenario.lcm_buses.setdefault(cam.lcm_bus, DrakeLcmParams(lcm_url=args.lcm_url))
    if args.status_timeout_s is not None:
        scenario.hardware.status_timeout_s = float(args.status_timeout_s)


def arm_lcm(scenario):
    """A DrakeLcm on the arm's bus (``arm.driver.lcm_bus`` of ``lcm_buses``); InputError naming
    the key when the bus is missing or its URL does not open."""
    from pydrake.lcm import DrakeLcm

    bus = scenario.arm.driver.lcm_bus
    where = scenario.source or "<scenario>"
    if bus not in scenario.lcm_buses:
        raise InputError(where, "lcm_buses", f"the hardware station needs the bus {bus!r} (arm.driver.lcm_bus)")
    try:
        return DrakeLcm(scenario.lcm_buses[bus])
    except Exception as exc:  # noqa: BLE001 - Drake raises RuntimeError for a URL that does not open
        raise InputError(where, f"lcm_buses.{bus}.lcm_url", " ".join(str(exc).split())) from None


def _guard_json(gs) -> dict:
    return {"mode": gs.mode, "reason": gs.reason, "holds": gs.holds, "refused": gs.refused,
            "delay_s": round(gs.delay_s, 3)}


def _draw_observed(meshcat, spec, loop) -> None:
    from ..robot.hardware.runner import DrawDryRun, DryRunResult

    DrawDryRun(meshcat, spec, DryRunResult(loop.status, loop, None, 0.0, (), "", None), prefix="hardware")


def execute_hardware(args, scenario, spec, header: dict):
    """Build and run the hardware diagram for ``scenario`` with the command's options; returns
    (exit code, log)."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from ..core.files import write_bytes_atomic, write_json_atomic
    from ..robot.diagram import MakeRearrangementDiagram
    from ..robot.execution import RunOutcome, run_report
    from ..robot.hardware.runner import DrawDryRun, DryRun, RunOnHardware, WaitForIiwaStatus
    from .options import check_writable
    from .targets import open_meshcat

    for opt, path in (("--out", args.out), ("--record", args.record)):
        if path is not None:
            check_writable(path, opt)
    if args.record is not None and not args.dry_run:
        raise InputError("", "--record", "on hardware only with --dry-run (there is no simulated scene to record)")
    video = parse_video(args.video)
    lcm = arm_lcm(scenario)
    diagram = MakeRearrangementDiagram(scenario, hardware=True, spec=spec, lcm=lcm, send_commands=not args.dry_run,
                                       video=video)
    url = lcm.get_lcm_url()
    info = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    header = dict(header, hardware={"lcm_url": url, "dry_run": bool(args.dry_run)})
    meshcat = open_meshcat("--meshcat" if args.meshcat else "--record", args.quiet) \
        if (args.meshcat or args.record is not None) else None
    planner = diagram.GetSubsystemByName("planner")
    if hasattr(planner, "warmup"):
        compile_s = planner.warmup()
        info(f"surrogate kernels {'compiled' if compile_s > 5 else 'loaded'} in {compile_s:.2f} s")
    waited = WaitForIiwaStatus(diagram, lcm, scenario.hardware.status_timeout_s)
    info(f"IIWA_STATUS on {url} after {waited:.2f} s")
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.set_target_realtime_rate(1.0)  # (the run itself is paced by RunOnHardware: no catching up)

    if args.dry_run:
        timeout = scenario.closed_loop.first_estimate_timeout_s + (scenario.closed_loop.first_plan_time_s or 60.0) + 5
        result = DryRun(diagram, simulator, timeout_s=timeout)
        log = run_report(spec, RunOutcome(result.status, result.loop, None, simulator.get_context().get_time(), 0.0),
                         header=header)
        log["dry_run"] = {"problem": result.problem, "motion_s": round(result.motion_s, 3),
                          "phases": list(result.phases)}
        if meshcat is not None:
            DrawDryRun(meshcat, spec, result)
            if args.record is not None:
                write_bytes_atomic(meshcat.StaticHtml().encode("utf-8"), args.record)
                info(f"wrote {args.record}")
        if args.out is not None:
            write_json_atomic(log, args.out)
        st = result.status
        if result.record is None:
            if st.mode == "solved":
                print(f"dry run: nothing to do, {st.objects_at_goal}/{st.num_objects} objects at goal "
                      f"(no command was sent)", flush=True)
                return 0, log
            print(f"dry run: no push ({st.reason or result.problem}); no command was sent", flush=True)
            return 1, log
        r = result.record
        c = r.command
        verdict = ("every command passes the joint position, velocity and workspace limits" if not result.problem
                   else f"it would be REFUSED: {result.problem}")
        print(f"dry run: next push {r.index} ({r.kind}): pusher from ({c.start_xy_m[0]:.3f}, {c.start_xy_m[1]:.3f}) m "
              f"along ({c.direction[0]:.3f}, {c.direction[1]:.3f}) for {c.distance_m * 1e3:.1f} mm; "
              f"{st.objects_at_goal}/{st.num_objects} objects at goal now; arm motion {result.motion_s:.1f} s "
              f"({', '.join(result.phases)}); {verdict}. No command was sent.", flush=True)
        if meshcat is not None and args.meshcat and sys.stdin.isatty():
            info("showing the push in Meshcat; Ctrl-C to exit")
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
        return (0 if not result.problem else 1), log

    if meshcat is not None:
        from ..robot.execution import AddGoalMarkers

        AddGoalMarkers(meshcat, spec.task, spec.meters_per_unit)
    from .progress import ProgressLine

    wall0 = time.perf_counter()

    def on_push(loop):
        if meshcat is not None:
            _draw_observed(meshcat, spec, loop)
        if args.out is not None:
            write_json_atomic(run_report(spec, RunOutcome(loop.status, loop, None, simulator.get_context().get_time(),
                                                          time.perf_counter() - wall0), header=header), args.out)

    progress = ProgressLine(sys.stderr, enabled=not args.quiet)
    try:
        run = RunOnHardware(diagram, simulator, scenario.hardware,
                            max_sim_s=scenario.closed_loop.max_sim_time_s + 1.0, on_push=on_push, on_progress=progress)
    finally:
        progress.close()
    log = run_report(spec, run.outcome, header=header)
    publisher = diagram.GetSubsystemByName("station").GetSubsystemByName("iiwa_command_publisher")
    log["hardware"] = dict(header["hardware"], stop_reason=run.stop_reason, guard=_guard_json(run.guard),
                           pacing=run.pacing, commands_sent=publisher.published,
                           commands_max_catch_up_s=round(publisher.max_catch_up_s, 4))
    if args.out is not None:
        write_json_atomic(log, args.out)
    if run.stop_reason and not run.outcome.interrupted:
        print(f"rearrange: stopped: {run.stop_reason}; the arm held its position", file=sys.stderr, flush=True)
    if run.outcome.interrupted:
        return 130, log
    if run.stop_reason:
        return 1, log
    return (0 if log["solved"] else 1), log


__all__ = ["configure_hardware", "execute_hardware", "parse_video"]
