# Sec. 6 of Vartholomeos & Papadopoulos (2006): the motor placement a = d2/H and the
# motor height h_o.  "in order to increase omega_tip ... h_o should be minimized";
# "increasing the value of parameter a decreases omega_tip trans but increases the
# value of omega_tip rot. Hence, an average value of parameter a is desired in order
# to keep balance between the translational and rotational operating ranges"; and the
# design condition Eq. 32 (slip before tip).  Run with
#   vibrobot study config/studies/sec6_a_h_o.yaml -o study-sec6
name: sec6_a_h_o
description: >-
  Sec. 6 design guideline on the motor placement a (motors at 2aH from the centre,
  a in [0, 1/3]) and the motor height h_o, on the Table 2 platform: critical speeds,
  locomotion ranges, largest step and speed, resolution, and the simulated step at the
  paper's working speeds (10,218 rpm translation, 9740 rpm rotation; Sec. 7.2).
parameters:
  a: {start: 0.0, stop: 0.3333333333333333, num: 13}    # Sec. 5.3: a in [0, 1/3]
  h_o: {start: 0.0, stop: 0.012, num: 7}                # Table 2: 0.004 m
quantities:
  - omega_sl
  - omega_c
  - omega_tip
  - omega_hop
  - ranges
  - eq32
  - {name: step_range, margin: 0.03}       # the board's speed_margin
  - {name: max_speed, margin: 0.03}
  - {name: resolution, margin: 0.03}
  - {name: sim_step, pattern: translation_x, rpm: 10218, cycles: 12, skip: 4}
  - {name: sim_step, pattern: rotation, rpm: 9740, cycles: 12, skip: 4}
constraints:
  - column: omega_tip_trans_rpm
    min: 10534.0            # 10,218 rpm (Sec. 7.2) with the board's 3 % margin: 10218 / 0.97
    label: no tipping at 10,218 rpm (3 % margin)
  - column: omega_c_rot_rpm
    less_than: omega_hop_rot_rpm
    label: rotation possible (omega_c_rot < omega_hop)
statements:
  - text: omega_tip grows as the motor height h_o is made smaller
    source: Sec. 6 (Eq. 31-32)
    check: {kind: monotonic, column: omega_tip_trans_rpm, parameter: h_o, direction: decreasing}
  - text: increasing a decreases omega_tip of translation
    source: Sec. 6
    check: {kind: monotonic, column: omega_tip_trans_rpm, parameter: a, direction: decreasing}
  - text: increasing a increases omega_tip of rotation (here omega_hop, Eq. 33)
    source: Sec. 6
    check: {kind: monotonic, column: omega_hop_rot_rpm, parameter: a, direction: increasing}
  - text: increasing a widens the rotational locomotion range (omega_hop - omega_c_rot)
    source: Sec. 6 (reading of "increases omega_tip rot")
    check: {kind: monotonic, column: rot_range_rpm, parameter: a, direction: increasing}
  - text: an average a balances the translational and rotational ranges (the smaller of the two is largest inside (0, 1/3))
    source: Sec. 6
    check: {kind: interior_optimum, column: [trans_range_rpm, rot_range_rpm], combine: min, parameter: a}
  - text: Eq. 32 is the condition for slip before tip in linear motion
    source: Sec. 5.3 (Eq. 32), Sec. 6
    check: {kind: agree, column: eq32_holds, other: slides_before_tipping}
  - text: h_o does not change the rotation's hopping speed (Eq. 33 has no h_o)
    source: Eq. 33
    check: {kind: monotonic, column: omega_hop_rot_rpm, parameter: h_o, direction: constant}
