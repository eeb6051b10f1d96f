# Smoke-test scenario: 4 one-inch blocks apart on the table (models/problems/smoke-4.yaml),
# the default arm, the default plant (4 ms, lagged), the shipped camera under the table.
# Load with rearrange_drake.robot.scenario.LoadScenario(filename="smoke").
problem: ../problems/smoke-4.yaml
seed: 0
block:
  mass_kg: 0.03
  # explicit, so that the plant does not follow the problem's surrogate friction (the
  # surrogate was compared against this plant: benchmarks/surrogate_vs_drake.md)
  static_friction: 0.3
  dynamic_friction: 0.3
  hydroelastic_modulus_pa: 5.0e+6
  hunt_crossley_dissipation_s_per_m: 5.0
pusher:
  return_home: false  # straight from one push to the next (the closed loop needs no home)
plant_config:
  time_step: 0.004  # 2.2x less CPU than 2 ms; push by push within 0.82 mm of it (benchmarks/sim_speed.md)
  discrete_contact_approximation: lagged
  contact_model: hydroelastic_with_fallback
cameras:
  under_table:
    name: under_table
    width: 640
    height: 480
    focal: !FovDegrees {y: 40.0}
    X_PB:
      translation: [0.0, 0.0, -0.481]  # 0.481 m below the table top, looking straight up (+z)
      rotation: !Rpy {deg: [0.0, 0.0, 0.0]}
    renderer_name: perception_vtk
    renderer_class: RenderEngineVtk
    background: {rgba: [0.3, 0.3, 0.3, 1.0]}
    fps: 10.0
    rgb: true
    depth: false
estimator: ground_truth
simulator_config:
  # Drake's SimulatorConfig, for ApplySimulatorConfig: 0 = as fast as possible
  # (`rearrange sim --realtime-rate` overrides it).
  target_realtime_rate: 0.0
  publish_every_time_step: false
