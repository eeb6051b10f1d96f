"""Does a coarser plant time step (faster: see benchmarks/sim_speed.md) change what pushes do?

    python benchmarks/time_step_check.py [--pushes 6] [--out benchmarks/results/time_step_check.json]

Builds the ``sorting-32`` scenario (32 blocks in one packed cluster) as the rearrangement
diagram (``rearrange_drake.robot.diagram.MakeRearrangementDiagram`` with ``plan=``: a
PlanPlayer replays the pushes open loop through the PushController, ground-truth estimator)
once per plant setting, executes the same pushes into the cluster (sampled by the planner's
PushSampler from the initial state, seeded), and reports per setting the CPU seconds per
simulated second (from 0.1 s until the player has observed the last push, settle included)
and the final block poses' difference from the reference setting (2 ms, 0.1 mm
collision-height trim: the scenario default when this check was made; the default is now
4 ms without the trim, the third setting). Then 2 s more with the arm holding (the player done, no command): the
largest resting-block drift.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REFERENCE = "2 ms, trim 0.1 mm (the default until the 4 ms change)"
SETTINGS = {REFERENCE: {"time_step": 0.002, "trim": 1e-4},
            "4 ms, trim 0.1 mm": {"time_step": 0.004},
            "4 ms, no trim": {"time_step": 0.004, "trim": 0.0}}


def run(setting: dict, pushes: list) -> dict:
    """The rearrangement diagram with ``setting`` replaying ``pushes`` (SI: start xy, direction,
    distance), then 2 s holding."""
    import math

    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.execution import SimulateRearrangement
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    scenario = LoadScenario(filename="sorting-32")
    if "time_step" in setting:
        scenario.plant_config.time_step = setting["time_step"]
    if "trim" in setting:
        scenario.block.collision_height_trim_m = setting["trim"]
    spec = ResolveStationSpec(scenario)
    mpu = spec.meters_per_unit
    plan = {"pushes": [{"start": [x / mpu, y / mpu, math.atan2(dy, dx)], "direction": [dx, dy],
                        "distance": distance / mpu, "greedy": False} for (x, y), (dx, dy), distance in pushes]}
    diagram = MakeRearrangementDiagram(scenario, spec=spec, plan=plan)
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    port = diagram.GetOutputPort("block_poses")

    def poses():
        return np.asarray(port.Eval(context), dtype=np.float64).reshape(-1, 3).copy()

    x0 = poses()
    mark = {}

    def on_progress(status, t, wall):
        # after 0.1 s (the arm still on its way to the first push): the initial settle, and
        # the start of the timed part
        if "t" not in mark and t >= 0.1 - 1e-9:
            mark.update(t=t, cpu=time.process_time(), rest=float(np.abs(poses() - x0)[:, :2].max()))

    outcome = SimulateRearrangement(diagram, simulator, max_sim_s=60.0 * len(pushes), on_progress=on_progress)
    cpu_per_sim = (time.process_time() - mark["cpu"]) / (context.get_time() - mark["t"])
    modes = [("done" if not r.fault else f"aborted:{r.fault}") if r.finished else "unfinished"
             for r in outcome.loop.records]
    after = poses()
    simulator.AdvanceTo(context.get_time() + 2.0)
    drift = np.abs(poses() - after)[:, :2].max()
    return {"cpu_s_per_sim_s": cpu_per_sim, "final": after.tolist(), "modes": modes,
            "resting_drift_mm": 1e3 * float(drift), "initial_settle_mm": 1e3 * mark["rest"],
            "sim_s": context.get_time() - 2.0 - mark["t"], "end": outcome.status.reason}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pushes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "time_step_check.json"))
    args = ap.parse_args()
    from rearrange_drake.core.planning.actions import PushSampler
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    spec = ResolveStationSpec(LoadScenario(filename="sorting-32"))
    task, mpu = spec.task, spec.meters_per_unit
    sampler = PushSampler(task.problem)
    rng = np.random.default_rng(args.seed)
    at = np.zeros(task.problem.num_blocks, dtype=bool)
    pushes = []
    while len(pushes) < args.pushes:
        p = sampler.sample(task.initial_state, at, task.initial_state, rng, greedy=False, greedy_distance=0,
                           random_distance=40.0)
        if p is not None:
            pushes.append(((p.start[0] * mpu, p.start[1] * mpu), tuple(map(float, p.direction)), 0.04))
    results = {}
    for name, setting in SETTINGS.items():
        results[name] = run(setting, pushes)
        print(f"{name}: {results[name]['cpu_s_per_sim_s']:.2f} CPU s per sim s, pushes {results[name]['modes']}",
              flush=True)
    ref = np.array(results[REFERENCE]["final"])
    print("\n| setting | CPU s / sim s | block position vs default: mean / max (mm) | yaw vs default max (deg) "
          "| resting drift over 2 s (mm) |")
    print("|---|---|---|---|---|")
    for name, r in results.items():
        f = np.array(r["final"])
        d = 1e3 * np.hypot(*(f[:, :2] - ref[:, :2]).T)
        dyaw = np.degrees(np.abs((f[:, 2] - ref[:, 2] + np.pi / 4) % (np.pi / 2) - np.pi / 4))
        r["vs_default_mm"] = {"mean": float(d.mean()), "max": float(d.max())}
        r["vs_default_yaw_deg_max"] = float(dyaw.max())
        print(f"| {name} | {r['cpu_s_per_sim_s']:.2f} | {d.mean():.2f} / {d.max():.2f} | {dyaw.max():.2f} | "
              f"{r['resting_drift_mm']:.4f} |")
    Path(args.out).write_text(json.dumps({"command": "python benchmarks/time_step_check.py " + " ".join(sys.argv[1:]),
                                          "pushes": pushes, "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
