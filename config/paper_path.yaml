# The open-loop example path of Sec. 8 of Vartholomeos & Papadopoulos (2006).
#
# Load with vibrobot_ros.planning.load_path; segments run in order, each in
# the body frame base_link of the pose at its start (SI units: m, rad,
# angles counterclockwise).  For the Table 2 platform two of the paper's
# step sizes are above the largest feasible step (3 % below omega_tip:
# 1.046 um; below omega_hop: 0.151 mrad); plan_path re-plans those segments
# with the largest feasible step and says so in its notes.
name: paper Sec. 8
description: >-
  Sec. 8: (i) 1000 um along +x in 200 steps of 5 um, (ii) 20 mrad clockwise
  in 100 steps of 0.2 mrad, (iii) 10 um at 20 mrad to the x-axis in 20
  steps of 0.5 um.
segments:
  - kind: translate
    distance: 1000.0e-6   # Sec. 8 (i): 1000 um ...
    direction: 0.0        # Sec. 8 (i): ... along the positive x-axis
    step_size: 5.0e-6     # Sec. 8 (i): 200 steps of 5 um (infeasible: re-planned)
  - kind: rotate
    angle: -20.0e-3       # Sec. 8 (ii): 20 mrad clockwise about the z-axis (negative: CW)
    step_size: 0.2e-3     # Sec. 8 (ii): 100 steps of 0.2 mrad (infeasible: re-planned)
  - kind: translate
    distance: 10.0e-6     # Sec. 8 (iii): 10 um ...
    # Sec. 8 (iii): "at an angle of 20 mrad with respect to the x-axis": after (ii)
    # the body x-axis lies 20 mrad (clockwise) off the world x-axis, so the motion
    # along the body x-axis (the D/F primitive, as in (i); Fig. 18(b) plots it
    # along x) is at 20 mrad to the x-axis.  Body-frame direction 0.
    direction: 0.0
    step_size: 0.5e-6     # Sec. 8 (iii): 20 steps of 0.5 um
