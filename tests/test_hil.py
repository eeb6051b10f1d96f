"""Hardware in the loop: ``rearrange hardware-sim`` (the simulated station as a robot on LCM) in
one process, ``rearrange run --hardware`` in another, over UDP multicast on the loopback
(``udpm://239.255.76.67:<port>?ttl=0``, a port per test). This test process listens on the same
URL and records every ``IIWA_COMMAND`` and ``IIWA_STATUS``. Both run in real time: each test
takes 20-60 s of wall time.

The suite runs with ``DRAKE_ALLOW_NETWORK=none``; these tests allow Drake's LCM only
(``DRAKE_ALLOW_NETWORK=lcm``) and only with ``ttl=0``, whose packets never leave this host."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import default_sigint
from rearrange_drake.robot.arm_model import VELOCITY_LIMITS_RAD_PER_S

PORT_BASE = 7600 + (os.getpid() % 50) * 8  # distinct ports for concurrent test sessions
STALE_S = 0.1  # hardware.status_stale_s default
PERIOD_S = 0.005


def _url(k: int) -> str:
    return f"udpm://239.255.76.67:{PORT_BASE + k}?ttl=0"


def _rearrange(*args):
    return [sys.executable, "-m", "rearrange_drake", *args]


ENV = dict(os.environ, DRAKE_ALLOW_NETWORK="lcm")


@pytest.fixture(autouse=True)
def _allow_local_lcm(monkeypatch):
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "lcm")  # for this process's listener


class Listener:
    """Records (wall s, message) of IIWA_COMMAND and IIWA_STATUS on ``url`` in a thread. The
    messages are kept raw while listening and decoded on :meth:`close`, so that the listener
    takes little CPU from the two processes under test."""

    def __init__(self, url: str):
        from pydrake.lcm import DrakeLcm

        self._raw = {"IIWA_COMMAND": [], "IIWA_STATUS": []}
        self.commands, self.statuses = [], []
        self._lcm = DrakeLcm(url)
        for channel, raw in self._raw.items():
            self._lcm.Subscribe(channel, lambda d, raw=raw: raw.append((time.monotonic(), d)))
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop:
            self._lcm.HandleSubscriptions(20)

    def close(self):
        from drake import lcmt_iiwa_command, lcmt_iiwa_status

        self._stop = True
        self._thread.join(timeout=5)
        self.commands = [(t, lcmt_iiwa_command.decode(d)) for t, d in self._raw["IIWA_COMMAND"]]
        self.statuses = [(t, lcmt_iiwa_status.decode(d)) for t, d in self._raw["IIWA_STATUS"]]


@pytest.fixture
def hardware_sim(tmp_path):
    """Start ``rearrange hardware-sim`` (yields a starter); stopped with SIGINT at the end."""
    procs = []

    def start(k: int, *extra, target: str = "tiny"):
        out = tmp_path / f"sim_{k}.json"
        log = open(tmp_path / f"sim_{k}.log", "w+")
        proc = subprocess.Popen(_rearrange("hardware-sim", target, "--lcm-url", _url(k), "--out", str(out), *extra),
                                stdout=log, stderr=subprocess.STDOUT, text=True, env=ENV, preexec_fn=default_sigint)
        procs.append((proc, log))
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            log.seek(0)
            if "ready" in log.read():
                return proc, out
            assert proc.poll() is None, f"hardware-sim exited: {open(log.name).read()}"
            time.sleep(0.2)
        raise AssertionError("hardware-sim did not get ready in 90 s")

    yield start
    for proc, log in procs:
        if proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()


def _stop(proc):
    proc.send_signal(2)  # SIGINT: the simulator writes --out and exits 0
    assert proc.wait(timeout=30) == 0


def _run(k: int, *extra, timeout_s: float = 150):
    return subprocess.run(_rearrange("run", "tiny", "--hardware", "--lcm-url", _url(k), "--quiet", *extra),
                          capture_output=True, text=True, timeout=timeout_s, env=ENV)


def _max_joint_step(commands) -> np.ndarray:
    """The largest change of each joint between two consecutive commands (5 ms apart by their
    utime; pairs with a message lost in between are skipped)."""
    q = np.array([m.joint_position for _, m in commands])
    u = np.array([m.utime for _, m in commands])
    if len(q) < 2:
        return np.zeros(7)
    steps = np.abs(np.diff(q, axis=0))[np.diff(u) == int(PERIOD_S * 1e6)]
    assert len(steps) > 0.5 * len(q)
    return steps.max(axis=0)


def test_hil_closes_the_loop_and_solves_over_lcm(hardware_sim, tmp_path):
    t0 = time.monotonic()
    proc, sim_out = hardware_sim(0)
    listener = Listener(_url(0))
    try:
        run = _run(0, "--out", str(tmp_path / "run.json"))
    finally:
        listener.close()
    _stop(proc)
    # Solved in about 8 s of simulated time and 4 pushes, also with the processes starved of CPU
    # (benchmarks/hil.md): the run never sends its commands faster than real time, so a stall
    # (a starved process, the planner planning) no longer sends the arm a burst that tips a block.
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("solved:")
    log = json.loads((tmp_path / "run.json").read_text())
    assert log["hardware"]["stop_reason"] == "" and log["hardware"]["guard"]["refused"] == 0
    assert log["pushes_done"] >= 1 and log["final_source"] == "estimate"
    # the commands never ran ahead of real time by more than the pacer's lag allowance (0.01 s;
    # catching up after stalls, the run sent 0.3-4.5 s of motion at once under load)
    assert log["hardware"]["commands_max_catch_up_s"] <= 0.05
    truth = json.loads(sim_out.read_text())
    initial = {0: (40.0, 0.0), 1: (-40.0, 10.0)}  # tiny-2, seed 0
    moved = [np.hypot(b["pose"][0] - initial[b["id"]][0], b["pose"][1] - initial[b["id"]][1]) for b in truth["blocks"]]
    assert max(moved) > 10.0  # the simulated arm pushed a block, driven over LCM
    # solved in the simulator's ground truth, every block upright (none tipped onto a side or its top)
    assert truth["objects_at_goal"] == 2 and truth["blocks_not_upright"] == []
    # the arm was driven over LCM without a jump: no joint faster than its velocity limit
    assert len(listener.commands) > 200
    assert np.all(_max_joint_step(listener.commands) <= np.array(VELOCITY_LIMITS_RAD_PER_S) * PERIOD_S + 1e-9)
    assert time.monotonic() - t0 < 240  # generous: guards against a hang


def test_hil_dry_run_sends_no_command(hardware_sim, tmp_path):
    proc, _ = hardware_sim(1)
    listener = Listener(_url(1))
    try:
        run = _run(1, "--dry-run", "--out", str(tmp_path / "dry.json"))
        time.sleep(0.5)
    finally:
        listener.close()
    _stop(proc)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "dry run: next push 0" in run.stdout and "passes the joint position, velocity and workspace" in run.stdout
    assert listener.statuses, "the simulator was not heard"
    assert listener.commands == []  # no IIWA_COMMAND ever published
    log = json.loads((tmp_path / "dry.json").read_text())
    assert log["pushes_sent"] == 1 and log["dry_run"]["problem"] == "" and log["dry_run"]["motion_s"] > 0


def test_hil_holds_while_status_is_lost_then_resumes(hardware_sim, tmp_path):
    # IIWA_STATUS is dropped for 1 s starting 1 s after the first command (during the first push)
    proc, sim_out = hardware_sim(2, "--drop-status", "1.0:1.0")
    listener = Listener(_url(2))
    try:
        # the drop is 1 s of the simulator's time: on a loaded machine it runs slower than real
        # time, so the refusal timeout (3 s by default, its own test below) gets room here
        run = _run(2, "--out", str(tmp_path / "run.json"), "--status-timeout-s", "10")
    finally:
        listener.close()
    _stop(proc)
    assert run.returncode in (0, 1), run.stdout + run.stderr  # (this test is about the hold)
    log = json.loads((tmp_path / "run.json").read_text())
    assert log["hardware"]["stop_reason"] == "" and log["hardware"]["guard"]["holds"] >= 1
    assert log["pushes_done"] >= 2  # the loop went on after the loss
    truth = json.loads(sim_out.read_text())
    assert truth["status_dropped"] >= 150
    # the gap as this listener heard it
    ts = np.array([t for t, _ in listener.statuses])
    gaps = np.diff(ts)
    k = int(np.argmax(gaps))
    gap0, gap1 = ts[k], ts[k + 1]
    # the drop is 1 s of the simulator's time, which the statuses carry (utime); the listener's wall
    # clock stamps messages as it handles them, so its gap is longer when the machine is loaded
    sim_gap_s = (listener.statuses[k + 1][1].utime - listener.statuses[k][1].utime) * 1e-6
    assert 0.9 < sim_gap_s < 1.3, sim_gap_s
    assert gap1 - gap0 > 0.5
    # Within the gap (after the guard's staleness limit, with margin for the message transit),
    # every command repeats one held position: no command computed past the last status is sent.
    held = [np.array(m.joint_position) for t, m in listener.commands if gap0 + STALE_S + 0.15 < t < gap1 - 0.05]
    assert len(held) > 30
    assert max(np.abs(q - held[0]).max() for q in held) == 0.0
    before = [np.array(m.joint_position) for t, m in listener.commands if t < gap0]
    moving_before = max(np.abs(q - before[-1]).max() for q in before[-100:])
    assert moving_before > 1e-3  # the arm was moving when the status was lost
    after = [np.array(m.joint_position) for t, m in listener.commands if t > gap1 + 0.1]
    assert max(np.abs(q - held[0]).max() for q in after) > 1e-3  # and moved again after
    # the replayed motion continues from the held position without a jump
    assert np.all(_max_joint_step(listener.commands) <= np.array(VELOCITY_LIMITS_RAD_PER_S) * PERIOD_S + 1e-9)


def test_hil_ctrl_c_holds_the_arm_then_exits_130(hardware_sim, tmp_path):
    proc, _ = hardware_sim(3)
    listener = Listener(_url(3))
    run = subprocess.Popen(_rearrange("run", "tiny", "--hardware", "--lcm-url", _url(3), "--quiet",
                                      "--out", str(tmp_path / "run.json")),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                           preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 90
        while not listener._raw["IIWA_COMMAND"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert listener._raw["IIWA_COMMAND"], "no command was sent"
        time.sleep(1.5)  # into the first push's motion
        t_int = time.monotonic()
        run.send_signal(2)  # Ctrl-C
        out, err = run.communicate(timeout=30)
        t_end = time.monotonic()
    finally:
        if run.poll() is None:
            run.kill()
        listener.close()
    _stop(proc)
    assert run.returncode == 130, out + err
    before = [np.array(m.joint_position) for t, m in listener.commands if t < t_int]
    assert max(np.abs(q - before[-1]).max() for q in before[-100:]) > 1e-3  # the arm was moving
    # after the interrupt (and the commands already in flight), every command holds one position
    held = [np.array(m.joint_position) for t, m in listener.commands if t_int + 0.1 < t <= t_end]
    assert len(held) > 20
    assert max(np.abs(q - held[-1]).max() for q in held) == 0.0
    log = json.loads((tmp_path / "run.json").read_text())
    assert log["mode"] == "interrupted"
