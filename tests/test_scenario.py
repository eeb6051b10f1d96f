"""Scenario: Drake's typed YAML loader, the shipped scenarios, defaults and clear errors."""

import numpy as np
import pytest

from rearrange_drake.core.errors import InputError
from rearrange_drake.core.problem_file import load_problem
from rearrange_drake.robot import arm_model
from rearrange_drake.robot.scenario import LoadScenario, Scenario, camera_configs, scenarios_dir
from rearrange_drake.robot.station_spec import ResolveStationSpec


@pytest.mark.parametrize("name", ["smoke", "sorting-32", "word-icra"])
def test_shipped_scenarios_load(name):
    scenario = LoadScenario(filename=name)
    assert scenario.source == str(scenarios_dir() / f"{name}.yaml")
    spec = ResolveStationSpec(scenario)
    assert spec.meters_per_unit == 0.001  # real-scale mm problems
    assert spec.problem.num_blocks == len(spec.blocks) == (4 if name == "smoke" else 32)
    assert scenario.plant_config.time_step == 0.004
    assert scenario.plant_config.discrete_contact_approximation == "lagged"
    assert scenario.plant_config.contact_model == "hydroelastic_with_fallback"
    assert set(scenario.cameras) == {"under_table"}
    cam = camera_configs(scenario)["under_table"]
    assert cam.name == "under_table" and (cam.width, cam.height) == (640, 480)
    X = cam.X_PB.GetDeterministicValue()
    assert X.translation()[2] < 0  # below the table top ...
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0, 0, 1])  # ... looking up
    assert scenario.estimator == "ground_truth"
    assert scenario.lcm_buses["default"].lcm_url == "memq://"
    assert scenario.simulator_config.target_realtime_rate == 0.0
    assert not scenario.simulator_config.publish_every_time_step


def test_defaults_come_from_the_arm_model_and_the_problem():
    scenario = LoadScenario(data="problem: sorting-24")
    assert scenario.arm.base_xyz_m == list(arm_model.DEFAULT_BASE_XYZ_M)
    assert scenario.arm.base_yaw_rad == arm_model.DEFAULT_BASE_YAW_RAD
    assert scenario.arm.home_positions_rad == list(arm_model.DEFAULT_HOME_POSITIONS_RAD)
    assert scenario.arm.driver.control_mode == "position_and_torque"
    assert scenario.arm.driver.desired_kp_gains is None and scenario.arm.driver.ext_joint_filter_tau == 0.01
    assert scenario.block.mass_kg == 0.03 and scenario.block.hydroelastic_modulus_pa == 5e6
    assert scenario.cameras == {}
    spec = ResolveStationSpec(scenario)
    assert spec.meters_per_unit == pytest.approx(0.00635)  # paper units: 4 units = 25.4 mm
    assert spec.safe_height_m == pytest.approx(0.035)  # the tallest block plus 9.6 mm
    override = LoadScenario(data="problem: sorting-24\nmeters_per_unit: 0.01")
    assert ResolveStationSpec(override).meters_per_unit == 0.01
    assert ResolveStationSpec(override).safe_height_m == pytest.approx(0.0496)  # 40 mm blocks


def test_station_spec_takes_the_problems_value_unless_the_scenario_sets_it():
    scenario = LoadScenario(data="problem: sorting-24")
    spec = ResolveStationSpec(scenario)
    problem = spec.problem
    mpu = problem.units.meters_per_unit
    assert spec.fence_width_m == pytest.approx(problem.pusher.length * mpu)
    assert spec.fence_thickness_m == pytest.approx(problem.pusher.thickness * mpu)
    assert spec.fence_height_m == scenario.pusher.height_m
    b = problem.blocks[0]
    assert spec.blocks[0].size_m == pytest.approx((b.size[0] * mpu, b.size[1] * mpu, min(b.size) * mpu))
    assert spec.blocks[0].static_friction == spec.blocks[0].dynamic_friction == problem.surrogate.block_friction
    assert spec.block_ids == [b.id for b in problem.blocks]
    assert spec.table_xy_bounds_m == (-0.5, 0.5, -0.4, 0.4)  # the default 1.0 x 0.8 m table
    assert spec.home_positions_rad == tuple(arm_model.DEFAULT_HOME_POSITIONS_RAD)
    np.testing.assert_allclose(spec.initial_block_poses_m, spec.to_world(spec.task.initial_state))
    np.testing.assert_allclose(spec.to_problem(spec.initial_block_poses_m), spec.task.initial_state)
    assert spec.arm_kwargs["fence_width_m"] == spec.fence_width_m

    scenario = LoadScenario(data="""
problem: sorting-24
meters_per_unit: 0.01
block: {size_m: 0.03, height_m: 0.02, static_friction: 0.5}
pusher: {width_m: 0.05, thickness_m: 0.01}
""")
    spec = ResolveStationSpec(scenario)
    assert (spec.fence_width_m, spec.fence_thickness_m) == (0.05, 0.01)
    assert spec.blocks[0].size_m == (0.03, 0.03, 0.02)
    assert spec.blocks[0].static_friction == spec.blocks[0].dynamic_friction == 0.5
    assert spec.initial_block_poses_m[0, 0] == pytest.approx(spec.task.initial_state[0, 0] * 0.01)

    scenario.block.dynamic_friction = 0.6
    with pytest.raises(InputError, match="block.dynamic_friction"):
        ResolveStationSpec(scenario)


def test_yaml_overrides_only_what_it_names():
    scenario = LoadScenario(data="""
problem: sorting-32
seed: 3
block: {mass_kg: 0.05, dynamic_friction: 0.2}
arm: {driver: {desired_kp_gains: [200, 200, 200, 200, 200, 200, 200], ext_joint_filter_tau: 0.02}}
pusher: {push_height_m: 0.004}
plant_config: {time_step: 0.001}
simulator_config: {target_realtime_rate: 1.0}
""")
    assert scenario.seed == 3 and scenario.block.mass_kg == 0.05 and scenario.block.dynamic_friction == 0.2
    assert scenario.block.hydroelastic_modulus_pa == 5e6  # untouched default
    np.testing.assert_array_equal(scenario.arm.driver.desired_kp_gains, [200.0] * 7)
    assert scenario.arm.driver.ext_joint_filter_tau == 0.02
    assert scenario.arm.driver.control_mode == "position_and_torque"  # untouched default
    assert scenario.simulator_config.target_realtime_rate == 1.0
    assert scenario.simulator_config.integration_scheme == "runge_kutta3"  # Drake's default
    assert scenario.pusher.push_height_m == 0.004 and scenario.pusher.safe_height_m is None
    assert scenario.plant_config.time_step == 0.001
    assert scenario.plant_config.discrete_contact_approximation == "lagged"
    # a named child of the document
    nested = LoadScenario(data="mine:\n  problem: sorting-24\n  seed: 9\n", scenario_name="mine")
    assert (nested.problem, nested.seed) == ("sorting-24", 9)


def test_the_spec_task_is_seeded_or_given():
    scenario = LoadScenario(data="problem: sorting-24\nseed: 4")
    a, b = ResolveStationSpec(scenario).task, ResolveStationSpec(scenario).task
    np.testing.assert_array_equal(a.initial_state, b.initial_state)
    np.testing.assert_array_equal(a.initial_state, load_problem("sorting-24").make_task(4).initial_state)
    given = ResolveStationSpec(scenario, task=a.problem.make_task(9))
    assert given.problem is a.problem
    np.testing.assert_array_equal(given.task.initial_state, a.problem.make_task(9).initial_state)
    scenario.seed = 5
    assert not np.array_equal(ResolveStationSpec(scenario).task.initial_state, a.initial_state)


@pytest.mark.parametrize("text, key, fragment", [
    ("blok: {}", "blok", "unknown"),
    ("block: {mass_kg: -1}", "block.mass_kg", "> 0"),
    ("arm: {home_positions_rad: [0, 1]}", "arm.home_positions_rad", "7 values"),
    ("arm: {driver: {desired_kp_gains: [1, 1, 1, 1, 1, 1, 0]}}", "arm.driver.desired_kp_gains[6]", "> 0"),
    ("arm: {driver: {desired_kp_gains: [1, 1]}}", "arm.driver.desired_kp_gains", "7 values"),
    ("arm: {driver: {control_mode: position_only}}", "arm.driver.control_mode", "position_and_torque"),
    ("arm: {kp_gains: [1, 1, 1, 1, 1, 1, 1]}", "arm.kp_gains", "unknown"),
    ("simulator_config: {target_realtime_rate: -1}", "simulator_config.target_realtime_rate", ">= 0"),
    ("estimator: magic", "estimator", "ground_truth"),
    ("pusher: {safe_height_m: 0.001}", "pusher.safe_height_m", "above push_height_m"),
    ("plant_config: {time_step: 0}", "plant_config.time_step", "> 0"),
    ("table: {size_m: [1, 1]}", "table.size_m", "3 values"),
    ("block: {mass_kg: heavy}", "block.mass_kg", "heavy"),
    ("plant_config: {time_stp: 0.1}", "plant_config", "time_stp"),
    ("closed_loop: {clear_holes: maybe}", "closed_loop.clear_holes", "maybe"),
])
def test_bad_scenarios_give_one_line_errors(tmp_path, text, key, fragment):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        LoadScenario(filename=str(path))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert info.value.key == key
    assert fragment in message


def test_missing_scenario_and_problem_path_resolution(tmp_path):
    with pytest.raises(InputError, match="no such scenario"):
        LoadScenario(filename="no-such-scenario")
    with pytest.raises(ValueError, match="exactly one"):
        LoadScenario()
    # a relative problem path is taken relative to the scenario file
    (tmp_path / "sub").mkdir()
    problem = (scenarios_dir().parent / "problems" / "smoke-4.yaml").read_text()
    (tmp_path / "sub" / "p.yaml").write_text(problem)
    (tmp_path / "s.yaml").write_text("problem: sub/p.yaml\n")
    scenario = LoadScenario(filename=str(tmp_path / "s.yaml"))
    assert ResolveStationSpec(scenario).problem.num_blocks == 4
    assert isinstance(scenario, Scenario)
