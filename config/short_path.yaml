# A short test path (after Sec. 8's example, scaled down for a quick demo):
# 100 um along +x in 1 um steps, then 2 mrad counterclockwise with the
# largest feasible rotation step (step_size 0: the planner chooses).
# SI units; each segment in the body frame base_link at its start.
name: short path
description: 100 um along +x in 1 um steps, then a 2 mrad rotation (counterclockwise).
segments:
  - kind: translate
    distance: 100.0e-6    # 100 um
    direction: 0.0        # along +x (the D/F primitive)
    step_size: 1.0e-6     # 1 um per cycle: 100 cycles (feasible: below 1.046 um)
  - kind: rotate
    angle: 2.0e-3         # 2 mrad counterclockwise
    step_size: 0.0        # the planner chooses (largest feasible, <= 0.151 mrad)
