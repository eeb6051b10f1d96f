"""``rearrange hardware-sim SCENARIO --lcm-url URL``: the simulated station as a stand-in robot on
LCM (IIWA_COMMAND in; IIWA_STATUS and the camera images out), in real time, for a
hardware-in-the-loop rehearsal of ``rearrange run SCENARIO --hardware``.
Runs until interrupted (Ctrl-C or SIGTERM: exit 0 after writing ``--out``) or ``--duration``."""

from __future__ import annotations

import math
import signal
import sys
import time

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


def register(subparsers) -> None:
    from .options import int_at_least, output_path, positive_seconds

    p = subparsers.add_parser(
        "hardware-sim", help="run the simulated station as a stand-in robot on LCM",
        description="Simulate the station in real time as a robot would appear on LCM: subscribe "
                    "lcmt_iiwa_command on IIWA_COMMAND, publish lcmt_iiwa_status on IIWA_STATUS (200 Hz) and "
                    "each camera's images (lcmt_image_array, zlib) on DRAKE_RGBD_CAMERA_IMAGES_<name>, so that "
                    "`rearrange run SCENARIO --hardware` closes the loop against it. SCENARIO as for `rearrange "
                    "run`. Runs until Ctrl-C or SIGTERM (exit 0) or --duration.")
    p.add_argument("target", metavar="SCENARIO", help="scenario name/file or problem name/file")
    p.add_argument("--lcm-url", default=DEFAULT_URL, metavar="URL",
                   help=f"LCM URL to talk on (default {DEFAULT_URL}; use the same for `run --hardware`)")
    p.add_argument("--seed", type=int_at_least(0), default=None, metavar="N",
                   help="seed of the initial block placement (default: the scenario's seed)")
    p.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                   help="stop after S simulated seconds (default: run until interrupted)")
    p.add_argument("--drop-status", action="append", default=[], metavar="START:DURATION",
                   help="inject a fault: send no IIWA_STATUS from START (seconds after the first IIWA_COMMAND) for "
                        "DURATION seconds (repeatable)")
    p.add_argument("--drop-images", action="append", default=[], metavar="START:DURATION",
                   help="inject a fault: send no camera images from START for DURATION seconds (repeatable)")
    p.add_argument("--delay-images", action="append", default=[], metavar="START:DURATION:DELAY",
                   help="inject a fault: images taken from START for DURATION seconds are sent DELAY seconds late")
    p.add_argument("--out", type=output_path, metavar="FINAL.json",
                   help="on exit, write the true final block poses and how many blocks are at their goals")
    p.add_argument("--quiet", "-q", action="store_true", help="no status lines")
    p.set_defaults(func=cmd_hardware_sim)


def _faults(args):
    from ..core.errors import InputError
    from ..robot.hardware.hardware_sim import parse_fault

    out = []
    for option, kind, target in (("--drop-status", "drop", "status"), ("--drop-images", "drop", "images"),
                                 ("--delay-images", "delay", "images")):
        for text in getattr(args, option[2:].replace("-", "_")):
            try:
                out.append(parse_fault(kind, target, text))
            except ValueError as exc:
                raise InputError("", option, str(exc)) from None
    return out


NOT_UPRIGHT_ROLL_DEG = 10.0  # a block whose own z axis is further than this from world z


def cmd_hardware_sim(args) -> int:
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    from ..core.errors import InputError
    from ..core.files import write_json_atomic
    from ..robot.execution import add_heights_tilts, block_goal_errors, block_heights_tilts
    from ..robot.hardware.hardware_sim import MakeHardwareSimulator
    from ..robot.station_spec import ResolveStationSpec
    from .targets import load_target

    faults = _faults(args)
    if args.out is not None:
        from .options import check_writable

        check_writable(args.out, "--out")
    scenario = load_target(args.target)
    if args.seed is not None:
        scenario.seed = int(args.seed)
    scenario.estimator = "ground_truth"  # the robot's side estimates nothing; the images go out
    spec = ResolveStationSpec(scenario)
    try:
        lcm = DrakeLcm(args.lcm_url)
    except Exception as exc:  # noqa: BLE001 - Drake raises RuntimeError for a bad URL
        raise InputError("", "--lcm-url", " ".join(str(exc).split())) from None
    diagram = MakeHardwareSimulator(scenario, lcm=lcm, spec=spec, faults=faults)
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()

    def on_term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    info = (lambda m: None) if args.quiet else (lambda m: print(f"hardware-sim: {m}", file=sys.stderr, flush=True))
    wall0 = time.perf_counter()
    try:
        simulator.Initialize()
        info(f"{spec.problem.name} seed {scenario.seed}, {len(spec.blocks)} blocks, on {args.lcm_url}; ready")
        end = math.inf if args.duration is None else float(args.duration)
        next_line = 5.0
        while context.get_time() < end:
            simulator.AdvanceTo(min(end, context.get_time() + 0.1))
            t = context.get_time()
            if t >= next_line:
                next_line += 5.0
                info(f"sim {t:.1f} s, {t / max(time.perf_counter() - wall0, 1e-9):.2f}x real time")
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    t = context.get_time()
    wall = time.perf_counter() - wall0
    poses = diagram.GetOutputPort("block_poses").Eval(context)
    state = spec.to_problem(poses.reshape(-1, 3))
    rows = block_goal_errors(spec.task, state, spec.meters_per_unit)
    not_flat = add_heights_tilts(rows, block_heights_tilts(diagram, context))
    # a cube rolled onto a side or its top lies flat with no tilt, but its bottom tag is not seen
    not_upright = [r["id"] for r in rows if r.get("roll_deg", 0.0) > NOT_UPRIGHT_ROLL_DEG]
    at_goal = sum(1 for r in rows if r["at_goal"])
    status = diagram.GetSubsystemByName("iiwa_status_publisher").link
    info(f"stopped at sim {t:.1f} s after {wall:.1f} s ({t / max(wall, 1e-9):.2f}x real time); "
         f"{at_goal}/{len(rows)} blocks at goal, {len(not_upright)} not upright; IIWA_STATUS sent {status.sent}, dropped {status.dropped}")
    if args.out is not None:
        write_json_atomic({"format": "rearrange-hardware-sim", "version": 1, "problem": spec.problem.name,
                           "seed": scenario.seed, "sim_time_s": round(t, 3), "wall_time_s": round(wall, 3),
                           "objects_at_goal": at_goal, "blocks": rows, "blocks_not_flat": not_flat,
                           "blocks_not_upright": not_upright,
                           "status_sent": status.sent, "status_dropped": status.dropped}, args.out)
    return 0


__all__ = ["cmd_hardware_sim", "register"]
