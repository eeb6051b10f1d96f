"""Does a cheaper plant setting change what one push does? Push by push, from identical states.

Issue 11 asks that a coarser plant setting be validated on 50 or more arm pushes into a packed
cluster: mean final block pose difference under 1 mm and no push changing outcome (done /
aborted). Replaying a whole plan open loop under each setting (``push_cycle.py --compare``)
compounds the differences: one push that lands beside a block instead of on it changes every
push after it. This script separates the plant's own difference from that cascade.

1. Reference: the first ``--pushes`` pushes of a Sorting-32 plan, open loop in the station
   at the default settings; the true pose of every block (position and quaternion) is kept
   at each push boundary.
2. For each push k: from the state before it (the blocks exactly there, at rest; the arm at
   home), push k alone, once at the default settings and once with each ``--setting``.
3. Reported per setting: for each push, the mean and max difference of the final block
   positions (mm) and yaws (deg) against the default's result from the same state, and
   whether the outcome (done / aborted: fault) differs; CPU seconds per simulated second.

"The default settings" are the scenario file's. The committed result
(``results/plant_per_push.json``) ran when they were 2 ms with a 0.1 mm collision trim; since
then the default is 4 ms without the trim, so the same comparison now is ``--scenario
sorting-32-2ms`` (that older plant) with the 4 ms setting below.

Usage (from the repository root; the plan is made with ``rearrange plan sorting-32 --seed 0``
if not given)::

    python benchmarks/plant_per_push.py --scenario sorting-32-2ms --pushes 50 \\
        --setting '{"plant_config.time_step": 0.004, "block.collision_height_trim_m": 0.0}' \\
        --json benchmarks/results/plant_per_push.json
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
from pathlib import Path

import numpy as np


def _plan(path: str | None) -> tuple[dict, str]:
    from rearrange_drake.core.plan_io import read_plan

    if path is None:
        path = os.path.join(tempfile.gettempdir(), "plant_per_push_sorting-32.json")
        if not os.path.exists(path):
            subprocess.run([sys.executable, "-m", "rearrange_drake", "plan", "sorting-32", "--seed", "0", "--quiet",
                            "--out", path], check=True)
    return read_plan(path), path


def _scenario(name: str, setting: dict):
    from push_cycle import _set  # this folder's script: a dotted scenario field set from YAML text

    from rearrange_drake.robot.scenario import LoadScenario

    scenario = LoadScenario(filename=name)
    for dotted, value in setting.items():
        _set(scenario, dotted, json.dumps(value))  # JSON is YAML
    return scenario


def _run(scenario, spec, plan: dict, *, max_sim_s: float, on_push=None):
    """Run ``plan`` open loop on ``spec``; returns (records, final transforms, sim s, CPU s)."""
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.execution import SimulateRearrangement, block_transforms

    diagram = MakeRearrangementDiagram(scenario, spec=spec, plan=plan)
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(0.0)
    cpu0 = time.process_time()
    hook = None if on_push is None else (lambda loop: on_push(loop, block_transforms(diagram, simulator.get_context())))
    outcome = SimulateRearrangement(diagram, simulator, max_sim_s=max_sim_s, on_push=hook)
    cpu = time.process_time() - cpu0
    final = block_transforms(diagram, simulator.get_context())
    return outcome.loop.records, final, outcome.sim_time_s, cpu


def _outcome(records) -> str:
    if not records or not records[0].finished:
        return "unfinished"
    return "aborted:" + records[0].fault if records[0].fault else "done"


def _diff(a: np.ndarray, b: np.ndarray, period: float) -> dict:
    from rearrange_drake.robot.resume import planar_poses_m

    pos = np.linalg.norm(a[:, :2] - b[:, :2], axis=1) * 1e3
    d = (planar_poses_m(a)[:, 2] - planar_poses_m(b)[:, 2] + period / 2) % period - period / 2
    yaw = np.degrees(np.abs(d))
    return {"mean_mm": float(pos.mean()), "max_mm": float(pos.max()), "max_yaw_deg": float(yaw.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plan", default=None, help="plan file (default: rearrange plan sorting-32 --seed 0)")
    ap.add_argument("--scenario", default="sorting-32")
    ap.add_argument("--pushes", type=int, default=50)
    ap.add_argument("--setting", action="append", default=[], help="JSON object: dotted scenario field -> value")
    ap.add_argument("--max-sim-s-per-push", type=float, default=20.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    settings = [json.loads(s) for s in args.setting]

    from rearrange_drake.core.plan_io import task_from_plan
    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.resume import SpecWithBlockPoses
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    plan, plan_path = _plan(args.plan)
    base = _scenario(args.scenario, {})
    problem = load_problem(base.problem)
    task = task_from_plan(plan, problem_file=str(problem.source), source=plan_path)
    pushes = plan["pushes"][:args.pushes]

    # 1. the reference states: the true block poses at every push boundary, default settings
    spec0 = ResolveStationSpec(base, task=task)
    states = {}

    def keep(loop, X):
        done = [r for r in loop.records if r.finished]
        states[done[-1].index + 1] = X.copy()  # the state before the next push

    t0 = time.perf_counter()
    states[0] = None  # push 0 starts from the plan's initial state (spec0's flat poses)
    ref_records, _, ref_sim, ref_cpu = _run(base, spec0, dict(plan, pushes=pushes),
                                            max_sim_s=args.max_sim_s_per_push * len(pushes), on_push=keep)
    print(f"reference: {len(ref_records)} pushes, {ref_sim:.1f} s simulated, {ref_cpu:.0f} CPU s", file=sys.stderr,
          flush=True)

    # 2. every push alone from its reference state, at the default settings and each setting
    rows = []
    per_setting_cpu = [[0.0, 0.0] for _ in range(len(settings) + 1)]
    for k, push in enumerate(pushes):
        if k not in states:
            break
        one = dict(plan, pushes=[push])
        results = []
        for j, setting in enumerate([{}] + settings):
            scenario = _scenario(args.scenario, setting)
            spec = ResolveStationSpec(scenario, task=task)
            if states[k] is not None:
                spec = SpecWithBlockPoses(spec, states[k])
            records, final, sim_s, cpu = _run(scenario, spec, one, max_sim_s=args.max_sim_s_per_push)
            per_setting_cpu[j][0] += cpu
            per_setting_cpu[j][1] += sim_s
            results.append((_outcome(records), final))
        row = {"push": k, "default": results[0][0], "settings": []}
        for (outcome, final) in results[1:]:
            row["settings"].append({"outcome": outcome, "changed": outcome != results[0][0],
                                    **_diff(final, results[0][1], period=np.pi / 2)})
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)

    summary = []
    for j, setting in enumerate(settings):
        d = [r["settings"][j] for r in rows]
        means = [x["mean_mm"] for x in d]
        summary.append({"setting": setting, "pushes": len(d), "outcomes_changed": sum(x["changed"] for x in d),
                        "mean_of_mean_mm": float(np.mean(means)), "median_of_mean_mm": float(np.median(means)),
                        "max_of_max_mm": float(max(x["max_mm"] for x in d)),
                        "max_yaw_deg": float(max(x["max_yaw_deg"] for x in d)),
                        "cpu_per_sim_s": per_setting_cpu[j + 1][0] / max(per_setting_cpu[j + 1][1], 1e-9)})
    out = {"command": " ".join(["python", "benchmarks/plant_per_push.py"] + (argv if argv is not None else sys.argv[1:])),
           "plan": Path(plan_path).name, "scenario": args.scenario, "pushes": len(rows),
           "machine": {"cpu": platform.processor() or platform.machine(), "nproc": os.cpu_count(),
                       "python": platform.python_version()},
           "default_cpu_per_sim_s": per_setting_cpu[0][0] / max(per_setting_cpu[0][1], 1e-9),
           "reference_outcomes": [("aborted:" + r.fault if r.fault else "done") if r.finished else "unfinished"
                                  for r in ref_records],
           "wall_s": time.perf_counter() - t0, "summary": summary, "rows": rows}
    text = json.dumps(out, indent=1)
    if args.json:
        from rearrange_drake.core.files import write_text_atomic

        write_text_atomic(text + "\n", args.json)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
