"""Surrogate against the Drake plant: random pushes into a packed cluster, executed by the
arm in the simulated station and predicted by the quasi-static surrogate started from the
Drake state before each push; then a fit of the surrogate's friction coefficients.

    nice -n 15 python benchmarks/surrogate_vs_drake.py --pushes 50 \
        --out benchmarks/results/surrogate_vs_drake.json
    # refit from the recorded pushes without simulating again:
    python benchmarks/surrogate_vs_drake.py --refit benchmarks/results/surrogate_vs_drake.json
    # the errors by the pusher's lateral offset from the targeted block's centre:
    python benchmarks/surrogate_vs_drake.py --by-offset benchmarks/results/surrogate_vs_drake.json

Setup: a mm problem (sorting-32's workspace and fence) with ``--blocks`` one-inch blocks in a
packed grid cluster (1 mm gaps, seeded +-0.15 mm / +-1 deg jitter) at the workspace centre.
Pushes come from the planner's own sampler (PushSampler: a random block, a NESW direction, a
lateral offset, the pre-push pose backed up out of the cluster), travel uniform in
[``--min-travel``, ``--max-travel``] mm. Every ``--pushes-per-episode`` pushes the station is
rebuilt with a fresh cluster (next seed), so every push goes into a packed cluster.

Execution: each episode is one rearrangement diagram
(:func:`rearrange_drake.robot.diagram.MakeRearrangementDiagram` with ``plan=``: station,
ground-truth estimator, a PlanPlayer, the PushController) that replays the episode's pushes
open loop, so the pushes are sampled up front: each from the state the surrogate predicts
after the episode's earlier pushes. The comparison itself does not use that chain: the state
before push k is the exact plant state the player observed after push k - 1 settled
(``closed_loop.settle_s``, 0.2 s; before the first push, the initial state), the state after
it the one observed after push k, and the surrogate is started from the state before. Per push
the record keeps both states, the highest block centre at the end of the settle
(``max_height_m``: tipped or lifted blocks show), the controller's outcome, and the simulated
(sent to next decision) and wall seconds. A push the controller aborts is left out (kept,
marked ``skipped``, with ``--keep-faults``) and made up for in the next episode.

The plant keeps the shipped scenarios' physics fixed (block friction set explicitly to
``--plant-block-friction``, not taken from the surrogate section, table 0.3, fence 0.4).

Moved blocks: blocks that moved more than 0.5 mm or 1 deg in Drake or in the prediction.
Errors: position |p_surrogate - p_drake| (mm), angle wrapped to the square's 90 deg symmetry.
Fit: grid over pusher_friction and block_friction (0..1, step 0.05, then 0.01 around the
best) minimising mean(position error + 12.7 mm x angle error [rad]) over moved blocks
(12.7 mm: the displacement of a block's edge midpoint per radian), reported on all pushes
and with a split (fit on even pushes, evaluate on odd ones).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rearrange_drake.core.files import write_json_atomic  # noqa: E402

MOVE_POS_MM, MOVE_ANG_RAD = 0.5, math.radians(1.0)
ANGLE_WEIGHT_MM = 12.7
SIDE_MM, GAP_MM = 25.4, 1.0


def cluster_problem_yaml(n: int, rng: np.random.Generator, surrogate=(0.3, 0.3)) -> str:
    """A mm problem with n blocks packed in a near-square grid at the workspace centre."""
    cols = int(math.ceil(math.sqrt(n * 1.5)))
    rows = int(math.ceil(n / cols))
    pitch = SIDE_MM + GAP_MM
    poses = []
    for k in range(n):
        r, c = divmod(k, cols)
        x = (c - (cols - 1) / 2) * pitch + rng.uniform(-0.15, 0.15)
        y = (r - (rows - 1) / 2) * pitch + rng.uniform(-0.15, 0.15)
        poses.append([round(x, 3), round(y, 3), round(rng.uniform(-1.0, 1.0), 3)])  # deg
    lines = ["name: drake-cluster", "description: packed cluster for surrogate_vs_drake",
             "units: {length: mm, angle: deg}", "workspace: {size: [420, 310], out_of_bounds: 20}",
             "pusher: {shape: fence, length: 19.05, thickness: 6}",
             f"surrogate: {{pusher_friction: {surrogate[0]}, block_friction: {surrogate[1]}}}",
             "planner: {velocity_set: nesw}",
             "blocks:", "  size: [25.4, 25.4]", "  list:"]
    lines += ["  - {class: red}"] * n
    lines += ["initial:", "  poses:"] + [f"  - [{p[0]}, {p[1]}, {p[2]}]" for p in poses]
    lines += ["goals:", "- {blocks: {class: red}, type: euclidean, points: [[150, 100, 0]], weights: [1, 1, 0], "
              "tolerance: 30}"]
    return "\n".join(lines) + "\n"


def episode_pushes(task, count: int, rng: np.random.Generator, args) -> list:
    """``count`` pushes for one episode, sampled up front (the diagram replays them open loop):
    each from the state the surrogate predicts after the pushes before it (the first from the
    initial state), with the planner's PushSampler (random, not greedy; travel uniform in
    [``--min-travel``, ``--max-travel``] mm)."""
    from rearrange_drake.core.planning.actions import PushSampler
    from rearrange_drake.core.surrogate.registry import make_engine

    sampler = PushSampler(task.problem)
    engine = make_engine("quasistatic", task)
    n = task.problem.num_blocks
    state = np.array(task.initial_state, dtype=np.float64)
    pushes, tries = [], 0
    while len(pushes) < count and tries < 200:
        tries += 1
        push = sampler.sample(state, np.zeros(n, bool), state.copy(), rng, greedy=False, greedy_distance=0.0,
                              random_distance=float(rng.uniform(args.min_travel, args.max_travel)))
        if push is None:
            continue
        pushes.append(push)
        res = engine.push(state, push.start[:2], push.direction, push.max_distance, greedy=False)
        if res.valid:
            state = np.array(res.state, dtype=np.float64)
    return pushes


def plan_of(pushes) -> dict:
    """Pushes (problem units) as the plan data :func:`MakeRearrangementDiagram` replays."""
    return {"pushes": [{"start": [float(v) for v in p.start], "direction": [float(v) for v in p.direction],
                        "distance": float(p.max_distance), "max_distance": float(p.max_distance),
                        "greedy": False, "block": int(p.block)} for p in pushes]}


def simulate(args) -> dict:
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.core.problem_file import load_problem
    from rearrange_drake.robot.diagram import MakeRearrangementDiagram
    from rearrange_drake.robot.execution import SimulateRearrangement
    from rearrange_drake.robot.scenario import LoadScenario
    from rearrange_drake.robot.station_spec import ResolveStationSpec

    rng = np.random.default_rng(args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="surrogate_vs_drake_"))
    records, episodes = [], []
    push_id = 0
    t_start = time.perf_counter()
    episode = 0
    while len(records) < args.pushes:
        ep_rng = np.random.default_rng([args.seed, episode])
        prob_path = tmp / f"cluster_{episode}.yaml"
        prob_path.write_text(cluster_problem_yaml(args.blocks, ep_rng))
        problem = load_problem(str(prob_path))
        scen = LoadScenario(data=json.dumps({
            "problem": str(prob_path), "block": {"static_friction": args.plant_block_friction,
                                                 "dynamic_friction": args.plant_block_friction}}))
        spec = ResolveStationSpec(scen, problem=problem)
        pushes = episode_pushes(spec.task, min(args.pushes_per_episode, args.pushes - len(records)), rng, args)
        if not pushes:
            raise RuntimeError(f"episode {episode}: the sampler found no push")
        w0 = time.perf_counter()
        diagram = MakeRearrangementDiagram(scen, spec=spec, plan=plan_of(pushes),
                                           controller={"return_home": not args.no_home})
        simulator = Simulator(diagram)
        simulator.set_target_realtime_rate(0.0)
        build_s = time.perf_counter() - w0
        context = simulator.get_mutable_context()
        plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
        bodies = [plant.GetBodyByName(f"block_{b.id}") for b in problem.blocks]
        # The player decides its first push from the estimate at t = 0 (ground truth): the
        # state before push 0. Before push k > 0: what push k - 1's record observed.
        initial = spec.to_problem(np.asarray(diagram.GetOutputPort("block_poses").Eval(context)).reshape(-1, 3))
        heights, walls = {}, {}
        clock = {"wall": time.perf_counter()}

        def on_push(loop):
            # Called at most one chunk (0.1 s) after the record closed, i.e. at the end of the
            # settle before the next push is far along its approach.
            pctx = plant.GetMyContextFromRoot(context)
            z = max(float(plant.EvalBodyPoseInWorld(pctx, b).translation()[2]) for b in bodies)
            now = time.perf_counter()
            for r in loop.records:
                if r.finished and r.index not in heights:
                    heights[r.index], walls[r.index] = z, now - clock["wall"]
                    clock["wall"] = now
                    if r.fault:
                        print(f"push {ep_first + r.index}: aborted {r.fault} {r.detail}", file=sys.stderr,
                              flush=True)
                    else:
                        prev = loop.records[r.index - 1].observed if r.index > 0 else initial
                        moved = int((np.hypot(*(r.observed - prev)[:, :2].T) > MOVE_POS_MM).sum())
                        p = pushes[r.index]
                        print(f"[{now - t_start:7.1f} s] ep {episode} push {r.index + 1}/{len(pushes)} (run total "
                              f"{len(records) + r.index + 1}/{args.pushes}): block {p.block} dir {p.direction} "
                              f"travel {p.max_distance:.1f} mm, {moved} blocks moved, sim "
                              f"{r.t_end_s - r.t_sent_s:.2f} s in {walls[r.index]:.1f} s wall",
                              file=sys.stderr, flush=True)

        ep_first = push_id
        outcome = SimulateRearrangement(diagram, simulator, max_sim_s=30.0 * len(pushes) + 5.0, on_push=on_push)
        push_id += len(pushes)
        ep = {"episode": episode, "build_wall_s": round(build_s, 3), "pushes": 0, "faults": 0,
              "sim_s": 0.0, "wall_s": 0.0, "end": outcome.status.reason or outcome.status.mode}
        before = initial
        recs = outcome.loop.records
        for i, r in enumerate(recs):
            if not r.finished:
                print(f"push {ep_first + r.index}: not finished ({outcome.status.reason})", file=sys.stderr, flush=True)
                break
            after = np.asarray(r.observed, dtype=np.float64)
            push = pushes[r.index]
            t_next = recs[i + 1].t_sent_s if i + 1 < len(recs) else outcome.status.time_s
            dt, dw = t_next - r.t_sent_s, walls.get(r.index, math.nan)
            rec = {"episode": episode, "problem": prob_path.name, "start": list(push.start[:2]),
                   "direction": list(push.direction), "distance": push.max_distance, "block": push.block,
                   "mode": "aborted" if r.fault else "done", "fault": r.fault, "retries": r.retries,
                   "before": before.round(5).tolist(), "after": after.round(5).tolist(),
                   "max_height_m": heights.get(r.index, math.nan), "sim_s": round(dt, 3), "wall_s": round(dw, 3)}
            before = after
            ep["sim_s"] += dt
            ep["wall_s"] += dw
            if r.fault:
                ep["faults"] += 1
                rec["skipped"] = True
                records.append(rec) if args.keep_faults else None
                continue
            records.append(rec)
            ep["pushes"] += 1
        ep["sim_s"], ep["wall_s"] = round(ep["sim_s"], 3), round(ep["wall_s"], 2)
        episodes.append(ep)
        episode += 1
    return {"records": records, "episodes": episodes, "total_wall_s": round(time.perf_counter() - t_start, 1),
            "problems": {f"cluster_{e}.yaml": (tmp / f"cluster_{e}.yaml").read_text() for e in range(episode)}}


# --------------------------------------------------------------------------- evaluation
class Evaluator:
    """Surrogate predictions for recorded pushes under given friction coefficients."""

    def __init__(self, data: dict):
        from rearrange_drake.core.problem_file import parse_problem

        self.records = [r for r in data["records"] if not r.get("skipped")]
        self.tasks = {}
        for name, text in data["problems"].items():
            import yaml

            problem = parse_problem(yaml.safe_load(text), source=name)
            self.tasks[name] = problem.make_task(0)

    def predictions(self, pusher_friction: float, block_friction: float, idx=None):
        """For each selected push: (record, state before, Drake's state after, the surrogate's
        prediction (the state before if invalid), whether it was valid, the moved-blocks mask)."""
        from rearrange_drake.core.problem import SurrogateParams
        from rearrange_drake.core.surrogate.registry import make_engine

        params = SurrogateParams(pusher_friction=float(pusher_friction), block_friction=float(block_friction))
        engines = {name: make_engine("quasistatic", task, params) for name, task in self.tasks.items()}
        for i, r in enumerate(self.records):
            if idx is not None and i not in idx:
                continue
            before, after = np.array(r["before"]), np.array(r["after"])
            res = engines[r["problem"]].push(before, r["start"], r["direction"], r["distance"], greedy=False)
            pred = res.state if res.valid else before
            moved_d = (np.hypot(*(after - before)[:, :2].T) > MOVE_POS_MM) | \
                      (_ang(after[:, 2], before[:, 2]) > MOVE_ANG_RAD)
            moved_p = (np.hypot(*(pred - before)[:, :2].T) > MOVE_POS_MM) | \
                      (_ang(pred[:, 2], before[:, 2]) > MOVE_ANG_RAD)
            yield r, before, after, pred, res.valid, moved_d | moved_p

    def errors(self, pusher_friction: float, block_friction: float, idx=None, extra=False):
        """(position errors mm, angle errors rad, invalid predictions) over moved blocks of the
        selected pushes; with ``extra`` also the signed along-push errors (Drake minus
        surrogate, mm) of moved blocks and the position errors of the targeted blocks."""
        pos, ang, invalid, along, targeted = [], [], 0, [], []
        for r, before, after, pred, valid, m in self.predictions(pusher_friction, block_friction, idx):
            invalid += not valid
            pos.extend(np.hypot(*(pred - after)[m, :2].T))
            ang.extend(_ang(pred[m, 2], after[m, 2]))
            along.extend((after - pred)[m, :2] @ np.asarray(r["direction"]))
            k = r["block"]
            targeted.append(float(np.hypot(*(pred - after)[k, :2])))
        if extra:
            return np.array(pos), np.array(ang), invalid, np.array(along), np.array(targeted)
        return np.array(pos), np.array(ang), invalid

    def objective(self, pf, bf, idx=None) -> float:
        p, a, _ = self.errors(pf, bf, idx)
        return float(np.mean(p + ANGLE_WEIGHT_MM * a)) if len(p) else float("inf")

    def fit(self, idx=None) -> tuple[float, float, float]:
        best = (float("inf"), 0.3, 0.3)
        for pf in np.arange(0.0, 1.0001, 0.05):
            for bf in np.arange(0.0, 1.0001, 0.05):
                best = min(best, (self.objective(pf, bf, idx), round(pf, 3), round(bf, 3)))
        _, p0, b0 = best
        for pf in np.arange(max(0, p0 - 0.05), p0 + 0.0501, 0.01):
            for bf in np.arange(max(0, b0 - 0.05), b0 + 0.0501, 0.01):
                best = min(best, (self.objective(pf, bf, idx), round(pf, 3), round(bf, 3)))
        return best


def _ang(a, b, period=math.pi / 2):
    d = np.mod(np.asarray(a) - np.asarray(b) + period / 2, period) - period / 2
    return np.abs(d)


def _summary(pos, ang, invalid, along=None, targeted=None) -> dict:
    out = _summary_core(pos, ang, invalid)
    if along is not None:
        out["along_push_bias_mm"] = round(float(np.mean(along)), 3)
        out["targeted_block_position_error_mm"] = {"mean": round(float(np.mean(targeted)), 3),
                                                   "p90": round(float(np.percentile(targeted, 90)), 3)}
    return out


def _summary_core(pos, ang, invalid) -> dict:
    return {"moved_blocks": int(len(pos)), "invalid_predictions": int(invalid),
            "position_error_mm": {"mean": round(float(np.mean(pos)), 3), "p90": round(float(np.percentile(pos, 90)), 3),
                                  "max": round(float(np.max(pos)), 3)},
            "angle_error_deg": {"mean": round(math.degrees(float(np.mean(ang))), 3),
                                "p90": round(math.degrees(float(np.percentile(ang, 90))), 3),
                                "max": round(math.degrees(float(np.max(ang))), 3)}}


def evaluate(data: dict, default=(0.3, 0.3)) -> dict:
    ev = Evaluator(data)
    n = len(ev.records)
    out = {"pushes_evaluated": n, "default_params": {"pusher_friction": default[0], "block_friction": default[1]},
           "before": _summary(*ev.errors(*default, extra=True))}
    t0 = time.perf_counter()
    obj, pf, bf = ev.fit()
    out["fitted_params"] = {"pusher_friction": pf, "block_friction": bf, "objective_mm": round(obj, 3),
                            "objective_default_mm": round(ev.objective(*default), 3),
                            "fit_wall_s": round(time.perf_counter() - t0, 1)}
    out["after"] = _summary(*ev.errors(pf, bf, extra=True))
    train = set(range(0, n, 2))
    test = set(range(1, n, 2))
    obj_t, pf_t, bf_t = ev.fit(train)
    out["split"] = {"fit_on": "even pushes", "evaluated_on": "odd pushes",
                    "fitted_params": {"pusher_friction": pf_t, "block_friction": bf_t},
                    "before": _summary(*ev.errors(*default, idx=test, extra=True)),
                    "after": _summary(*ev.errors(pf_t, bf_t, idx=test, extra=True))}
    # sensitivity: objective along each axis through the fitted point
    out["profile"] = {"pusher_friction": [[round(v, 2), round(ev.objective(v, bf), 3)] for v in np.arange(0, 1.01, 0.1)],
                      "block_friction": [[round(v, 2), round(ev.objective(pf, v), 3)] for v in np.arange(0, 1.01, 0.1)]}
    return out


def cross_validate(pooled: dict, default=(0.3, 0.3)) -> list:
    """For each source (record problem prefix ``i/``): fit on the other sources' pushes,
    evaluate default and fitted parameters on this source's pushes."""
    ev = Evaluator(pooled)
    src = [r["problem"].split("/", 1)[0] for r in ev.records]
    out = []
    for s in sorted(set(src)):
        test = {i for i, v in enumerate(src) if v == s}
        train = set(range(len(src))) - test
        _, pf, bf = ev.fit(train)
        out.append({"held_out_source": int(s), "fitted_on_others": {"pusher_friction": pf, "block_friction": bf},
                    "before": _summary(*ev.errors(*default, idx=test, extra=True)),
                    "after": _summary(*ev.errors(pf, bf, idx=test, extra=True))})
    return out


OFFSET_BINS_MM = (0.0, 3.0, 6.0, 8.6, 13.0, 17.0, 22.5)
"""Bins of the pusher's lateral offset from the targeted block's centre (mm). 8.6 mm is the fence's
half length (9.525 mm) less the sampler's hit margin (0.95 mm): below it, the fence spans the
block's centre line (``push_offsets: centre``)."""


def by_offset(data: dict, params=(0.3, 0.3)) -> list[dict]:
    """Errors of the surrogate by the pusher's lateral offset from the targeted block's centre:
    per bin, the targeted block's angle and position errors and those of all moved blocks, over
    the records of ``data`` and of its ``extra_runs``."""
    rows = []
    for part in [data] + list(data.get("extra_runs") or []):
        for r, before, after, pred, _, moved in Evaluator(part).predictions(*params):
            v = np.asarray(r["direction"], dtype=float)
            k = int(r["block"])
            offset = abs(float((before[k, :2] - np.asarray(r["start"][:2])) @ np.array([-v[1], v[0]])))
            ang = _ang(pred[:, 2], after[:, 2])
            pos = np.hypot(*(pred - after)[:, :2].T)
            rows.append((offset, ang[k], pos[k], ang[moved], pos[moved]))
    out = []
    for lo, hi in zip(OFFSET_BINS_MM[:-1], OFFSET_BINS_MM[1:]):
        sel = [r for r in rows if lo <= r[0] < hi]
        if not sel:
            continue
        ta = np.degrees([r[1] for r in sel])
        ma = np.degrees(np.concatenate([r[3] for r in sel]))
        mp = np.concatenate([r[4] for r in sel])
        out.append({"offset_mm": [lo, hi], "pushes": len(sel),
                    "target_angle_error_deg": {"mean": round(float(ta.mean()), 2), "median": round(float(np.median(ta)), 2)},
                    "target_position_error_mm": round(float(np.mean([r[2] for r in sel])), 2),
                    "moved_blocks": int(len(mp)), "moved_angle_error_deg": round(float(ma.mean()), 2) if len(ma) else None,
                    "moved_position_error_mm": round(float(mp.mean()), 2) if len(mp) else None})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pushes", type=int, default=50)
    ap.add_argument("--pushes-per-episode", type=int, default=10)
    ap.add_argument("--blocks", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-travel", type=float, default=20.0, help="mm")
    ap.add_argument("--max-travel", type=float, default=50.0, help="mm")
    ap.add_argument("--plant-block-friction", type=float, default=0.3)
    ap.add_argument("--no-home", action="store_true", help="skip the retreat home between pushes")
    ap.add_argument("--keep-faults", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "surrogate_vs_drake.json")
    ap.add_argument("--refit", type=Path, help="re-evaluate the records of an earlier result file")
    ap.add_argument("--combine", type=Path, nargs="+", default=[],
                    help="result files whose records are pooled with this run's for an extra 'combined' fit")
    ap.add_argument("--diagnostic", type=Path, nargs="*", default=[],
                    help="result files (e.g. --blocks 1 runs) whose before/after summaries are copied in")
    ap.add_argument("--by-offset", type=Path, help="print the errors of an earlier result file's pushes by the "
                    "pusher's lateral offset from the targeted block's centre (JSON), and exit")
    args = ap.parse_args(argv)
    if args.by_offset:
        print(json.dumps(by_offset(json.loads(args.by_offset.read_text())), indent=1))
        return 0
    if args.refit:
        data = json.loads(args.refit.read_text())
        result = dict(data)
        result.update(evaluate(data))
    else:
        data = simulate(args)
        result = {"benchmark": "surrogate_vs_drake", "command": " ".join(sys.argv),
                  "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                              "platform": platform.platform()},
                  "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                  "plant": {"block_friction": args.plant_block_friction, "table_friction": 0.3, "fence_friction": 0.4,
                            "combined_fence_block": round(2 * 0.4 * args.plant_block_friction /
                                                          (0.4 + args.plant_block_friction), 4)},
                  **data}
        result.update(evaluate(data))
    extra = [json.loads(Path(src).read_text()) for src in args.combine]
    if not extra and data.get("extra_runs"):  # --refit of a file that embeds its other runs
        extra = data["extra_runs"]
    if extra:
        result["extra_runs"] = [{k: d.get(k) for k in ("command", "settings", "episodes", "total_wall_s",
                                                         "records", "problems")} for d in extra]
        pooled = {"records": [], "problems": {}}
        for i, d in enumerate([data] + extra):
            for name, text in d["problems"].items():
                pooled["problems"][f"{i}/{name}"] = text
            pooled["records"] += [dict(r, problem=f"{i}/{r['problem']}") for r in d["records"]]
        comb = evaluate(pooled)
        result["combined"] = {"sources": ["this run"] + [f"extra_runs[{i}] (seed {d.get('settings', {}).get('seed')})"
                                                         for i, d in enumerate(extra)], **comb,
                              "cross": cross_validate(pooled)}
    for src in args.diagnostic:
        d = json.loads(Path(src).read_text())
        result.setdefault("diagnostics", []).append(
            {"source": str(src), "settings": d.get("settings"), "pushes_evaluated": d.get("pushes_evaluated"),
             "before": d.get("before"), "fitted_params": d.get("fitted_params"), "after": d.get("after"),
             "profile": d.get("profile")})
    write_json_atomic(result, args.out)
    print(json.dumps({k: result[k] for k in ("before", "fitted_params", "after", "split")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
