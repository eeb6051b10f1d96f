"""Hardware-in-the-loop benchmark: ``rearrange hardware-sim`` and ``rearrange run --hardware`` in
two processes over UDP multicast on this host (ttl=0), in real time.

For each scenario and seed: the run's exit code, pushes, wall time, how far its commands ever ran
ahead of real time, and the simulator's ground truth (objects at goal, blocks not upright: tipped).
``--burners N`` starves both processes: N busy-loop processes at normal priority run during each
trial (killed after it). ``--repeat K`` runs each trial K times. Writes a JSON list (``--json``)
and prints a Markdown table.

    python benchmarks/hil.py --scenario tiny --seeds 0 1 2 --scenario-timeout-s 300 --json results/hil.json
    python benchmarks/hil.py --scenario tiny --seeds 0 --repeat 5 --burners 2 --max-sim-s 60
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ENV = dict(os.environ, DRAKE_ALLOW_NETWORK="lcm")


def _cmd(*args):
    return [sys.executable, "-m", "rearrange_drake", *args]


def trial(scenario: str, seed: int, port: int, timeout_s: float, out_dir: str, burners: int = 0,
          max_sim_s: float | None = None) -> dict:
    url = f"udpm://239.255.76.67:{port}?ttl=0"
    sim_out = os.path.join(out_dir, f"hil_{scenario}_{seed}_sim.json")
    run_out = os.path.join(out_dir, f"hil_{scenario}_{seed}_run.json")
    log = open(os.path.join(out_dir, f"hil_{scenario}_{seed}_sim.log"), "w+")
    for path in (sim_out, run_out):
        if os.path.exists(path):
            os.remove(path)
    sim = subprocess.Popen(_cmd("hardware-sim", scenario, "--seed", str(seed), "--lcm-url", url, "--out", sim_out),
                           stdout=log, stderr=subprocess.STDOUT, env=ENV, text=True)
    burning = []
    try:
        while True:
            log.seek(0)
            if "ready" in log.read():
                break
            if sim.poll() is not None:
                raise RuntimeError(open(log.name).read())
            time.sleep(0.2)
        burning = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(burners)]
        t0 = time.perf_counter()
        cap = () if max_sim_s is None else ("--max-sim-s", str(max_sim_s))
        try:
            run = subprocess.run(_cmd("run", scenario, "--hardware", "--seed", str(seed), "--lcm-url", url, "-q",
                                      *cap, "--out", run_out), capture_output=True, text=True, env=ENV,
                                 timeout=timeout_s)
            code, summary = run.returncode, run.stdout.strip().splitlines()[-1] if run.stdout.strip() else run.stderr
        except subprocess.TimeoutExpired:
            code, summary = None, f"timed out after {timeout_s:.0f} s"
        wall = time.perf_counter() - t0
    finally:
        for proc in burning:
            proc.kill()
            proc.wait()
        sim.send_signal(2)
        sim.wait(timeout=30)
        log.close()
    truth = json.load(open(sim_out)) if os.path.exists(sim_out) else {}
    rl = json.load(open(run_out)) if os.path.exists(run_out) else {}
    hw = rl.get("hardware") or {}
    return {"scenario": scenario, "seed": seed, "burners": burners, "exit_code": code, "wall_s": round(wall, 1),
            "sim_s": rl.get("sim_time_s"), "pushes": rl.get("pushes_sent"), "aborted": rl.get("pushes_aborted"),
            "holds": hw.get("guard", {}).get("holds"), "commands_max_catch_up_s": hw.get("commands_max_catch_up_s"),
            "pacing": hw.get("pacing"), "truth_at_goal": truth.get("objects_at_goal"),
            "not_upright": truth.get("blocks_not_upright"), "num_objects": rl.get("num_objects"),
            "sim_real_time_rate": round(truth["sim_time_s"] / truth["wall_time_s"], 2) if truth else None,
            "summary": summary}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", default=[], help="scenario (repeatable; default tiny)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--scenario-timeout-s", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each scenario and seed")
    ap.add_argument("--burners", type=int, default=0, help="busy-loop processes during each trial (starvation)")
    ap.add_argument("--max-sim-s", type=float, help="the run's --max-sim-s")
    ap.add_argument("--port", type=int, default=7740)
    ap.add_argument("--out-dir", default="/tmp")
    ap.add_argument("--json")
    args = ap.parse_args()
    rows = []
    k = 0
    for scenario in args.scenario or ["tiny"]:
        for seed in args.seeds:
            for _ in range(args.repeat):
                rows.append(trial(scenario, seed, args.port + k, args.scenario_timeout_s, args.out_dir,
                                  args.burners, args.max_sim_s))
                k += 1
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print("| scenario | seed | burners | exit | wall s | sim s | pushes (aborted) | holds | commands' max catch-up s "
          "| at goal (truth) | not upright |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['seed']} | {r['burners']} | {r['exit_code']} | {r['wall_s']} | {r['sim_s']} | "
              f"{r['pushes']} ({r['aborted']}) | {r['holds']} | {r['commands_max_catch_up_s']} | "
              f"{r['truth_at_goal']}/{r['num_objects']} | {r['not_upright']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
