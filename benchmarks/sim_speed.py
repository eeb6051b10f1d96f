"""Simulation speed of the Drake station: wall seconds per simulated second.

For 8, 32 and 100 blocks with the arm, at the default settings (``lagged``, hydroelastic with
fallback, table contact a rigid half space; time step 4 ms without the collision trim since
the change recorded in ``sim_speed.md``, 2 ms with a 0.1 mm trim in the results before it,
which ``--setting '{"time_step": 0.002, "trim": 0.0001}'`` reproduces): the arm either holds its home
posture, or moves (a joint-space sinusoid in free space above the blocks: joint 1 +-0.4 rad,
joint 2 +-0.1 rad, period 2 s), or pushes. Holding and moving drive the station alone. Pushing
is the rearrangement diagram (``rearrange_drake.robot.diagram.MakeRearrangementDiagram`` with
``plan=``: a PlanPlayer sends the two pushes ``PUSHES`` into the cluster to the PushController,
the ground-truth estimator closes the loop); the player sends the first push at t = 0 (its
motion is planned then, before the timed window, the second push's inside it; the arm is still
in free space at the end of the warm-up), waits ``closed_loop.settle_s`` after each
push, and the timed window ends when the controller reports the last push done, so the
simulated time is whatever the two pushes take, and "drift" is then the largest block motion.
Each configuration runs in a fresh process pinned to one core (``taskset``, when available);
each run builds the station (or diagram), simulates 0.1 s of warm-up, then times ``--sim-s``
simulated seconds (pushing: the pushes); the figure is the median over ``--repeats`` runs. CPU
time of the process is recorded beside the wall time (the machine may be shared).

Scenes (block-id order, real 25.4 mm cubes):
- 8 blocks: sorting-32's workspace and cluster with 2 blocks per colour (packed, 1 mm gaps);
- 32 blocks: the ``sorting-32`` scenario (one packed mixed cluster);
- 100 blocks: ``sorting-100`` (paper units at 6.35 mm per unit: a 0.79 m square, random placement).

``--profile [--setting JSON ...]`` prints where the time goes in the middle of a push into the
cluster (cProfile of ``AdvanceTo``; contact-surface CPU time), for the default and each setting.
``--sweep --setting JSON`` (repeatable) tries only the settings given, e.g.
``--sizes 32 --arms pushing --sweep --sweep-arms pushing --setting '{"trim": 0.0}'``.
``--sweep`` adds, for 32 blocks with the arm holding and pushing (``--sweep-repeats`` runs
each, default 1), other settings (``SWEEP``): time step 1 and 4 ms, the ``sap`` and ``similar``
approximations, the table as a rigid hydroelastic box instead of a half space, blocks without
the 0.1 mm anti-rattle height trim, blocks as Convex meshes, and 4 ms without the trim.

Usage::

    nice -n 15 python benchmarks/sim_speed.py --repeats 3 --sim-s 2 --sweep \\
        --json benchmarks/results/sim_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

SIZES = (8, 32, 100)
SETTING_FIELDS = {"time_step": "plant_config.time_step",
                  "approximation": "plant_config.discrete_contact_approximation",
                  "table": "table.contact_shape", "block_shape": "block.collision_shape",
                  "trim": "block.collision_height_trim_m"}
"""The keys of a ``--setting`` object and the scenario field each one sets."""


def apply_setting(scenario, setting: dict) -> None:
    """Set the scenario fields that ``setting`` names (see :data:`SETTING_FIELDS`); numbers as floats."""
    for key, value in setting.items():
        if key not in SETTING_FIELDS:
            raise SystemExit(f"--setting key {key!r} unknown (keys: {', '.join(SETTING_FIELDS)})")
        *head, last = SETTING_FIELDS[key].split(".")
        obj = scenario
        for name in head:
            obj = getattr(obj, name)
        setattr(obj, last, float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else value)


SWEEP = ({"time_step": 0.001}, {"time_step": 0.004}, {"approximation": "sap"}, {"approximation": "similar"},
         {"table": "box"}, {"trim": 0.0}, {"block_shape": "convex"}, {"time_step": 0.004, "trim": 0.0})
"""Settings tried for 32 blocks with ``--sweep`` (each against the defaults)."""


def _problem_for(n: int) -> str:
    """A problem name or file for ``n`` blocks (see the module docstring)."""
    if n == 32:
        return "sorting-32"
    if n == 100:
        return "sorting-100"
    if n == 8:
        from rearrange_drake.core.problem_file import resolve_problem_path

        text = resolve_problem_path("sorting-32").read_text()
        text = text.replace("count: 8", "count: 2").replace("name: sorting-32", "name: sorting-8")
        path = os.path.join(tempfile.gettempdir(), "rearrange_sim_speed_sorting-8.yaml")
        with open(path, "w") as f:
            f.write(text)
        return path
    raise ValueError(f"no benchmark scene for {n} blocks (have {SIZES})")


def run_one(n: int, arm: str, sim_s: float, setting: dict) -> dict:
    """Build the station, simulate, and return timings (runs in the current process)."""
    import numpy as np
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station import MakeRearrangementStation

    scenario = LoadScenario(filename="sorting-32")  # default settings; the problem is replaced below
    scenario.problem = _problem_for(n)
    scenario.meters_per_unit = None
    apply_setting(scenario, setting)
    if arm == "pushing":
        return _run_pushing(n, scenario, setting)
    t_build = time.perf_counter()
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeRearrangementStation(scenario))
    build_s = time.perf_counter() - t_build
    context0 = station.CreateDefaultContext()
    q_home = station.GetOutputPort("iiwa.position_measured").Eval(context0).copy()

    class Sinusoid(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort("q", BasicVector(7), self._calc)

        def _calc(self, context, out):
            t = context.get_time()
            q = q_home.copy()
            if arm == "moving":
                q[0] += 0.4 * np.sin(np.pi * t)
                q[1] += 0.1 * np.sin(np.pi * t)
            out.SetFromVector(q)

    source = builder.AddSystem(Sinusoid())
    builder.Connect(source.get_output_port(), station.GetInputPort("iiwa.position"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station.GetInputPort("iiwa.feedforward_torque").FixValue(station.GetMyContextFromRoot(context), np.zeros(7))
    simulator.Initialize()
    simulator.AdvanceTo(0.1)
    station_context = station.GetMyContextFromRoot(context)
    poses0 = station.GetOutputPort("block_poses").Eval(station_context).copy()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(0.1 + sim_s)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    poses1 = station.GetOutputPort("block_poses").Eval(station_context)
    drift = np.abs((poses1 - poses0).reshape(-1, 3))
    return {"blocks": n, "arm": arm, "setting": setting, "sim_s": sim_s, "wall_s": wall, "cpu_s": cpu,
            "wall_per_sim_s": wall / sim_s, "cpu_per_sim_s": cpu / sim_s, "build_s": build_s,
            "max_block_drift_mm": float(drift[:, :2].max() * 1e3), "steps": int(round(sim_s / scenario.plant_config.time_step))}


PUSHES = (((-0.12, 0.0), (1.0, 0.0), 0.12), ((0.0, -0.12), (0.0, 1.0), 0.1))
"""Pushes for the ``pushing`` mode (start x, y m; direction; distance m): into the cluster from -x, then from -y.
The diagram's PlanPlayer gets them in problem units: start (x / mpu, y / mpu, atan2(dy, dx)),
distance / mpu."""


def _run_pushing(n: int, scenario, setting: dict) -> dict:
    """The rearrangement diagram replaying ``PUSHES`` (a PlanPlayer into the PushController)."""
    import math

    import numpy as np
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    t_build = time.perf_counter()
    spec = ResolveStationSpec(scenario)
    mpu = spec.meters_per_unit
    plan = {"pushes": [{"start": [x / mpu, y / mpu, math.atan2(dy, dx)], "direction": [dx, dy],
                        "distance": distance / mpu, "greedy": False}
                       for (x, y), (dx, dy), distance in PUSHES]}
    diagram = MakeRearrangementDiagram(scenario, spec=spec, plan=plan)
    build_s = time.perf_counter() - t_build
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    poses_port, status_port = diagram.GetOutputPort("block_poses"), diagram.GetOutputPort("push_status")
    simulator.Initialize()
    simulator.AdvanceTo(0.1)
    poses0 = np.asarray(poses_port.Eval(context)).reshape(-1, 3).copy()
    t0, wall0, cpu0 = context.get_time(), time.perf_counter(), time.process_time()
    last = len(PUSHES) - 1
    while context.get_time() - t0 < 20.0 * len(PUSHES):
        st = status_port.Eval(context)
        if st.last_push_id == last and st.mode in ("done", "aborted"):
            break
        simulator.AdvanceTo(context.get_time() + 0.05)
    wall, cpu, sim_s = time.perf_counter() - wall0, time.process_time() - cpu0, context.get_time() - t0
    moved = np.linalg.norm((np.asarray(poses_port.Eval(context)).reshape(-1, 3) - poses0)[:, :2], axis=1)
    # untimed: let the player close the last push's record (settle), for each push's outcome
    planner = diagram.GetSubsystemByName("planner")
    pctx = planner.GetMyContextFromRoot(context)
    t_end = context.get_time() + 1.0
    while not planner.get_loop_state(pctx).status.finished and context.get_time() < t_end:
        simulator.AdvanceTo(context.get_time() + 0.05)
    records = planner.get_loop_state(pctx).records
    statuses = [("aborted:" + r.fault if r.fault else "done") if r.finished else "unfinished" for r in records]
    statuses += ["not sent"] * (len(PUSHES) - len(records))
    return {"blocks": n, "arm": "pushing", "setting": setting, "sim_s": sim_s, "wall_s": wall, "cpu_s": cpu,
            "wall_per_sim_s": wall / sim_s, "cpu_per_sim_s": cpu / sim_s, "build_s": build_s,
            "max_block_drift_mm": float(moved.max() * 1e3), "blocks_moved_over_1mm": int((moved > 1e-3).sum()),
            "push_status": statuses, "steps": int(round(sim_s / scenario.plant_config.time_step))}


def profile_push(setting: dict, window_s: float = 0.4) -> dict:
    """Where the time goes mid-push (32 blocks): cProfile of ``AdvanceTo`` over ``window_s``
    simulated seconds starting 0.45 s into the first push of ``PUSHES`` (the fence deep in the
    cluster), and the CPU time of one ``ComputeContactSurfacesWithFallback`` on that context."""
    import cProfile
    import math
    import pstats

    from pydrake.geometry import HydroelasticContactRepresentation
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    sc = LoadScenario(filename="sorting-32")
    apply_setting(sc, setting)
    spec = ResolveStationSpec(sc)
    mpu = spec.meters_per_unit
    (x, y), (dx, dy), d = PUSHES[0]
    plan = {"pushes": [{"start": [x / mpu, y / mpu, math.atan2(dy, dx)], "direction": [dx, dy], "distance": d / mpu,
                        "greedy": False}]}
    diagram = MakeRearrangementDiagram(sc, spec=spec, plan=plan)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    sim.Initialize()
    sim.AdvanceTo(0.1)
    ctrl = diagram.GetSubsystemByName("push_controller")
    t0, _ = ctrl.GetMyContextFromRoot(ctx).get_abstract_state(0).get_value().traj.phase_interval("push")
    sim.AdvanceTo(t0 + 0.45)
    plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
    qo = plant.get_geometry_query_input_port().Eval(plant.GetMyContextFromRoot(ctx))
    c = time.process_time()
    for _ in range(20):
        surfaces, _pairs = qo.ComputeContactSurfacesWithFallback(HydroelasticContactRepresentation.kPolygon)
    geometry_ms = (time.process_time() - c) / 20 * 1e3
    prof = cProfile.Profile()
    c = time.process_time()
    prof.enable()
    sim.AdvanceTo(ctx.get_time() + window_s)
    prof.disable()
    cpu = time.process_time() - c
    stats = pstats.Stats(prof).stats
    python_s = sum(v[2] for k, v in stats.items() if not k[2].startswith("<built-in method pydrake"))
    steps = window_s / sc.plant_config.time_step
    return {"setting": setting, "contact_surfaces": len(surfaces), "polygons": sum(f.num_faces() for f in surfaces),
            "step_cpu_ms": cpu / steps * 1e3, "geometry_cpu_ms": geometry_ms, "cpu_per_sim_s": cpu / window_s,
            "python_share": python_s / cpu}


def _spawn(n: int, arm: str, sim_s: float, setting: dict, core: int | None) -> dict:
    cmd = [sys.executable, __file__, "--one", json.dumps({"n": n, "arm": arm, "sim_s": sim_s, "setting": setting})]
    if core is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", str(core)] + cmd
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"benchmark run failed: {run.stderr[-2000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def _machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()}
    try:
        from importlib.metadata import version

        info["drake"] = version("drake")
    except Exception:  # pragma: no cover
        pass
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in lscpu.splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("Model name", "CPU(s)", "Thread(s) per core", "CPU MHz", "CPU max MHz"):
                info[key.strip()] = value.strip()
    except OSError:  # pragma: no cover
        pass
    return info


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sim-s", type=float, default=2.0)
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    parser.add_argument("--arms", nargs="*", default=["holding", "moving", "pushing"],
                        choices=["holding", "moving", "pushing"])
    parser.add_argument("--sweep", action="store_true", help="also try other settings for 32 blocks")
    parser.add_argument("--sweep-repeats", type=int, default=1)
    parser.add_argument("--sweep-arms", nargs="*", default=["holding", "pushing"])
    parser.add_argument("--setting", action="append", default=None, metavar="JSON",
                        help='with --sweep: try only these settings, e.g. \'{"trim": 0.0}\' (repeatable)')
    parser.add_argument("--core", type=int, default=1, help="pin each run to this core (taskset); -1: no pinning")
    parser.add_argument("--json", default=None, help="write all runs and medians here")
    parser.add_argument("--profile", action="store_true",
                        help="profile mid-push for the default and each --setting (see profile_push), then exit")
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        spec = json.loads(args.one)
        print(json.dumps(run_one(spec["n"], spec["arm"], spec["sim_s"], spec["setting"])))
        return 0
    if args.profile:
        for setting in [{}] + [json.loads(t) for t in (args.setting or [])]:
            print(json.dumps(profile_push(setting)), flush=True)
        return 0
    core = None if args.core < 0 else args.core
    configs = [(n, arm, {}, args.repeats) for n in args.sizes for arm in args.arms]
    if args.sweep:
        for arm in args.sweep_arms:
            for setting in ([json.loads(t) for t in args.setting] if args.setting else SWEEP):
                configs.append((32, arm, setting, args.sweep_repeats))
    results = []
    print(f"{'blocks':>6} {'arm':>8} {'setting':>28} {'wall/sim':>9} {'cpu/sim':>8} {'drift mm':>9} runs")
    for n, arm, setting, repeats in configs:
        runs = [_spawn(n, arm, args.sim_s, setting, core) for _ in range(repeats)]
        wall = statistics.median(r["wall_per_sim_s"] for r in runs)
        cpu = statistics.median(r["cpu_per_sim_s"] for r in runs)
        drift = max(r["max_block_drift_mm"] for r in runs)
        label = ", ".join(f"{k}={v}" for k, v in setting.items()) or "default"
        print(f"{n:>6} {arm:>8} {label:>28} {wall:>9.2f} {cpu:>8.2f} {drift:>9.4f} {repeats:>4}", flush=True)
        results.append({"blocks": n, "arm": arm, "setting": setting, "repeats": repeats, "median_wall_per_sim_s": wall,
                        "median_cpu_per_sim_s": cpu, "max_block_drift_mm": drift, "runs": runs})
    if args.json:
        out = {"command": " ".join([os.path.basename(sys.executable), "benchmarks/sim_speed.py"] + (argv or sys.argv[1:])),
               "machine": _machine(), "load_average_after": os.getloadavg(), "repeats": args.repeats,
               "sim_s": args.sim_s, "results": results}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
