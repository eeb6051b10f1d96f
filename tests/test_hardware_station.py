"""The hardware station: the same arm ports, backed by iiwa LCM messages (process-local memq://)."""

import math
import time

import numpy as np
import pytest

from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from rearrange_drake.robot.scenario import LoadScenario
from rearrange_drake.robot.station import IIWA_COMMAND_CHANNEL, IIWA_OUTPUTS, IIWA_STATUS_CHANNEL, MakeRearrangementStation


def _status(utime, q_cmd, q, v, tau_cmd, tau, tau_ext):
    msg = lcmt_iiwa_status()
    msg.utime = int(utime)
    msg.num_joints = 7
    msg.joint_position_commanded = list(q_cmd)
    msg.joint_position_measured = list(q)
    msg.joint_velocity_estimated = list(v)
    msg.joint_torque_commanded = list(tau_cmd)
    msg.joint_torque_measured = list(tau)
    msg.joint_torque_external = list(tau_ext)
    msg.joint_position_ipo = [0.0] * 7
    return msg


def test_hardware_station_exchanges_iiwa_command_and_status():
    scenario = LoadScenario(filename="smoke")
    lcm = DrakeLcm("memq://")
    station = MakeRearrangementStation(scenario, hardware=True, lcm=lcm)

    names = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert {f"iiwa.{n}" for n in IIWA_OUTPUTS} <= names
    assert "block_poses" not in names  # no plant inside
    assert station.GetInputPort("iiwa.position").size() == 7
    assert station.GetInputPort("iiwa.feedforward_torque").size() == 7
    systems = [s.get_name() for s in station.GetSystems()]
    assert "plant" not in systems

    commands = []
    lcm.Subscribe(IIWA_COMMAND_CHANNEL, lambda data: commands.append(lcmt_iiwa_command.decode(data)))

    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    q_command = np.array([0.1, -0.2, 0.3, -1.2, 0.05, 0.9, -0.4])
    tau_ff = np.array([1.0, -2.0, 0.5, 0.0, 0.25, -0.1, 0.05])
    station.GetInputPort("iiwa.position").FixValue(context, q_command)
    station.GetInputPort("iiwa.feedforward_torque").FixValue(context, tau_ff)

    # The robot side: answer with a status message (as the iiwa driver would).
    rng = np.random.default_rng(7)
    q_meas, v_est, tau_meas, tau_ext = (rng.uniform(-1, 1, 7) for _ in range(4))
    lcm.Publish(IIWA_STATUS_CHANNEL,
                _status(12345, q_command, q_meas, v_est, tau_ff, tau_meas, tau_ext).encode())
    simulator.AdvanceTo(0.02)
    lcm.HandleSubscriptions(0)

    assert commands, "no lcmt_iiwa_command was published on IIWA_COMMAND"
    cmd = commands[-1]
    assert cmd.num_joints == 7
    np.testing.assert_allclose(cmd.joint_position, q_command)
    np.testing.assert_allclose(cmd.joint_torque, tau_ff)

    np.testing.assert_allclose(station.GetOutputPort("iiwa.position_measured").Eval(context), q_meas)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.velocity_estimated").Eval(context), v_est)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.torque_measured").Eval(context), tau_meas)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.torque_external").Eval(context), tau_ext)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.position_commanded").Eval(context), q_command)
    np.testing.assert_allclose(station.GetOutputPort("iiwa.torque_commanded").Eval(context), tau_ff)


def test_hardware_station_uses_the_default_bus_and_rejects_a_missing_one():
    scenario = LoadScenario(data="lcm_buses: {default: {lcm_url: 'memq://'}}")
    station = MakeRearrangementStation(scenario, hardware=True)
    assert station.GetInputPort("iiwa.position").size() == 7
    from pydrake.systems.lcm import LcmInterfaceSystem

    buses = [s for s in station.GetSystems() if isinstance(s, LcmInterfaceSystem)]
    assert [bus.get_lcm_url() for bus in buses] == ["memq://"]

    from rearrange_drake.core.errors import InputError

    bad = LoadScenario(filename="smoke")
    bad.lcm_buses = {}
    with pytest.raises(InputError, match="lcm_buses"):
        MakeRearrangementStation(bad, hardware=True)
    other = LoadScenario(data="lcm_buses: {robot: {lcm_url: 'memq://'}}\narm: {driver: {lcm_bus: robot}}")
    assert MakeRearrangementStation(other, hardware=True).GetInputPort("iiwa.position").size() == 7


# --------------------------------------------------------------------------- the hardware loop
def _guard(clock=None):
    from rearrange_drake.robot.hardware.command_guard import CommandGuard, GuardLimits
    from rearrange_drake.robot.station_spec import ResolveStationSpec
    from rearrange_drake.robot.systems.push_controller import (MakeArmControllerPlant, PushController,
                                                                PushControllerParams)

    spec = ResolveStationSpec(LoadScenario(filename="tiny"))
    ctrl = PushController(MakeArmControllerPlant(spec), PushControllerParams.from_spec(spec))
    return CommandGuard(ctrl, GuardLimits.from_scenario(spec), period_s=0.005, clock=clock), spec


def test_command_guard_checks_joint_position_velocity_and_workspace_limits():
    guard, spec = _guard()
    home = np.array(spec.scenario.arm.home_positions_rad, float)
    assert guard.check(None, home) == ""
    far = home.copy()
    far[3] = math.radians(125.0)  # beyond joint 4's 120 deg
    assert "joint 4 position 125.0 deg is beyond its limit" in guard.check(None, far)
    fast = home.copy()
    fast[0] += 0.02  # in 5 ms: 4 rad/s
    assert "joint 1 would move at 4.00 rad/s" in guard.check(home, fast)
    low = home.copy()
    low[1] += 0.9  # leans the arm down through the table top
    assert "outside the workspace" in guard.check(home, low) or "outside the workspace" in guard.check(None, low)


def test_command_guard_holds_on_a_stale_status_and_replays_the_motion_without_a_jump():
    from pydrake.systems.analysis import Simulator

    from rearrange_drake.robot.systems.push_controller import PushStatus

    guard, spec = _guard(clock=None)  # status freshness in simulated time
    home = np.array(spec.scenario.arm.home_positions_rad, float)
    sim = Simulator(guard)
    ctx = sim.get_mutable_context()
    guard.GetInputPort("position_measured").FixValue(ctx, home)
    guard.GetInputPort("position_commanded").FixValue(ctx, home)
    busy = PushStatus(mode="busy", last_push_id=0)
    guard.GetInputPort("push_status_desired").FixValue(ctx, busy)
    sent, desired = [], []
    for k in range(1, 301):
        t = k * 0.005
        q_d = home + np.array([0.0005 * k, 0, 0, 0, 0, 0, 0])  # 0.1 rad/s on joint 1
        lost = 100 <= k < 160  # no new IIWA_STATUS for 0.3 s
        if not lost:
            guard.GetInputPort("time_measured").FixValue(ctx, [t])
        guard.GetInputPort("position_desired").FixValue(ctx, q_d)
        sim.AdvanceTo(t)
        sent.append(np.array(guard.GetOutputPort("position").Eval(ctx)))
        desired.append(q_d)
        if k == 150:
            st = guard.get_guard_status(ctx)
            assert st.mode == "holding" and "no new IIWA_STATUS" in st.reason
    sent = np.array(sent)
    held = sent[125:159, 0]
    assert np.all(held == held[0])  # held while the status was stale
    assert np.max(np.abs(np.diff(sent[:, 0]))) <= 0.0005 + 1e-12  # resumed without a jump
    st = guard.get_guard_status(ctx)
    assert st.mode == "passing" and st.holds == 1 and st.delay_s > 0.1  # replaying, behind the controller
    # the controller stops (push done): the queue drains and only then is "done" passed on
    done = PushStatus(mode="done", last_push_id=0, pushes_done=1)
    guard.GetInputPort("push_status_desired").FixValue(ctx, done)
    for k in range(301, 501):
        guard.GetInputPort("time_measured").FixValue(ctx, [k * 0.005])
        sim.AdvanceTo(k * 0.005)
        if k == 310:
            assert guard.GetOutputPort("push_status").Eval(ctx).mode != "done"
    assert guard.GetOutputPort("push_status").Eval(ctx) == done
    np.testing.assert_allclose(guard.GetOutputPort("position").Eval(ctx), desired[-1])
    assert guard.get_guard_status(ctx).delay_s == 0.0


def test_command_guard_refuses_a_jump_and_stops():
    from pydrake.systems.analysis import Simulator

    guard, spec = _guard(clock=None)
    home = np.array(spec.scenario.arm.home_positions_rad, float)
    sim = Simulator(guard)
    ctx = sim.get_mutable_context()
    for name, value in (("position_measured", home), ("position_commanded", home), ("position_desired", home)):
        guard.GetInputPort(name).FixValue(ctx, value)
    guard.GetInputPort("time_measured").FixValue(ctx, [0.001])
    sim.AdvanceTo(0.01)
    guard.GetInputPort("position_desired").FixValue(ctx, home + 0.3)
    sim.AdvanceTo(0.02)
    st = guard.get_guard_status(ctx)
    assert st.mode == "stopped" and st.refused == 1 and "would move at" in st.reason
    np.testing.assert_allclose(guard.GetOutputPort("position").Eval(ctx), home)  # holds the measured position


def test_hardware_station_sends_no_command_until_enabled_and_none_in_a_dry_run():
    scenario = LoadScenario(filename="smoke")
    lcm = DrakeLcm("memq://")
    station = MakeRearrangementStation(scenario, hardware=True, lcm=lcm)
    commands = []
    lcm.Subscribe(IIWA_COMMAND_CHANNEL, lambda data: commands.append(data))
    sim = Simulator(station)
    ctx = sim.get_mutable_context()
    station.GetInputPort("iiwa.position").FixValue(ctx, np.zeros(7))
    station.GetInputPort("iiwa.command_enabled").FixValue(ctx, [0.0])
    sim.AdvanceTo(0.05)
    lcm.HandleSubscriptions(0)
    assert commands == []
    station.GetInputPort("iiwa.command_enabled").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.1)
    lcm.HandleSubscriptions(0)
    assert len(commands) >= 5
    dry = MakeRearrangementStation(scenario, hardware=True, lcm=DrakeLcm("memq://"), send_commands=False)
    assert "iiwa_command_publisher" not in {s.get_name() for s in dry.GetSystems()}


def test_hardware_diagram_reads_the_cameras_and_guards_the_arm():
    from rearrange_drake.robot.diagram import MakeRearrangementDiagram

    scenario = LoadScenario(filename="tiny")
    scenario.estimator = "apriltag"
    diagram = MakeRearrangementDiagram(scenario, hardware=True, lcm=DrakeLcm("memq://"))
    names = {s.get_name() for s in diagram.GetSystems()}
    assert {"command_guard", "pose_estimator", "under_table.image_source", "under_table.lcm_images"} <= names
    assert diagram.num_input_ports() == 0  # the estimator is wired in; nothing left to drive from outside


def test_run_hardware_refuses_without_iiwa_status(capsys):
    from rearrange_drake.cli import main

    t0 = time.monotonic()
    assert main(["run", "tiny", "--hardware", "--lcm-url", "memq://", "--status-timeout-s", "0.3", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "IIWA_STATUS: no lcmt_iiwa_status in 0.3 s" in err and "nothing was sent" in err
    assert time.monotonic() - t0 < 60


@pytest.mark.parametrize("args, message", [
    (["--dry-run"], "--dry-run: only with --hardware"),
    (["--hardware", "--estimator", "ground_truth"], "--estimator: on hardware"),
    (["--hardware", "--realtime-rate", "0"], "--realtime-rate: must be 1 on hardware"),
    (["--hardware", "--video", "nosuchcam=0", "--lcm-url", "memq://"], "--video: no camera named 'nosuchcam'"),
    (["--hardware", "--video", "bad"], "--video: must be NAME=SOURCE"),
])
def test_run_hardware_options_are_checked(args, message, capsys):
    from rearrange_drake.cli import main

    assert main(["run", "tiny", *args, "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_hardware_sim_rejects_a_bad_fault(capsys):
    from rearrange_drake.cli import main

    assert main(["hardware-sim", "tiny", "--drop-status", "1"]) == 2
    assert "--drop-status: must be START:DURATION" in capsys.readouterr().err


def test_scenario_hardware_section_is_validated():
    from rearrange_drake.core.errors import InputError

    with pytest.raises(InputError, match="hardware.cameras.a.video: missing"):
        LoadScenario(data="hardware: {cameras: {a: {file: a.yaml, source: video}}}")
    with pytest.raises(InputError, match="hardware.max_joint_speed_fraction: must be > 0 and <= 1.0"):
        LoadScenario(data="hardware: {max_joint_speed_fraction: 1.5}")
    assert LoadScenario(filename="smoke").hardware.status_timeout_s == 3.0
