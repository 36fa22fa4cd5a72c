# Every field of the policy config (harnesspick.policy.config.PolicyConfig) at its default: the paper's parameters.
# For `harnesspick pick --config FILE`, or PolicyConfig.from_yaml(FILE): copy it and keep only what you change;
# a first line `preset: original` starts from the original code's values instead (docs/closed-loop.md).
# tests/test_cli_sim.py checks that this file equals the defaults.
swing:
  theta0: [0.7853981633974483, 1.0471975511965976, 1.0471975511965976]
  delta_theta: 0.17453292519943295
  theta_max: [1.5707963267948966, 1.4, 1.5707963267948966]
  omega: 1.5707963267948966
  n: 2
  bilateral: false
spin: {enabled: true, theta5: 1.3089969389957472, omega: 3.141592653589793, n: 2}
thresholds: {f_stop: 3.0, f_fail: 1.0, success_margin: 0.0, tune_f_stop: true, tune_f_fail: true, delta_f: 0.1, f_stop_min: 1.5,
  fail_margin: 0.1, fail_rate: 0.5, fail_window: 2, fail_tol: 0.02, fail_patience: 3, empty_fz: 0.25, f_max: 25.0}
regrasp:
  enabled: true
  handover: [0.4, -0.25, 0.2]
  torque_settle: 0.6
  torque_window: 0.5
  support_below: 0.12
  support_approach: 0.14
  support_depth: 0.09
  pull: 0.14
  main_backoff: 0.1
  main_below: 0.1
  contact_force: 3.0
  search: [0.0, -0.035, 0.035]
  close_on_contact: true
  approach_speed: 0.1
  speed: 0.5
  max_regrasps: 2
  min_width: 0.002
  support_min_width: 0.0005
  main_via: [-0.1, 0.25, -2.08, -0.37, -1.3, -2.53]
  support_via: [-0.13, -0.27, -1.28, 1.31, -0.13, 1.59]
circle:
  scale_xy: 0.4
  rise: 0.1
  speed: 0.6
  start_xy: [0.45, -0.15]
  default_action: 4
poses:
  main_bin_center: [0.3, -0.08, -0.2]
  main_bin_size: [0.3, 0.56, 0.18]
  goal_bin_center: [-0.27, -0.53, -0.3]
  goal_bin_size: [0.5, 0.36, 0.12]
  safe_clearance: 0.1
  pile_ceiling: 0.06
  wall_clearance: 0.05
  lift_height: 0.35
  lift_xy: [0.42, -0.15]
  lift_tilt: 0.96
  transport: [0.12, -0.64, 0.2]
  transport_chest_yaw: -0.7853981633974483
  put_height: -0.1
  put_back_height: 0.05
loop: {regrasp_after_transports: 2, max_transports: 5, max_steps: 40, max_time: 240.0, swing_after_failed_transport: true,
  lift_speed: 0.25, relift_speed: 0.4, transport_speed: 0.4, chest_speed: 0.3, settle: 0.8, fz_window: 0.5, max_grasp_candidates: 5,
  empty_width: 0.002, precheck: true, check_descent: true}
descent:
  hand: {opening: 0.048, finger_thickness: 0.008, finger_width: 0.025, finger_length: 0.037, body_along: 0.11, body_across: 0.0916}
  tolerance: 0.002
fge: {angle_step_deg: 22.5, depth_step: 0.005, depth_levels: null, hand_depth: 0.01, gaussian_sigma: 0.013, nms_distance: 0.026,
  wall_margin: 0.026, max_grasps: 15, clearance: 0.001, search_resolution: 0.002, score_resolution: 0.004, holes: floor,
  min_score: 0.0}
