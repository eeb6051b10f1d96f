# Sorting-32, fast plant: the sorting-32 scenario with a 4 ms plant time step and blocks whose
# collision box is not trimmed (the 0.1 mm trim against drake#22213 did not matter here: no
# rattle at 2 or 4 ms). Pushing into the packed cluster costs about 2.3 CPU s per simulated
# second instead of 4.2-5.0 (benchmarks/time_step_check.md); final block poses after the same 4
# arm pushes differed from the default plant by 1.2 mm mean, 5.8 mm max; after the first 50
# pushes of a Sorting-32 plan by 31 mm mean, with one push's outcome changed
# (benchmarks/sim_speed.md, issue 11), so it is not the default. Not yet compared with the
# surrogate (benchmarks/surrogate_vs_drake.py): validate before relying on it.
problem: sorting-32
seed: 0
block:
  mass_kg: 0.03
  # explicit, so that the plant does not follow the problem's surrogate friction (the
  # surrogate was compared against this plant: benchmarks/surrogate_vs_drake.md)
  static_friction: 0.3
  dynamic_friction: 0.3
  hydroelastic_modulus_pa: 5.0e+6
  hunt_crossley_dissipation_s_per_m: 5.0
  collision_height_trim_m: 0.0
plant_config:
  time_step: 0.004
  discrete_contact_approximation: lagged
  contact_model: hydroelastic_with_fallback
pusher:
  height_m: 0.03
  push_height_m: 0.003
  safe_height_m: 0.035  # 25.4 mm blocks + a 9.6 mm margin: descend and lift no higher than needed
  speed_m_per_s: 0.15
  transit_speed_m_per_s: 0.75  # mean tip speed cap; joint velocity and acceleration limits bind first
  return_home: false  # straight from one push to the next (the closed loop needs no home)
cameras:
  under_table:
    name: under_table
    width: 640
    height: 480
    # 50 deg: the view reaches 69 mm past the workspace's long edges (40 deg: 20 mm), beyond the
    # pusher margin, so a block pushed out of the workspace stays in view (Sorting-32 seed 2 lost one)
    focal: !FovDegrees {y: 50.0}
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
