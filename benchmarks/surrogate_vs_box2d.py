"""Surrogate vs Box2D: speed and fidelity of the same pushes on both engines, on one core.

For singulate-33 (seed ``--seed``), from the initial state and from a few later states
(reached by applying epsilon-greedy pushes with the surrogate), ``--n`` object-centric
pushes are sampled with :class:`PushSampler` (greedy by default, ``--random`` for random
pushes), all with maximum travel ``--distance``. Both engines roll out exactly the same
pushes, alternating which engine goes first in each of ``--reps`` repetitions; speeds
are medians over repetitions. Fidelity compares the surrogate's resulting states with
Box2D's, twice: for the pushes as planned (greedy: each engine stops at its own cost
minimum) and for the same pushes run their full distance (non-greedy: physics only).

Writes ``benchmarks/results/surrogate_vs_box2d.json`` and ``benchmarks/surrogate_vs_box2d.md``.

    NUMBA_NUM_THREADS=1 python benchmarks/surrogate_vs_box2d.py
"""

from __future__ import annotations

import os

os.environ["NUMBA_NUM_THREADS"] = "1"  # before numba is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from rearrange_drake.core.planning.actions import PushSampler  # noqa: E402
from rearrange_drake.core.problem_file import load_problem  # noqa: E402
from rearrange_drake.core.surrogate.box2d_engine import Box2DEngine  # noqa: E402
from rearrange_drake.core.surrogate.engine import QuasiStaticEngine  # noqa: E402

HERE = Path(__file__).resolve().parent


# --------------------------------------------------------------------------- helpers
def machine_info() -> dict:
    import Box2D
    import numba

    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        nproc = subprocess.run(["nproc"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        nproc = str(os.cpu_count())
    return {
        "nproc": nproc,
        "os_cpu_count": os.cpu_count(),
        "cpu_model": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "box2d": Box2D.__version__,
        "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS"),
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def corners(state: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(n, 4, 2) corners of every block."""
    c, s = np.cos(state[:, 2]), np.sin(state[:, 2])
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
    local = signs[None, :, :] * half[:, None, :]
    x = state[:, None, 0] + local[..., 0] * c[:, None] - local[..., 1] * s[:, None]
    y = state[:, None, 1] + local[..., 0] * s[:, None] + local[..., 1] * c[:, None]
    return np.stack([x, y], axis=-1)


def moved_mask(s0: np.ndarray, s1: np.ndarray, half: np.ndarray, frac: float) -> np.ndarray:
    """Blocks some corner of which moved by more than ``frac`` of the block size."""
    d = np.linalg.norm(corners(s1, half) - corners(s0, half), axis=-1).max(axis=1)
    return d > frac * 2.0 * half.max(axis=1)


def wrap(d: np.ndarray, period: np.ndarray) -> np.ndarray:
    return d - period * np.floor(d / period + 0.5)


def sample_pushes(sampler, goals, state, n, rng, greedy, distance):
    at_goal, target = goals.status(state)
    pushes = []
    tries = 0
    while len(pushes) < n:
        tries += 1
        if tries > 50 * n:
            break
        p = sampler.sample(state, at_goal, target, rng, greedy=greedy, greedy_distance=distance,
                           random_distance=distance)
        if p is not None:
            pushes.append(p)
    return pushes


def later_states(task, surrogate, sampler, counts, rng, distance, random_distance):
    """States after k pushes applied with the surrogate, k in counts: like the planner's
    epsilon-greedy policy, a greedy push (travel ``distance``) with probability 0.85,
    else a random one (travel ``random_distance``); invalid pushes are not applied."""
    state = task.initial_state.copy()
    out = {}
    applied = 0
    goals = surrogate.goals
    attempts = 0
    while applied < max(counts) and attempts < 100 * max(counts):
        attempts += 1
        at_goal, target = goals.status(state)
        greedy = bool(rng.random() < 0.85)
        p = sampler.sample(state, at_goal, target, rng, greedy=greedy, greedy_distance=distance,
                           random_distance=random_distance)
        if p is None:
            continue
        r = surrogate.push(state, p.start[:2], p.direction, p.max_distance, greedy=greedy)
        if r.valid and (not greedy or r.distance > 0):
            state = r.state.copy()
            applied += 1
            if applied in counts:
                out[applied] = state.copy()
    return out


def run_pushes(engine, state, pushes, greedy):
    t0 = time.perf_counter()
    res = [engine.push(state, p.start[:2], p.direction, p.max_distance, greedy=greedy) for p in pushes]
    return time.perf_counter() - t0, res


def stats(a) -> dict:
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        return {"mean": None, "p90": None, "max": None, "count": 0}
    return {"mean": float(a.mean()), "p90": float(np.percentile(a, 90)), "max": float(a.max()), "count": int(a.size)}


def spearman(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    return float(spearmanr(a, b).statistic)


def compare_states(s0, rq, rb, half, period, frac, dirs):
    """Per-push block comparison of the surrogate's (rq) and Box2D's (rb) results;
    ``dirs`` the pushes' unit directions (for displacement along / across the push)."""
    pos_err, ang_err, rot_q, rot_b, disp_q, disp_b = [], [], [], [], [], []
    along_q, along_b, across_q, across_b = [], [], [], []
    moved_q_counts, moved_b_counts = [], []
    per_push = []
    for q, b, v in zip(rq, rb, dirs):
        v = np.asarray(v, dtype=np.float64)
        lat = np.array([-v[1], v[0]])
        mq = moved_mask(s0, q.state, half, frac)
        mb = moved_mask(s0, b.state, half, frac)
        m = mq | mb
        moved_q_counts.append(int(mq.sum()))
        moved_b_counts.append(int(mb.sum()))
        pe = np.hypot(*(q.state[m, :2] - b.state[m, :2]).T)
        ae = np.abs(np.degrees(wrap(q.state[m, 2] - b.state[m, 2], period[m])))
        pos_err.extend(pe)
        ang_err.extend(ae)
        rot_q.extend(np.abs(np.degrees(wrap(q.state[m, 2] - s0[m, 2], period[m]))))
        rot_b.extend(np.abs(np.degrees(wrap(b.state[m, 2] - s0[m, 2], period[m]))))
        disp_q.extend(np.hypot(*(q.state[m, :2] - s0[m, :2]).T))
        disp_b.extend(np.hypot(*(b.state[m, :2] - s0[m, :2]).T))
        along_q.extend((q.state[m, :2] - s0[m, :2]) @ v)
        along_b.extend((b.state[m, :2] - s0[m, :2]) @ v)
        across_q.extend(np.abs((q.state[m, :2] - s0[m, :2]) @ lat))
        across_b.extend(np.abs((b.state[m, :2] - s0[m, :2]) @ lat))
        worst = int(np.flatnonzero(m)[np.argmax(pe)]) if m.any() else -1
        per_push.append({"moved_q": int(mq.sum()), "moved_b": int(mb.sum()),
                         "max_pos_err": float(pe.max()) if m.any() else 0.0,
                         "max_ang_err_deg": float(ae.max()) if m.any() else 0.0, "worst_block": worst})
    return {
        "pos_err": np.array(pos_err), "ang_err": np.array(ang_err), "rot_q": np.array(rot_q),
        "rot_b": np.array(rot_b), "disp_q": np.array(disp_q), "disp_b": np.array(disp_b),
        "along_q": np.array(along_q), "along_b": np.array(along_b), "across_q": np.array(across_q),
        "across_b": np.array(across_b),
        "moved_q": np.array(moved_q_counts), "moved_b": np.array(moved_b_counts), "per_push": per_push,
    }


def fidelity_summary(cmp, block_size):
    return {
        "blocks_compared": int(cmp["pos_err"].size),
        "position_error": stats(cmp["pos_err"]),
        "position_error_frac_block": stats(cmp["pos_err"] / block_size),
        "angle_error_deg": stats(cmp["ang_err"]),
        "rotation_deg_surrogate": stats(cmp["rot_q"]),
        "rotation_deg_box2d": stats(cmp["rot_b"]),
        "displacement_surrogate": stats(cmp["disp_q"]),
        "displacement_box2d": stats(cmp["disp_b"]),
        "along_push_surrogate": stats(cmp["along_q"]),
        "along_push_box2d": stats(cmp["along_b"]),
        "across_push_abs_surrogate": stats(cmp["across_q"]),
        "across_push_abs_box2d": stats(cmp["across_b"]),
        "blocks_moved_per_push_surrogate": float(cmp["moved_q"].mean()) if cmp["moved_q"].size else None,
        "blocks_moved_per_push_box2d": float(cmp["moved_b"].mean()) if cmp["moved_b"].size else None,
    }


# --------------------------------------------------------------------------- main
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="singulate-33")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, default=100, help="pushes per state")
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions (median reported)")
    ap.add_argument("--distance", type=float, default=20.0, help="maximum pusher travel")
    ap.add_argument("--random", action="store_true", help="random (non-greedy) pushes instead of greedy ones")
    ap.add_argument("--later", default="5,15,30",
                    help="also test from the states after this many applied pushes ('' for none)")
    ap.add_argument("--moved-frac", type=float, default=0.01,
                    help="a block counts as moved when a corner moved more than this fraction of its size")
    ap.add_argument("--box2d-advance", type=float, default=None,
                    help="Box2D pusher travel per step (default: the engine's, 4 x surrogate step)")
    ap.add_argument("--reference-advance", type=float, default=None,
                    help="advance of a second, finer Box2D run used as a noise floor (default: the surrogate's "
                         "step); 0 to skip it")
    ap.add_argument("--iterations", type=int, default=None, help="surrogate iterations (default: the problem's)")
    ap.add_argument("--step", type=float, default=None, help="surrogate step (default: the engine's rule)")
    ap.add_argument("--json", default=str(HERE / "results" / "surrogate_vs_box2d.json"))
    ap.add_argument("--md", default=str(HERE / "surrogate_vs_box2d.md"))
    ap.add_argument("--no-pin", action="store_true", help="do not pin the process to CPU 0")
    args = ap.parse_args(argv)

    machine = machine_info()  # before pinning (nproc counts the CPUs this process may use)
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        except OSError:
            pass
    t_start = time.perf_counter()
    greedy = not args.random
    problem = load_problem(args.problem)
    task = problem.make_task(args.seed)
    sp = problem.surrogate
    sp = dataclasses.replace(sp, iterations=args.iterations if args.iterations is not None else sp.iterations,
                             step=args.step if args.step is not None else sp.step)
    qs = QuasiStaticEngine(task, sp)
    kw = {} if args.box2d_advance is None else {"advance": args.box2d_advance}
    b2 = Box2DEngine(task, **kw)
    warm = {"quasistatic_s": qs.warmup(), "box2d_s": b2.warmup()}
    ref_advance = qs.step if args.reference_advance is None else args.reference_advance
    b2ref = Box2DEngine(task, advance=ref_advance) if ref_advance > 0 else None
    sampler = PushSampler(problem)
    half = qs.half
    block_size = 2.0 * half.max(axis=1).mean()
    period = qs.goals.arrays.period

    counts = [int(c) for c in args.later.split(",") if c.strip()]
    states = {"initial": task.initial_state.copy()}
    if counts:
        later = later_states(task, qs, sampler, counts, np.random.default_rng([args.seed, 999]), args.distance,
                             problem.planner.random_distance)
        for k in counts:
            if k in later:
                states[f"after_{k}_pushes"] = later[k]

    report_states = {}
    pooled = {"dq": [], "db": [], "cmp_plan": [], "cmp_full": [], "n": 0,
              "t_q": [], "t_b": [], "t_batch": [], "improved_agree": []}
    examples = []
    for si, (label, s0) in enumerate(states.items()):
        rng = np.random.default_rng([args.seed, si])
        pushes = sample_pushes(sampler, qs.goals, s0, args.n, rng, greedy, args.distance)
        n = len(pushes)
        cost0 = qs.goals.cost(s0)
        tq, tb, tbatch = [], [], []
        rq = rb = None
        b2_deterministic = True
        starts = np.array([p.start[:2] for p in pushes])
        dirs = np.array([p.direction for p in pushes])
        dists = np.array([p.max_distance for p in pushes])
        gmask = np.full(n, greedy)
        for rep in range(args.reps):
            order = ("q", "b") if rep % 2 == 0 else ("b", "q")
            for which in order:
                if which == "q":
                    t, res = run_pushes(qs, s0, pushes, greedy)
                    tq.append(t)
                    rq = rq or res
                else:
                    t, res = run_pushes(b2, s0, pushes, greedy)
                    tb.append(t)
                    if rb is None:
                        rb = res
                    elif any(not np.array_equal(x.state, y.state) for x, y in zip(rb, res)):
                        b2_deterministic = False
            t0 = time.perf_counter()
            qs.push_batch(s0, starts, dirs, dists, gmask)
            tbatch.append(time.perf_counter() - t0)
        # the same pushes over their full distance (physics only, no steering)
        fq = [qs.push(s0, p.start[:2], p.direction, p.max_distance, greedy=False) for p in pushes]
        fb = [b2.push(s0, p.start[:2], p.direction, p.max_distance, greedy=False) for p in pushes]

        ref = None
        if b2ref is not None:
            t_ref, gr = run_pushes(b2ref, s0, pushes, greedy)
            pooled.setdefault("t_ref", []).append(t_ref)
            fr = [b2ref.push(s0, p.start[:2], p.direction, p.max_distance, greedy=False) for p in pushes]
            cr = np.array([r.cost for r in gr])
            cb_ = np.array([r.cost for r in rb])
            ok = [i for i in range(n) if fr[i].valid and fb[i].valid]
            cmp_ref = compare_states(s0, [fr[i] for i in ok], [fb[i] for i in ok], half, period, args.moved_frac,
                                     dirs[ok])
            ref = {"advance": ref_advance, "rollouts_per_s_single_pass": n / t_ref,
                   "spearman_cost_vs_box2d": spearman(cr, cb_),
                   "spearman_cost_vs_surrogate": spearman(cr, [r.cost for r in rq]),
                   "improved_agreement_vs_box2d": float(np.mean((cr < cost0 - 1e-9) == (cb_ < cost0 - 1e-9))),
                   "fidelity_full_distance_vs_box2d": fidelity_summary(cmp_ref, block_size)}
            pooled.setdefault("cmp_ref", []).append(cmp_ref)
            pooled.setdefault("dr", []).extend(cost0 - cr)
        cq = np.array([r.cost for r in rq])
        cb = np.array([r.cost for r in rb])
        imp_q = cq < cost0 - 1e-9
        imp_b = cb < cost0 - 1e-9
        both_valid = np.array([x.valid and y.valid for x, y in zip(rq, rb)])
        cmp_plan = compare_states(s0, rq, rb, half, period, args.moved_frac, dirs)
        full_ok = [i for i in range(n) if fq[i].valid and fb[i].valid]
        cmp_full = compare_states(s0, [fq[i] for i in full_ok], [fb[i] for i in full_ok], half, period,
                                  args.moved_frac, dirs[full_ok])
        status_q = np.array([r.status for r in rq])
        status_b = np.array([r.status for r in rb])
        fstatus_q = np.array([r.status for r in fq])
        fstatus_b = np.array([r.status for r in fb])
        best_q, best_b = int(np.argmin(cq)), int(np.argmin(cb))
        rank_b = np.argsort(np.argsort(cb, kind="stable"), kind="stable")
        entry = {
            "pushes": n,
            "initial_cost": float(cost0),
            "rollouts_per_s": {"surrogate": n / float(np.median(tq)), "box2d": n / float(np.median(tb)),
                               "surrogate_push_batch": n / float(np.median(tbatch))},
            "ratio": float(np.median(tb) / np.median(tq)),
            "times_s": {"surrogate": tq, "box2d": tb, "surrogate_push_batch": tbatch},
            "box2d_deterministic_across_reps": b2_deterministic,
            "spearman_cost": spearman(cq, cb),
            "spearman_cost_improving_either": spearman(cq[imp_q | imp_b], cb[imp_q | imp_b]),
            "improved_agreement": float(np.mean(imp_q == imp_b)),
            "improved_fraction": {"surrogate": float(imp_q.mean()), "box2d": float(imp_b.mean())},
            "mean_cost_reduction": {"surrogate": float(np.mean(cost0 - cq)), "box2d": float(np.mean(cost0 - cb))},
            "greedy_distance": {"surrogate_mean": float(np.mean([r.distance for r in rq])),
                                "box2d_mean": float(np.mean([r.distance for r in rb])),
                                "abs_diff_mean": float(np.mean([abs(a.distance - b.distance) for a, b in zip(rq, rb)]))},
            "status_counts": {"surrogate": np.bincount(status_q, minlength=4).tolist(),
                              "box2d": np.bincount(status_b, minlength=4).tolist(),
                              "agree": float(np.mean(status_q == status_b)),
                              "both_valid": int(both_valid.sum())},
            "best_push": {"surrogate": best_q, "box2d": best_b, "same": best_q == best_b,
                          "box2d_rank_of_surrogate_best": int(rank_b[best_q])},
            "fidelity_as_planned": fidelity_summary(cmp_plan, block_size),
            "fidelity_full_distance": fidelity_summary(cmp_full, block_size),
            "full_distance": {"valid_in_both": len(full_ok),
                              "status_agree": float(np.mean(fstatus_q == fstatus_b)),
                              "spearman_cost": spearman([fq[i].cost for i in full_ok], [fb[i].cost for i in full_ok])},
            "box2d_reference": ref,
            "per_push": [{"block": p.block, "start": [round(float(x), 4) for x in p.start],
                          "direction": [round(float(x), 4) for x in p.direction],
                          "cost_surrogate": float(a.cost), "cost_box2d": float(b.cost),
                          "distance_surrogate": float(a.distance), "distance_box2d": float(b.distance),
                          "status_surrogate": int(a.status), "status_box2d": int(b.status)}
                         for p, a, b in zip(pushes, rq, rb)],
        }
        report_states[label] = entry
        pooled["dq"].extend(cost0 - cq)
        pooled["db"].extend(cost0 - cb)
        pooled["improved_agree"].extend(imp_q == imp_b)
        pooled["cmp_plan"].append(cmp_plan)
        pooled["cmp_full"].append(cmp_full)
        pooled["n"] += n
        pooled["t_q"].append(np.median(tq))
        pooled["t_b"].append(np.median(tb))
        pooled["t_batch"].append(np.median(tbatch))
        # largest physics disagreements (full-distance pushes) with what each engine did
        for k, i in enumerate(full_ok):
            pp = cmp_full["per_push"][k]
            if pp["worst_block"] < 0:
                continue
            j = pp["worst_block"]
            p = pushes[i]
            examples.append({
                "state": label, "push": i, "target_block": p.block,
                "start": [round(float(x), 3) for x in p.start[:2]],
                "direction_deg": round(math.degrees(math.atan2(p.direction[1], p.direction[0])), 1),
                "distance": p.max_distance, "block": j, "pos_err": round(pp["max_pos_err"], 3),
                "ang_err_deg": round(pp["max_ang_err_deg"], 2),
                "moved_surrogate": pp["moved_q"], "moved_box2d": pp["moved_b"],
                "surrogate_delta": [round(float(fq[i].state[j, 0] - s0[j, 0]), 3),
                                    round(float(fq[i].state[j, 1] - s0[j, 1]), 3),
                                    round(math.degrees(float(fq[i].state[j, 2] - s0[j, 2])), 2)],
                "box2d_delta": [round(float(fb[i].state[j, 0] - s0[j, 0]), 3),
                                round(float(fb[i].state[j, 1] - s0[j, 1]), 3),
                                round(math.degrees(float(fb[i].state[j, 2] - s0[j, 2])), 2)],
            })
        print(f"[{label}] n={n} surrogate {entry['rollouts_per_s']['surrogate']:.0f}/s "
              f"box2d {entry['rollouts_per_s']['box2d']:.0f}/s ratio {entry['ratio']:.1f} "
              f"spearman {entry['spearman_cost']} improved-agree {entry['improved_agreement']:.2f}", flush=True)

    def merge(cmps):
        keys = ("pos_err", "ang_err", "rot_q", "rot_b", "disp_q", "disp_b", "moved_q", "moved_b",
                "along_q", "along_b", "across_q", "across_b")
        return {k: np.concatenate([c[k] for c in cmps]) for k in keys}

    dq, db = np.array(pooled["dq"]), np.array(pooled["db"])
    summary = {
        "pushes": pooled["n"],
        "rollouts_per_s": {"surrogate": pooled["n"] / float(np.sum(pooled["t_q"])),
                           "box2d": pooled["n"] / float(np.sum(pooled["t_b"])),
                           "surrogate_push_batch": pooled["n"] / float(np.sum(pooled["t_batch"]))},
        "ratio": float(np.sum(pooled["t_b"]) / np.sum(pooled["t_q"])),
        "spearman_cost_reduction_pooled": spearman(dq, db),
        "spearman_cost_per_state_mean": float(np.mean([e["spearman_cost"] for e in report_states.values()
                                                       if e["spearman_cost"] is not None])),
        "improved_agreement": float(np.mean(pooled["improved_agree"])),
        "fidelity_as_planned": fidelity_summary(merge(pooled["cmp_plan"]), block_size),
        "fidelity_full_distance": fidelity_summary(merge(pooled["cmp_full"]), block_size),
    }
    if b2ref is not None:
        dr = np.array(pooled["dr"])
        summary["box2d_reference"] = {
            "advance": ref_advance,
            "rollouts_per_s_single_pass": pooled["n"] / float(np.sum(pooled["t_ref"])),
            "spearman_cost_vs_box2d_per_state_mean": float(np.mean(
                [e["box2d_reference"]["spearman_cost_vs_box2d"] for e in report_states.values()
                 if e["box2d_reference"]["spearman_cost_vs_box2d"] is not None])),
            "spearman_cost_reduction_pooled_vs_box2d": spearman(dr, db),
            "fidelity_full_distance_vs_box2d": fidelity_summary(merge(pooled["cmp_ref"]), block_size),
        }
    examples.sort(key=lambda e: -e["pos_err"])
    result = {
        "command": " ".join(["NUMBA_NUM_THREADS=1", "python", "benchmarks/surrogate_vs_box2d.py"]
                            + (sys.argv[1:] if argv is None else list(argv))),
        "machine": {**machine, "affinity": sorted(os.sched_getaffinity(0))
                    if hasattr(os, "sched_getaffinity") else None},
        "settings": {"problem": args.problem, "seed": args.seed, "n": args.n, "reps": args.reps,
                     "distance": args.distance, "greedy": greedy, "moved_frac": args.moved_frac,
                     "block_size": block_size, "states": list(states),
                     "surrogate": {"step": qs.step, "iterations": qs.params.iterations,
                                   "pusher_friction": qs.params.pusher_friction,
                                   "block_friction": qs.params.block_friction},
                     "box2d": {"dt": b2.dt, "velocity_iterations": b2.velocity_iterations,
                               "position_iterations": b2.position_iterations, "advance": b2.advance,
                               "pusher_speed": b2.speed},
                     "box2d_reference_advance": ref_advance},
        "warmup_s": warm,
        "summary": summary,
        "states": report_states,
        "largest_disagreements_full_distance": examples[:12],
        "runtime_s": time.perf_counter() - t_start,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=1, default=_json_default))
    Path(args.md).write_text(markdown(result))
    print(f"wrote {args.json} and {args.md} ({result['runtime_s']:.0f} s)")
    return result


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _f(x, fmt="{:.3f}"):
    return "n/a" if x is None else fmt.format(x)


def markdown(r: dict) -> str:
    m, st, s = r["machine"], r["settings"], r["summary"]
    kind = "greedy" if st["greedy"] else "random"
    lines = [
        "# Surrogate vs Box2D: speed and fidelity",
        "",
        f"Problem `{st['problem']}`, seed {st['seed']}, {st['n']} object-centric {kind} pushes "
        f"(max travel {st['distance']:g}) from each of: {', '.join(st['states'])}. "
        "Later states were reached by applying pushes with the surrogate (greedy with probability 0.85, "
        "else random with the problem's random distance, like the planner's epsilon-greedy policy). "
        f"Speeds are medians over {st['reps']} repetitions alternating which engine runs first, one core, "
        "one thread, numba compile time excluded (warmup).",
        "",
        "```",
        r["command"],
        "```",
        "",
        "| machine | |",
        "|---|---|",
        f"| nproc | {m['nproc']} |",
        f"| CPU | {m['cpu_model']} |",
        f"| python / numpy / numba / Box2D | {m['python']} / {m['numpy']} / {m['numba']} / {m['box2d']} |",
        f"| threads / affinity | NUMBA_NUM_THREADS={m['numba_num_threads']}, CPUs {m['affinity']} |",
        f"| date | {m['date']} |",
        "",
        f"Surrogate: step {st['surrogate']['step']:g}, {st['surrogate']['iterations']} iterations, "
        f"friction pusher {st['surrogate']['pusher_friction']:g} / blocks {st['surrogate']['block_friction']:g}. "
        f"Box2D: dt {st['box2d']['dt']:.4g} s, {st['box2d']['velocity_iterations']}/{st['box2d']['position_iterations']} "
        f"iterations, pusher advance {st['box2d']['advance']:g} per step ({st['box2d']['pusher_speed']:g} units/s), "
        "same frictions, velocities zeroed after every step.",
        "",
        "## Summary (all states pooled)",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| pushes | {s['pushes']} |",
        f"| surrogate rollouts/s (`push`, cost tracked) | {s['rollouts_per_s']['surrogate']:.0f} |",
        f"| surrogate rollouts/s (`push_batch`) | {s['rollouts_per_s']['surrogate_push_batch']:.0f} |",
        f"| Box2D rollouts/s | {s['rollouts_per_s']['box2d']:.0f} |",
        f"| ratio surrogate / Box2D (`push`) | {s['ratio']:.1f}x (target >= 10x) |",
        f"| Spearman of cost, mean over states | {_f(s['spearman_cost_per_state_mean'])} (target >= 0.95) |",
        f"| Spearman of cost reduction, pooled | {_f(s['spearman_cost_reduction_pooled'])} |",
        f"| agree whether the cost improved | {s['improved_agreement']:.1%} |",
    ]
    for key, title in (("fidelity_as_planned", "as planned (each engine stops at its own cost minimum)"),
                       ("fidelity_full_distance", "full distance (same pusher travel, physics only)")):
        f = s[key]
        lines += [
            f"| blocks compared, {title} | {f['blocks_compared']} |",
            f"| position error mean / p90 ({key.split('_', 1)[1].replace('_', ' ')}) | "
            f"{_f(f['position_error']['mean'])} / {_f(f['position_error']['p90'])} units = "
            f"{_f(f['position_error_frac_block']['mean'], '{:.1%}')} / {_f(f['position_error_frac_block']['p90'], '{:.1%}')} of a block |",
            f"| angle error mean / p90 ({key.split('_', 1)[1].replace('_', ' ')}) | "
            f"{_f(f['angle_error_deg']['mean'], '{:.1f}')} / {_f(f['angle_error_deg']['p90'], '{:.1f}')} deg |",
            f"| rotation of compared blocks mean, surrogate / Box2D | {_f(f['rotation_deg_surrogate']['mean'], '{:.1f}')}"
            f" / {_f(f['rotation_deg_box2d']['mean'], '{:.1f}')} deg |",
            f"| displacement of compared blocks mean, surrogate / Box2D | {_f(f['displacement_surrogate']['mean'], '{:.2f}')}"
            f" / {_f(f['displacement_box2d']['mean'], '{:.2f}')} |",
            f"| displacement along / across the push mean, surrogate | {_f(f['along_push_surrogate']['mean'], '{:.2f}')}"
            f" / {_f(f['across_push_abs_surrogate']['mean'], '{:.2f}')} |",
            f"| displacement along / across the push mean, Box2D | {_f(f['along_push_box2d']['mean'], '{:.2f}')}"
            f" / {_f(f['across_push_abs_box2d']['mean'], '{:.2f}')} |",
            f"| blocks moved per push, surrogate / Box2D | {_f(f['blocks_moved_per_push_surrogate'], '{:.2f}')}"
            f" / {_f(f['blocks_moved_per_push_box2d'], '{:.2f}')} |",
        ]
    ref = s.get("box2d_reference")
    if ref:
        f = ref["fidelity_full_distance_vs_box2d"]
        lines += [
            "",
            f"Noise floor: the same pushes in Box2D with a finer pusher advance ({ref['advance']:g} per step, "
            "otherwise identical) compared with the Box2D run above:",
            "",
            "| Box2D fine vs Box2D | value |",
            "|---|---|",
            f"| Box2D fine rollouts/s (one pass, not interleaved) | {ref['rollouts_per_s_single_pass']:.0f} |",
            f"| Spearman of cost, mean over states | {_f(ref['spearman_cost_vs_box2d_per_state_mean'])} |",
            f"| Spearman of cost reduction, pooled | {_f(ref['spearman_cost_reduction_pooled_vs_box2d'])} |",
            f"| position error mean / p90 (full distance) | {_f(f['position_error']['mean'])} / "
            f"{_f(f['position_error']['p90'])} units = {_f(f['position_error_frac_block']['mean'], '{:.1%}')} / "
            f"{_f(f['position_error_frac_block']['p90'], '{:.1%}')} of a block |",
            f"| angle error mean / p90 (full distance) | {_f(f['angle_error_deg']['mean'], '{:.1f}')} / "
            f"{_f(f['angle_error_deg']['p90'], '{:.1f}')} deg |",
        ]
    lines += [
        "",
        "## Per state",
        "",
        "| state | pushes | surrogate /s | Box2D /s | ratio | Spearman cost | improved agree | best push same "
        "(Box2D rank of surrogate's best) | pos err mean / p90 (planned) | angle err mean / p90 (planned) "
        "| pos err mean / p90 (full) | angle err mean / p90 (full) | status agree | Box2D deterministic |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, e in r["states"].items():
        fp, ff = e["fidelity_as_planned"], e["fidelity_full_distance"]
        lines.append(
            f"| {label} | {e['pushes']} | {e['rollouts_per_s']['surrogate']:.0f} | {e['rollouts_per_s']['box2d']:.0f} | "
            f"{e['ratio']:.1f} | {_f(e['spearman_cost'])} | {e['improved_agreement']:.0%} | "
            f"{'yes' if e['best_push']['same'] else 'no'} ({e['best_push']['box2d_rank_of_surrogate_best']}) | "
            f"{_f(fp['position_error']['mean'], '{:.2f}')} / {_f(fp['position_error']['p90'], '{:.2f}')} | "
            f"{_f(fp['angle_error_deg']['mean'], '{:.1f}')} / {_f(fp['angle_error_deg']['p90'], '{:.1f}')} | "
            f"{_f(ff['position_error']['mean'], '{:.2f}')} / {_f(ff['position_error']['p90'], '{:.2f}')} | "
            f"{_f(ff['angle_error_deg']['mean'], '{:.1f}')} / {_f(ff['angle_error_deg']['p90'], '{:.1f}')} | "
            f"{e['status_counts']['agree']:.0%} | {'yes' if e['box2d_deterministic_across_reps'] else 'NO'} |")
    lines += [
        "",
        "## Largest physics disagreements (full-distance pushes)",
        "",
        "Deltas are (dx, dy, dtheta deg) of the block with the largest position error, from the push's start state.",
        "",
        "| state | push | target block | start | direction | block | pos err | angle err | moved (surr/Box2D) "
        "| surrogate delta | Box2D delta |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ex in r["largest_disagreements_full_distance"]:
        lines.append(
            f"| {ex['state']} | {ex['push']} | {ex['target_block']} | {ex['start']} | {ex['direction_deg']} deg | "
            f"{ex['block']} | {ex['pos_err']} | {ex['ang_err_deg']} | {ex['moved_surrogate']}/{ex['moved_box2d']} | "
            f"{ex['surrogate_delta']} | {ex['box2d_delta']} |")
    lines += ["", f"Runtime {r['runtime_s']:.0f} s. Full data: `benchmarks/results/surrogate_vs_box2d.json`.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
