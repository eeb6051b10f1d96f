"""The hardware runner's real-time pacing (``RealTimePacer``): after a stall the simulation, and
the commands it sends the arm, resume at real time instead of catching up in a burst.

A fake wall clock makes these deterministic: the pacer's sleeps advance it, each simulated step
costs it a little, and a stall (a starved process, a blocking planner) jumps it forward."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus, LeafSystem

from rearrange_drake.robot.hardware.runner import RealTimePacer

PERIOD_S = 0.005


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now += seconds


class Sender(LeafSystem):
    """Records (wall s, simulated s) at each periodic publish, as the command publisher sends;
    each publish costs ``cost_s(t)`` wall seconds of the fake clock."""

    def __init__(self, clock: FakeClock, cost_s):
        super().__init__()
        self.clock, self.cost_s, self.sent = clock, cost_s, []
        self.DeclarePeriodicPublishEvent(PERIOD_S, 0.0, self._publish)

    def _publish(self, context):
        t = context.get_time()
        self.clock.now += self.cost_s(t)
        self.sent.append((self.clock.now, t))
        return EventStatus.Succeeded()


def _run(cost_s, t_end: float, max_lag_s: float = 0.01):
    clock = FakeClock()
    sender = Sender(clock, cost_s)
    simulator = Simulator(sender)
    simulator.set_target_realtime_rate(1.0)  # (the pacer takes over the pacing)
    simulator.Initialize()
    pacer = RealTimePacer(simulator, step_s=PERIOD_S, max_lag_s=max_lag_s, clock=clock, sleep=clock.sleep)
    t = 0.0
    while t < t_end - 1e-9:  # in chunks, as the runner advances
        t = min(t + 0.1, t_end)
        pacer.advance_to(t)
    assert simulator.get_target_realtime_rate() == 0.0
    assert simulator.get_context().get_time() == pytest.approx(t_end)
    return np.array(sender.sent), pacer


def _max_catch_up_s(sent: np.ndarray) -> float:
    """The most simulated time ran ahead of wall time over any interval: max over i < j of
    (t_j - t_i) - (w_j - w_i), in seconds."""
    slack = sent[:, 0] - sent[:, 1]  # wall minus simulated time
    return float((np.maximum.accumulate(slack) - slack).max())


def test_pacer_resumes_at_real_time_after_a_stall_instead_of_catching_up():
    # a 0.5 s stall at 0.3 s of simulated time (the planner planning, or the process starved)
    sent, pacer = _run(lambda t: 0.5 if abs(t - 0.3) < 1e-9 else 0.0005, 1.0)
    assert _max_catch_up_s(sent) <= 0.01 + 1e-9  # a catch-up would be 0.5 s of motion at once
    w, t = sent[:, 0], sent[:, 1]
    after = t > 0.3 + 1e-9
    # after the stall, one command per period of wall time, as before it
    assert np.diff(w[after]).min() >= PERIOD_S - 1e-9
    assert pacer.resets == 1 and pacer.lost_s == pytest.approx(0.5, abs=0.01)
    # not slowed either: paced at real time before and after the stall
    assert w[-1] - w[0] == pytest.approx(1.0 + 0.5, abs=0.02)


def test_pacer_never_runs_ahead_of_real_time_on_a_slow_jittery_process():
    rng = np.random.default_rng(0)
    costs = {}

    def cost(t):  # mostly 1 ms, one step in ten 4-60 ms (e.g. an image estimate), deterministic
        k = int(round(t / PERIOD_S))
        if k not in costs:
            costs[k] = float(rng.uniform(0.004, 0.06)) if rng.random() < 0.1 else 0.001
        return costs[k]

    sent, pacer = _run(cost, 3.0)
    assert _max_catch_up_s(sent) <= 0.01 + 0.002  # + one step's cost
    assert pacer.resets > 0  # it fell behind and re-anchored rather than catching up
    w, t = sent[:, 0], sent[:, 1]
    assert (w - w[0]).max() >= 3.0 - 1e-9 and t[-1] == pytest.approx(3.0)


def test_pacer_checks_its_arguments():
    simulator = Simulator(Sender(FakeClock(), lambda t: 0.0))
    with pytest.raises(ValueError, match="step_s must be > 0"):
        RealTimePacer(simulator, step_s=0.0)


class FakeLcm:
    """Subscribe only: the test hands the messages to the handler itself."""

    def __init__(self):
        self.handlers = {}

    def Subscribe(self, channel, handler):
        self.handlers[channel] = handler


def _command(utime_s: float, q0: float) -> bytes:
    from drake import lcmt_iiwa_command

    m = lcmt_iiwa_command()
    m.utime = int(round(utime_s * 1e6))
    m.num_joints = 7
    m.joint_position = [q0] + [0.0] * 6
    m.num_torques = 7
    m.joint_torque = [0.0] * 7
    return m.encode()


def _playout():
    from rearrange_drake.robot.hardware.hardware_sim import CommandPlayout

    lcm = FakeLcm()
    playout = CommandPlayout(lcm, "IIWA_COMMAND", max_latency_s=0.1)
    simulator = Simulator(playout)
    context = simulator.get_mutable_context()
    playout.GetInputPort("position_measured").FixValue(playout.GetMyContextFromRoot(context), np.full(7, 0.5))
    simulator.Initialize()
    send = lcm.handlers["IIWA_COMMAND"]

    def step(k: int) -> float:  # advance to 5k ms; the commanded joint 1 (rad)
        simulator.AdvanceTo(k * PERIOD_S)
        return float(playout.GetOutputPort("position").Eval(context)[0])

    return send, step


def test_hardware_sim_plays_out_commands_at_their_own_times_after_its_process_stalled():
    # the sender's joint 1 ramps 0.001 rad per 5 ms command; the simulator reads its commands
    # every 5 ms but stalls once for 100 ms (20 commands arrive at once when it resumes), then
    # catches up with real time (its next 20 steps come fast, reading no new command)
    send, step = _playout()
    assert step(1) == 0.5  # the measured position until the first command
    seen, k_sent, k = [], 0, 1
    for _ in range(10):  # on time: one command per step
        send(_command(k_sent * PERIOD_S, 0.001 * k_sent))
        k_sent += 1
        k += 1
        seen.append(step(k))
    for _ in range(20):  # the stall: the sender goes on
        send(_command(k_sent * PERIOD_S, 0.001 * k_sent))
        k_sent += 1
    for _ in range(20):  # the catch-up: simulated time runs on, the backlog plays out
        k += 1
        seen.append(step(k))
    for _ in range(10):  # on time again
        send(_command(k_sent * PERIOD_S, 0.001 * k_sent))
        k_sent += 1
        k += 1
        seen.append(step(k))
    steps = np.diff(seen)
    # one command per 5 ms of the simulated arm's time: never the stall's 20 at once (0.02 rad)
    assert np.abs(steps).max() <= 0.001 + 1e-9
    assert seen[-1] == pytest.approx(0.001 * (k_sent - 1))  # and nothing was dropped


def test_hardware_sim_playout_resumes_without_a_wait_after_the_sender_stalled():
    send, step = _playout()
    k_sent, k = 0, 0
    for _ in range(5):
        send(_command(10.0 + k_sent * PERIOD_S, 0.001 * k_sent))
        k_sent, k = k_sent + 1, k + 1
        step(k)
    k += 40  # the sender stalls 0.2 s (its next command's utime continues where it stopped)
    step(k)
    send(_command(10.0 + k_sent * PERIOD_S, 0.001 * k_sent))
    assert step(k + 1) == pytest.approx(0.001 * k_sent)  # applied at once, not 0.2 s later
    # a new sender (a new run: its utime starts again at 0) takes over
    send(_command(0.0, 0.25))
    assert step(k + 2) == pytest.approx(0.25)


def test_hardware_sim_playout_follows_a_faster_sender_smoothly_with_a_bounded_latency():
    # this simulator at 2/3 of the sender's pace, and starved: 6 commands arrive at once every
    # 4 steps, for 2 s
    send, step = _playout()
    seen, k_sent, k = [], 0, 0
    for n in range(400):
        for _ in range(6 if n % 4 == 3 else 0):
            send(_command(k_sent * PERIOD_S, 0.001 * k_sent))
            k_sent += 1
        k += 1
        seen.append(step(k))
    assert np.diff(seen).max() <= 0.002 + 1e-9  # at most two commands' motion per step
    assert 0.001 * (k_sent - 1) - seen[-1] <= 0.001 * (0.1 / PERIOD_S + 2)  # at most 0.1 s behind


def test_hardware_sim_playout_fills_in_the_commands_its_subscription_lost():
    # a starved reader's subscription keeps only the latest message: of 20 commands sent while
    # it stalled it receives the last; the arm still follows the ramp, one command a step
    send, step = _playout()
    seen, k = [], 0
    for k_sent in range(5):
        send(_command(k_sent * PERIOD_S, 0.001 * k_sent))
        k += 1
        seen.append(step(k))
    send(_command(24 * PERIOD_S, 0.024))  # commands 5..23 lost
    for _ in range(25):
        k += 1
        seen.append(step(k))
    assert np.diff(seen).max() <= 0.001 + 1e-9  # not the 0.02 rad jump to the latest
    assert seen[-1] == pytest.approx(0.024)
