# A short test path (after Sec. 8's example, scaled down for a quick demo):
# 100 um along +x in 0.7 um steps, then 2 mrad counterclockwise in 0.1 mrad
# steps (the paper's 0.2 mrad is beyond the hopping limit).
# SI units; each segment in the body frame base_link at its start.
name: short path
description: 100 um along +x in 0.7 um steps, then a 2 mrad rotation (counterclockwise).
segments:
  - kind: translate
    distance: 100.0e-6    # 100 um
    direction: 0.0        # along +x (the D/F primitive)
    step_size: 0.7e-6     # 0.7 um per cycle: 143 cycles (the planner node's largest step,
                          # 4 % below omega_tip, is 0.799 um)
  - kind: rotate
    angle: 2.0e-3         # 2 mrad counterclockwise
    step_size: 1.0e-4     # 0.1 mrad per cycle: 20 cycles
