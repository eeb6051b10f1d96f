"""Per-push check of a cheaper Drake plant: each push from the same start under each setting.

For push k of the plan's first ``--pushes`` pushes (default: ``rearrange plan sorting-32``, seed
0, made as ``benchmarks/push_cycle.py`` makes it), every plant setting starts from the SAME
state: the blocks at the reference pose k at rest (velocities zero), the arm at its home
posture, the controller and the plan player fresh (time 0); only push k is sent
(``MakeRearrangementDiagram(..., plan=...)``, ground-truth estimator, scenario ``sorting-32``);
the run ends when the player has observed the push's outcome (``closed_loop.settle_s`` after
the push ended). The reference poses are the default plant's chain: start 0 is the plan's
initial cluster, start k+1 the default setting's result of push k (the plan replayed open loop
under the default plant, the arm starting each push from home). Reported per setting and push:
the block x-y position difference (mm) and yaw difference (deg, modulo 90) against the default
setting's result from the same start (mean and max over blocks), the outcome (done /
aborted: fault) and whether it differs; over pushes: mean of the per-push means, max of the
per-push maxima, outcome changes, CPU s per simulated s. ``--repeat`` pushes are run a second
time under the default setting, after later pushes used the same diagram: the determinism
check (it bounds what any comparison can show).

One diagram per setting is reused: between pushes its context is reset to the default context
and the blocks' free-body positions are set (a setting whose collision boxes are taller or
shorter keeps each block's height above its own resting height). Settings are JSON objects
with the keys of ``benchmarks/sim_speed.py --setting`` (``time_step``, ``approximation``,
``table``, ``block_shape``, ``trim``). Results are rewritten atomically after every push; a
rerun with the same ``--json``, plan and settings continues where it stopped.

The default is the scenario's plant (``--scenario``). The committed results ran when the
default was 2 ms with a 0.1 mm trim; that plant is now the scenario ``sorting-32-2ms``.

Usage (from the repository root)::

    nice -n 5 python benchmarks/plant_check.py --scenario sorting-32-2ms --pushes 50 \\
        --setting '{"time_step": 0.004, "trim": 0.0}' --json benchmarks/results/plant_check.json
    python benchmarks/plant_check.py --report benchmarks/results/plant_check.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from types import SimpleNamespace

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import push_cycle  # noqa: E402  (the plan and the scenario overrides)
import sim_speed  # noqa: E402  (the machine description, the plant settings)
from rearrange_drake.core.files import write_json_atomic  # noqa: E402

DEFAULT = "default"


def _name(setting: dict) -> str:
    return DEFAULT if not setting else json.dumps(setting, sort_keys=True)


class Station:
    """One plant setting's diagram, simulator and default context, reused push after push."""

    def __init__(self, setting: dict, plan_path: str, scenario: str, n: int):
        from pydrake.systems.analysis import Simulator

        from rearrange_drake.robot.diagram import MakeRearrangementDiagram
        from rearrange_drake.robot.station_spec import ResolveStationSpec
        from rearrange_drake.robot.systems.plan_player import steps_from_plan

        plan, _, sc, task = push_cycle._setup(SimpleNamespace(plan=plan_path, scenario=scenario, set=[]))
        sim_speed.apply_setting(sc, setting)
        plan = dict(plan, pushes=plan["pushes"][:n])
        self.steps = steps_from_plan(plan)
        self.n = len(self.steps)
        self.spec = ResolveStationSpec(sc, task=task)
        self.diagram = MakeRearrangementDiagram(sc, spec=self.spec, plan=plan)
        self.simulator = Simulator(self.diagram)
        self.simulator.set_target_realtime_rate(0.0)
        self.context = self.simulator.get_mutable_context()
        self.default_context = self.diagram.CreateDefaultContext()
        self.player = self.diagram.GetSubsystemByName("planner")
        self.plant = self.diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
        self.models = [self.plant.GetModelInstanceByName(f"block_{b.block_id}") for b in self.spec.blocks]
        self.rest_z = [b.collision_size_m[2] / 2 for b in self.spec.blocks]

    def block_q(self, context=None):
        """(n, 7) free-body positions of the blocks (qw, qx, qy, qz, x, y, z)."""
        pc = self.plant.GetMyContextFromRoot(context or self.context)
        return [list(map(float, self.plant.GetPositions(pc, m))) for m in self.models]

    def push(self, k: int, q, rest_z) -> dict:
        """Push k from the blocks at ``q`` (resting heights ``rest_z``), arm home, time 0."""
        import numpy as np

        from rearrange_drake.robot.execution import SimulateRearrangement

        self.context.SetTimeStateAndParametersFrom(self.default_context)
        pc = self.plant.GetMyMutableContextFromRoot(self.context)
        for m, qb, z0, z1 in zip(self.models, q, rest_z, self.rest_z):
            qb = np.asarray(qb, float).copy()
            qb[6] += z1 - z0
            self.plant.SetPositions(pc, m, qb)
            self.plant.SetVelocities(pc, m, np.zeros(6))
        self.player.steps = [self.steps[k]]
        cpu0 = time.process_time()
        out = SimulateRearrangement(self.diagram, self.simulator, max_sim_s=120.0)
        cpu = time.process_time() - cpu0
        r = out.loop.records[0] if out.loop.records else None
        outcome = "unsent" if r is None else ("aborted:" + r.fault if r.fault else "done") if r.finished else "unfinished"
        return {"outcome": outcome, "retries": r.retries if r else 0, "sim_s": out.sim_time_s, "cpu_s": cpu,
                "wall_s": out.wall_time_s, "poses": out.final_poses_m.tolist(),
                "max_tilt_deg": float(out.final_heights_tilts[:, 1].max()), "q": self.block_q()}


def diff(a: dict, b: dict) -> dict:
    """Block x-y position (mm) and yaw (deg, modulo 90) difference of run b against run a."""
    import numpy as np

    pa, pb = np.asarray(a["poses"]), np.asarray(b["poses"])
    d = 1e3 * np.hypot(*(pa[:, :2] - pb[:, :2]).T)
    dyaw = np.degrees(np.abs((pa[:, 2] - pb[:, 2] + math.pi / 4) % (math.pi / 2) - math.pi / 4))
    return {"mean_mm": float(d.mean()), "max_mm": float(d.max()), "yaw_mean_deg": float(dyaw.mean()),
            "yaw_max_deg": float(dyaw.max()), "outcome_changed": a["outcome"] != b["outcome"]}


def _moved_diff(p: dict, a: dict, b: dict):
    """Mean x-y difference (mm) of run b against run a over the blocks that run a moved more than
    1 mm from the start; None if it moved none."""
    import numpy as np

    start, pa, pb = np.asarray(p["start_q"])[:, 4:6], np.asarray(a["poses"])[:, :2], np.asarray(b["poses"])[:, :2]
    moved = np.hypot(*(pa - start).T) > 1e-3
    return float(1e3 * np.hypot(*(pa - pb)[moved].T).mean()) if moved.any() else None


def summarize(out: dict) -> dict:
    """Per setting over the pushes that have a default and that setting's result."""
    summary = {}
    for name in out["settings"]:
        rows = [(p["runs"][DEFAULT], p["runs"][name], p["k"]) for p in out["pushes"]
                if DEFAULT in p["runs"] and name in p["runs"]]
        if not rows:
            continue
        ds = [diff(a, b) for a, b, _ in rows]
        moved = [_moved_diff(out["pushes"][k], a, b) for a, b, k in rows]
        moved = [m for m in moved if m is not None]
        summary[name] = {
            "pushes": len(rows), "mean_of_mean_mm": sum(d["mean_mm"] for d in ds) / len(ds),
            "max_of_max_mm": max(d["max_mm"] for d in ds), "yaw_max_deg": max(d["yaw_max_deg"] for d in ds),
            "pushes_over_1mm_mean": [k for (_, _, k), d in zip(rows, ds) if d["mean_mm"] >= 1.0],
            "outcome_changes": [[k, a["outcome"], b["outcome"]] for a, b, k in rows if a["outcome"] != b["outcome"]],
            "retry_changes": [[k, a["retries"], b["retries"]] for a, b, k in rows if a["retries"] != b["retries"]],
            "moved_pushes": len(moved), "moved_mean_of_mean_mm": sum(moved) / len(moved) if moved else 0.0,
            "cpu_per_sim_s": sum(b["cpu_s"] for _, b, _ in rows) / sum(b["sim_s"] for _, b, _ in rows),
            "sim_s": sum(b["sim_s"] for _, b, _ in rows), "cpu_s": sum(b["cpu_s"] for _, b, _ in rows),
            "outcomes": {o: sum(b["outcome"] == o for _, b, _ in rows) for o in sorted({b["outcome"] for _, b, _ in rows})},
            "max_tilt_deg": max(b["max_tilt_deg"] for _, b, _ in rows)}
    reps = [(p["runs"][DEFAULT], p["repeat"], p["k"]) for p in out["pushes"] if "repeat" in p]
    if reps:
        ds = [diff(a, b) for a, b, _ in reps]
        summary["default, run twice"] = {
            "pushes": len(reps), "pushes_list": [k for _, _, k in reps],
            "mean_of_mean_mm": sum(d["mean_mm"] for d in ds) / len(ds), "max_of_max_mm": max(d["max_mm"] for d in ds),
            "yaw_max_deg": max(d["yaw_max_deg"] for d in ds),
            "outcome_changes": [[k, a["outcome"], b["outcome"]] for a, b, k in reps if a["outcome"] != b["outcome"]],
            "bitwise_equal": all(a["q"] == b["q"] for a, b, _ in reps)}
    return summary


def table(out: dict) -> str:
    lines = ["| setting | pushes | position diff: mean of per-push mean / max of per-push max (mm) "
             "| mean over moved blocks (mm) | yaw max (deg) | outcome changes | CPU s / sim s | outcomes |",
             "|---|---|---|---|---|---|---|---|"]
    for name, s in out["summary"].items():
        changes = ", ".join(f"push {k}: {a} -> {b}" for k, a, b in s["outcome_changes"]) or "none"
        extra = (", ".join(f"{v} {o}" for o, v in s["outcomes"].items()) if "outcomes" in s
                 else "bitwise equal" if s["bitwise_equal"] else "not bitwise equal")
        cpu = f"{s['cpu_per_sim_s']:.2f}" if "cpu_per_sim_s" in s else "-"
        moved = f"{s['moved_mean_of_mean_mm']:.3f} ({s['moved_pushes']} pushes)" if "moved_pushes" in s else "-"
        lines.append(f"| {name} | {s['pushes']} | {s['mean_of_mean_mm']:.3f} / {s['max_of_max_mm']:.3f} | {moved} | "
                     f"{s['yaw_max_deg']:.2f} | {changes} | {cpu} | {extra} |")
    return "\n".join(lines)


def per_push_table(out: dict) -> str:
    names = [n for n in out["settings"] if n != DEFAULT]
    head = "| push | default outcome | " + " | ".join(f"{n}: mean / max mm, yaw max deg, outcome" for n in names) + " |"
    lines = [head, "|" + "---|" * (2 + len(names))]
    for p in out["pushes"]:
        a = p["runs"].get(DEFAULT)
        if a is None:
            continue
        cells = []
        for n in names:
            if n not in p["runs"]:
                cells.append("-")
                continue
            d, b = diff(a, p["runs"][n]), p["runs"][n]
            cells.append(f"{d['mean_mm']:.3f} / {d['max_mm']:.3f}, {d['yaw_max_deg']:.2f}, "
                         f"{'**' + b['outcome'] + '**' if d['outcome_changed'] else b['outcome']}")
        lines.append(f"| {p['k']} | {a['outcome']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="sorting-32")
    parser.add_argument("--plan", default=None, help="plan file (default: rearrange plan sorting-32, seed 0)")
    parser.add_argument("--pushes", type=int, default=50, help="the plan's first N pushes")
    parser.add_argument("--setting", action="append", default=[], metavar="JSON",
                        help='a plant setting to compare with the default, e.g. \'{"time_step": 0.004, "trim": 0.0}\'')
    parser.add_argument("--repeat", type=int, default=3, help="rerun the first R pushes under the default")
    parser.add_argument("--json", default=os.path.join("benchmarks", "results", "plant_check.json"))
    parser.add_argument("--report", default=None, metavar="JSON", help="print the tables of a result file")
    args = parser.parse_args(argv)
    if args.report:
        out = json.load(open(args.report))
        out["summary"] = summarize(out)
        print(table(out) + "\n\n" + per_push_table(out))
        return 0
    settings = {DEFAULT: {}}
    for text in args.setting:
        try:
            s = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SystemExit(f"plant_check: --setting {text!r}: not JSON ({exc.msg})")
        if not isinstance(s, dict):
            raise SystemExit(f"plant_check: --setting {text!r}: not a JSON object")
        settings[_name(s)] = s
    _, plan_path = push_cycle._plan(args.plan)
    out = {"command": " ".join(["python", "benchmarks/plant_check.py"] + (sys.argv[1:] if argv is None else argv)),
           "scenario": args.scenario, "plan": plan_path, "settings": settings, "pushes": [],
           "machine": sim_speed._machine()}
    if os.path.exists(args.json):
        old = json.load(open(args.json))
        if old.get("plan") == plan_path and old.get("scenario") == args.scenario:
            out["pushes"] = old["pushes"]
            out["settings"] = {**old["settings"], **settings}
            print(f"continuing {args.json}: {len(out['pushes'])} pushes started", flush=True)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    stations = {name: Station(s, plan_path, args.scenario, args.pushes) for name, s in out["settings"].items()}
    base = stations[DEFAULT]
    print(f"built {len(stations)} diagrams in {time.perf_counter() - wall0:.1f} s wall", flush=True)
    n = base.n
    if not out["pushes"]:
        out["pushes"].append({"k": 0, "start_q": base.block_q(base.default_context), "runs": {}})
    for k in range(n):
        if k == len(out["pushes"]):
            out["pushes"].append({"k": k, "start_q": out["pushes"][k - 1]["runs"][DEFAULT]["q"], "runs": {}})
        p = out["pushes"][k]
        for name, st in stations.items():
            if name not in p["runs"]:
                p["runs"][name] = st.push(k, p["start_q"], base.rest_z)
                r = p["runs"][name]
                d = diff(p["runs"][DEFAULT], r)
                print(f"push {k} {name}: {r['outcome']}, {r['sim_s']:.2f} s sim, {r['cpu_s']:.1f} CPU s; "
                      f"vs default {d['mean_mm']:.3f} / {d['max_mm']:.3f} mm", flush=True)
                out["summary"] = summarize(out)
                write_json_atomic(out, args.json)
        if k + 1 == min(args.repeat + 1, n):  # the reruns come after later pushes used the diagram
            for j in range(min(args.repeat, n)):
                q = out["pushes"][j]
                if "repeat" not in q:
                    q["repeat"] = base.push(j, q["start_q"], base.rest_z)
                    d = diff(q["runs"][DEFAULT], q["repeat"])
                    print(f"push {j} default again: {q['repeat']['outcome']}; vs first run {d['mean_mm']:.6f} / "
                          f"{d['max_mm']:.6f} mm, bitwise equal {q['repeat']['q'] == q['runs'][DEFAULT]['q']}",
                          flush=True)
                    out["summary"] = summarize(out)
                    write_json_atomic(out, args.json)
    out["summary"] = summarize(out)
    out["this_process"] = {"wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0,
                           "load_average_end": os.getloadavg()}
    write_json_atomic(out, args.json)
    print("\n" + table(out) + "\n\n" + per_push_table(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
