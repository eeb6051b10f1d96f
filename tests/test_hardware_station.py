"""The hardware station: the same arm ports, backed by iiwa LCM messages (process-local memq://)."""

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
