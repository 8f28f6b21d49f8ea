# Sec. 7.2 and 10: "for efficient open-loop operation ... the phase difference ...
# should be small ... actuators should operate synchronously ... the desired motion
# response necessitates for closed-loop control".  A Monte Carlo that runs with the
# parameters of today's platform model: Table 2's values spread (mu +-15 %, the
# eccentric mass and radius +-5 %, the base mass +-5 %, h_o +-25 %), the short path
# (config/short_path.yaml: 100 um, then 2 mrad) planned on the nominal platform and run
# open loop, at ideal constant speeds (Sec. 8) and as one motor-board program.
#   vibrobot study config/studies/open_loop_monte_carlo.yaml -o study-ol
name: open_loop_monte_carlo
description: >-
  40 seeded platforms around Table 2 (mu, m, r, M, h_o spread), the short path planned
  on the nominal platform, end error open loop at ideal speeds and through the motor
  board (DC motors, speed loop, phase lock).
samples: 40
seed: 7
parameters:
  mu: {distribution: uniform, relative: 0.15}
  m: {distribution: uniform, relative: 0.05}
  r: {distribution: uniform, relative: 0.05}
  M: {distribution: uniform, relative: 0.05}
  h_o: {distribution: uniform, relative: 0.25}
quantities:
  - omega_c
  - omega_tip
  - {name: step_range, margin: 0.03}
  - {name: x_total, rpm: 10218}
  - {name: path_error, path: ../short_path.yaml, execution: ideal, plan_on: nominal}
plots: [omega_c_trans_rpm, omega_tip_trans_rpm, trans_step_max_m, x_total_10218rpm_m,
        path_end_error_m, path_end_error_rad]
worst: {column: path_end_error_m, count: 5}
statements:
  - text: open loop on platforms that differ from the model ends µm off (more than 5 µm on at least half of them)
    source: Sec. 7.2, Sec. 10
    check: {kind: fraction, column: path_end_error_m, min: 5.0e-6, at_least: 0.5}
  - text: every sampled platform still slides before it tips (omega_c < omega_tip)
    source: Eq. 32 (design condition)
    check: {kind: fraction, column: trans_step_max_m, min: 1.0e-12, at_least: 1.0}
