# Sec. 9-10: closed-loop control "that will compensate for parasitic motions induced due
# to phase differences, nonsymmetric inertial distribution, and friction
# nonuniformities".  A Monte Carlo over non-ideal platforms (the ranges of issue 12's
# benchmark: each leg's mu within +-15 %, the centre of mass up to 1 mm off, motor
# constants within +-5 %, random initial shaft angles), the paper's Sec. 8 path open
# loop (one board program planned on the nominal platform) and closed loop (the
# interferometer preset, 1 kHz, 10 nm, 1 urad).
#
# The keys mu_A/mu_B/mu_C, com_x/com_y and motors.<D|E|F>.<key> and the closed-loop
# controller come with issue 12 (the non-ideal platform and closed-loop control); without
# them `vibrobot study` refuses this file and names the first unknown key.
#   vibrobot study config/studies/closed_loop_monte_carlo.yaml -o study-cl
name: closed_loop_monte_carlo
description: >-
  20 seeded non-ideal platforms on the Sec. 8 path (config/paper_path.yaml): end error
  open loop (board program planned on the nominal platform) and closed loop
  (interferometer), per-waypoint worst error.
samples: 20
seed: 12
parameters:
  mu_A: {distribution: uniform, low: 0.425, high: 0.575}     # Table 2's mu = 0.5, +-15 %
  mu_B: {distribution: uniform, low: 0.425, high: 0.575}
  mu_C: {distribution: uniform, low: 0.425, high: 0.575}
  com_x: {distribution: uniform, low: -0.0007, high: 0.0007}  # |offset| <= 1 mm
  com_y: {distribution: uniform, low: -0.0007, high: 0.0007}
  motors.D.k_T: {distribution: uniform, low: -0.05, high: 0.05}   # relative, +-5 %
  motors.E.k_T: {distribution: uniform, low: -0.05, high: 0.05}
  motors.F.k_T: {distribution: uniform, low: -0.05, high: 0.05}
  motors.D.R: {distribution: uniform, low: -0.05, high: 0.05}
  motors.E.R: {distribution: uniform, low: -0.05, high: 0.05}
  motors.F.R: {distribution: uniform, low: -0.05, high: 0.05}
  motors.D.theta_0: {distribution: uniform, low: -3.141592653589793, high: 3.141592653589793}
  motors.E.theta_0: {distribution: uniform, low: -3.141592653589793, high: 3.141592653589793}
  motors.F.theta_0: {distribution: uniform, low: -3.141592653589793, high: 3.141592653589793}
quantities:
  - {name: path_error, path: ../paper_path.yaml, execution: board, plan_on: nominal}
  - {name: path_error_closed_loop, path: ../paper_path.yaml, sensor: interferometer}
worst: {column: cl_max_error_m, count: 5}
statements:
  - text: open loop ends tens of µm off on non-ideal platforms (more than 5 µm on at least half)
    source: Sec. 7.2, Sec. 10 (closed loop is necessary)
    check: {kind: fraction, column: path_end_error_m, min: 5.0e-6, at_least: 0.5}
  - text: closed loop with the interferometer reaches every waypoint within 0.5 µm on at least 19 of 20 platforms
    source: Sec. 9 (issue 12's target)
    check: {kind: fraction, column: cl_max_error_m, max: 0.5e-6, at_least: 19}
  - text: closed loop with the interferometer reaches every heading within 0.05 mrad on at least 19 of 20 platforms
    source: Sec. 9 (issue 12's target)
    check: {kind: fraction, column: cl_max_error_rad, max: 0.05e-3, at_least: 19}
