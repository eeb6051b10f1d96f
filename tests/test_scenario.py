"""Scenario: Drake's typed YAML loader, the shipped scenarios, defaults and clear errors."""

import numpy as np
import pytest

from rearrange_drake.robot import arm_model
from rearrange_drake.core.errors import InputError
from rearrange_drake.robot.scenario import (LoadScenario, Scenario, camera_configs, problem_to_world, scenario_problem,
                                      scenario_task, scenarios_dir)


@pytest.mark.parametrize("name", ["smoke", "sorting-32", "word-icra"])
def test_shipped_scenarios_load(name):
    scenario = LoadScenario(filename=name)
    assert scenario.source == str(scenarios_dir() / f"{name}.yaml")
    problem = scenario_problem(scenario)
    assert problem_to_world(scenario) == 0.001  # real-scale mm problems
    assert problem.num_blocks == (4 if name == "smoke" else 32)
    assert scenario.plant_config.time_step == 0.002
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


def test_defaults_come_from_the_arm_model_and_the_problem():
    scenario = LoadScenario(data="problem: sorting-24")
    assert scenario.arm.base_xyz_m == list(arm_model.DEFAULT_BASE_XYZ_M)
    assert scenario.arm.base_yaw_rad == arm_model.DEFAULT_BASE_YAW_RAD
    assert scenario.arm.home_positions_rad == list(arm_model.DEFAULT_HOME_POSITIONS_RAD)
    assert problem_to_world(scenario) == pytest.approx(0.00635)  # paper units: 4 units = 25.4 mm
    assert scenario.block.mass_kg == 0.03 and scenario.block.hydroelastic_modulus_pa == 5e6
    assert scenario.cameras == {}
    override = LoadScenario(data="problem: sorting-24\nmeters_per_unit: 0.01")
    assert problem_to_world(override) == 0.01


def test_yaml_overrides_only_what_it_names():
    scenario = LoadScenario(data="""
problem: sorting-32
seed: 3
block: {mass_kg: 0.05, dynamic_friction: 0.2}
arm: {kp_gains: [200, 200, 200, 200, 200, 200, 200]}
pusher: {push_height_m: 0.004}
plant_config: {time_step: 0.001}
""")
    assert scenario.seed == 3 and scenario.block.mass_kg == 0.05 and scenario.block.dynamic_friction == 0.2
    assert scenario.block.hydroelastic_modulus_pa == 5e6  # untouched default
    assert scenario.arm.kp_gains == [200.0] * 7
    assert scenario.pusher.push_height_m == 0.004 and scenario.pusher.safe_height_m == 0.06
    assert scenario.plant_config.time_step == 0.001
    assert scenario.plant_config.discrete_contact_approximation == "lagged"
    # a named child of the document
    nested = LoadScenario(data="mine:\n  problem: sorting-24\n  seed: 9\n", scenario_name="mine")
    assert (nested.problem, nested.seed) == ("sorting-24", 9)


def test_scenario_task_is_seeded():
    scenario = LoadScenario(data="problem: sorting-24\nseed: 4")
    a, b = scenario_task(scenario), scenario_task(scenario)
    np.testing.assert_array_equal(a.initial_state, b.initial_state)
    np.testing.assert_array_equal(a.initial_state, scenario_problem(scenario).make_task(4).initial_state)
    scenario.seed = 5
    assert not np.array_equal(scenario_task(scenario).initial_state, a.initial_state)


@pytest.mark.parametrize("text, key, fragment", [
    ("blok: {}", "blok", "unknown"),
    ("block: {mass_kg: -1}", "block.mass_kg", "> 0"),
    ("arm: {home_positions_rad: [0, 1]}", "arm.home_positions_rad", "7 values"),
    ("arm: {kp_gains: [1, 1, 1, 1, 1, 1, 0]}", "arm.kp_gains[6]", "> 0"),
    ("estimator: magic", "estimator", "ground_truth"),
    ("pusher: {safe_height_m: 0.001}", "pusher.safe_height_m", "above push_height_m"),
    ("plant_config: {time_step: 0}", "plant_config.time_step", "> 0"),
    ("table: {size_m: [1, 1]}", "table.size_m", "3 values"),
    ("block: {mass_kg: heavy}", "block.mass_kg", "heavy"),
    ("plant_config: {time_stp: 0.1}", "plant_config", "time_stp"),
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
    assert scenario_problem(scenario).num_blocks == 4
    assert isinstance(scenario, Scenario)
