# Sorting-32 on the earlier default plant (2 ms, 0.1 mm collision trim), the reference of the
# plant checks (benchmarks/plant_per_push.py, plant_check.py) and of every Drake result made before
# the default became 4 ms without the trim (benchmarks/sim_speed.md). Otherwise the sorting-32
# scenario:
# Sorting-32 (paper VI-C): 32 one-inch blocks in one packed mixed cluster, real scale (mm).
# The problem file (problems/sorting-32.yaml) is in mm, so meters_per_unit is the problem's 0.001:
# 25.4 mm blocks, a 420 x 310 mm workspace, the 19.05 mm fence. Block physics: 30 g, 5 MPa,
# dissipation 5 s/m and friction 0.3, the plant the surrogate was compared against
# (benchmarks/surrogate_vs_drake.md). One 640 x 480 camera under the table, 0.481 m below the top,
# looking up (camera x = world +x, camera y (image down) = world +y), reads the bottom tags
# (the perception helper's default: rearrange_drake.robot.perception.cameras.under_table_camera).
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
  collision_height_trim_m: 0.0001  # Drake issue #22213's anti-rattle remedy
plant_config:
  time_step: 0.002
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
