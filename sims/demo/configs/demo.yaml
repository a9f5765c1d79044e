# rdex demo configuration (schema: sims.demo.DemoConfig, loaded with Drake's yaml_load_typed).
# These values equal the demo's embedded defaults (tests/test_config.py checks it). A file given to
# `rdex demo --config FILE.yaml` may set any subset of these fields; unknown keys are errors.
stages: [synthesis, hand_model, hand_closed_loop, hand_campaigns, viability_joint,
  viability_arm, kernels, arm_hand]
single_joint:
  q_min: -2.0
  q_max: 2.0
  v_max: 5.0
  a_max: 10.0
  dt: 0.1
  w_ratio: 0.3333333333333333
  steps: 100
  q0: 0.0
  v0: 0.0
  seed: 0
arm_joint:
  duration: 4.0
  dt: 0.05
  kp: 1000.0
  kd: 63.245553203367585
  target_joint: 0
  target_beyond_limit: 0.5
  disturbance:
    kind: sign
    ratio: 0.3333333333333333
    cap_to_admissible: true
    seed: 0
    injected_fraction: 1.0
  multibody:
    plant: {time_step: 0.001, stiction_tolerance: 0.001}  # Drake's MultibodyPlantConfig
    simulator:  # Drake's SimulatorConfig, for a continuous plant (plant.time_step 0)
      integration_scheme: runge_kutta3
      max_step_size: 0.001
      accuracy: 0.001
    log_period: 0.001
arm_cartesian:
  duration: 4.0
  dt: 0.01
  kp: 10.0
  kd: 6.324555320336759
  postural_weight: 0.001
  side: left
  target_offset: [1.2, 0.6, 0.4]
  disturbance:
    kind: sign
    ratio: 0.3333333333333333
    cap_to_admissible: true
    seed: 0
    injected_fraction: 1.0
  multibody:
    plant: {time_step: 0.001, stiction_tolerance: 0.001}  # Drake's MultibodyPlantConfig
    simulator:  # Drake's SimulatorConfig, for a continuous plant (plant.time_step 0)
      integration_scheme: runge_kutta3
      max_step_size: 0.001
      accuracy: 0.001
    log_period: 0.001
hand_model:
  lipschitz_samples: 2000
  acceptance_samples: 20000
  seed: 0
  replay: true
kernels:
  lengths: [1.5, 2.0]
  methods: all
  gilbert_tan: true
  double_pendulum: true
  workers: null
arm_hand:
  duration: 6.0
  plant:  # Drake's MultibodyPlantConfig
    time_step: 0.001
    discrete_contact_approximation: sap
    contact_model: point
    stiction_tolerance: 0.001
  log_period: 0.002
  palm_offset: 0.02
  hand_plane_level: true
  arm:
    dt: 0.01
    kp: 10.0
    kd: 6.324555320336759
    postural_weight: 0.001
    amplitude: [0.15, 0.15, 0.1]
    period: 4.0
    method: robust
    disturbance:
      kind: sign
      ratio: 0.3333333333333333
      cap_to_admissible: true
      seed: 0
      injected_fraction: 0.7
    torque_period: 0.001
  hand:
    controller: scenario
    gain: feas
    move: [0.04, 0.0, 0.19198621771937624]
    start: 0.5
    move_duration: 2.0
    control_period: 0.001
    kp: [2500.0, 2500.0, 2500.0]
    kd: [100.0, 100.0, 100.0]
    ki: [10000.0, 10000.0, 50000.0]
    squeeze: 14.142135623730951
    scenario_normal_force: 0.2
    tracking_tolerance: 0.005
    rotation_tolerance_deg: 2.0
    base_compensation: commanded
    scenario_control_offset: 0.0005
    contact:
      point_contact_stiffness: 100000.0
      relaxation_time: 0.05
  controllers: [scenario, stand_in]
closed_loop:
  duration: 6.0
  controllers: [delta, feas, opt]
campaigns:  # small live campaigns; the recorded full-size ones are shown beside them
  montecarlo:
    runs: 4
    workers: null
    scheduler: null
    seed: 0
    duration: 4.0
    controllers: [delta, feas, nominal, feas_max_decay]
    synthesis: {r: null, mu: null, alpha: null, design_model: null}
  faults:
    runs: 2
    controller: delta
    duration: 4.0
    workers: null
    scheduler: null
    seed: 0
    bisect: false
    bisections: 7
  recorded: true
arm_hand_baseline: true
viability_replays: false
