# Three platforms on one table (vibrobot bringup --world / vibrobot demo --world).
#
# Each platform is a namespace (/r1, /r2, /r3: r1/odom, r1/follow_path, ...) and a frame
# prefix (r1/odom, r1/base_link); pose: its start pose [x m, y m, psi rad] in the world
# frame; parameters: keys of config/platform.yaml that differ for that platform only.
# The paper sizes the platform "so that multirobot cooperation within a workspace of
# limited area would be feasible" (Sec. 3): bases of side l = 5 cm (Table 2), 8 cm apart.
platforms:
  - {name: r1, pose: [0.0, 0.0, 0.0]}
  - {name: r2, pose: [0.08, 0.0, 0.5], parameters: {mu: 0.45}}   # a more slippery patch
  - {name: r3, pose: [0.04, 0.07, -0.3]}
# The table [m]: a platform with a leg outside it has fallen off (it stops, reported).
workspace: {x: [-0.05, 0.15], y: [-0.05, 0.12]}
