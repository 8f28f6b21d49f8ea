# Sec. 6: "The material at the contact points should exhibit a low coefficient of
# friction in order to increase the total displacement per step, as indicated by
# Eqs. (38) and (39)."  A sweep of mu on the Table 2 platform: the critical speeds, the
# analytic and the simulated step at the paper's working speeds, the step range.
#   vibrobot study config/studies/mu_sweep.yaml -o study-mu
name: mu_sweep
description: >-
  The friction coefficient mu from 0.2 to 0.8 (Table 2: 0.5): critical speeds (Eq. 15,
  28, 33), the step range at the board's 3 % margin, and the step per cycle at 10,218 rpm
  (translation) and 9740 rpm (rotation), analytic (Eq. 38-39) and simulated (exact
  Coulomb stick-slip).
parameters:
  mu: {start: 0.2, stop: 0.8, num: 13}
quantities:
  - omega_sl
  - omega_c
  - omega_tip
  - omega_hop
  - {name: step_range, margin: 0.03}
  - {name: max_speed, margin: 0.03}
  - {name: x_total, rpm: 10218}
  - {name: psi_total, rpm: 9740}
  - {name: sim_step, pattern: translation_x, rpm: 10218, cycles: 12, skip: 4}
  - {name: sim_step, pattern: rotation, rpm: 9740, cycles: 12, skip: 4}
constraints:
  - {column: omega_c_trans_rpm, max: 10218, label: 10218 rpm is in the locomotion mode}
statements:
  - text: a lower mu gives a larger step per cycle at the working speed (translation, simulated)
    source: Sec. 6 (Eq. 38)
    check: {kind: monotonic, column: sim_translation_x_10218rpm_step_m, parameter: mu, direction: decreasing}
  - text: a lower mu gives a larger rotation per cycle at the working speed (simulated)
    source: Sec. 6 (Eq. 39)
    check: {kind: monotonic, column: sim_rotation_9740rpm_dpsi_rad, parameter: mu, direction: decreasing}
  - text: a lower mu gives a larger largest step (at 3 % below omega_tip)
    source: Sec. 6 (Eq. 38)
    check: {kind: monotonic, column: trans_step_max_m, parameter: mu, direction: decreasing}
  - text: Eq. 38 (analytic x_total) agrees with the simulated step per cycle
    source: Sec. 5.3, Sec. 7
    check: {kind: close, column: sim_translation_x_10218rpm_step_m, other: x_total_10218rpm_m, rtol: 0.001}
  - text: omega_sl and omega_c grow with mu
    source: Eq. 15, Eq. 28
    check: {kind: monotonic, column: omega_c_trans_rpm, parameter: mu, direction: increasing}
  - text: omega_tip does not depend on mu (Eq. 31 has no mu)
    source: Eq. 31
    check: {kind: monotonic, column: omega_tip_trans_rpm, parameter: mu, direction: constant}
