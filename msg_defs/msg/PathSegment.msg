# One segment of a path: a straight translation or a rotation in place.

# Values of `kind`.
uint8 TRANSLATE=0      # move `distance` along `direction` without rotating
uint8 ROTATE=1         # rotate in place by `angle`

uint8 kind             # TRANSLATE or ROTATE
float64 distance       # length of the translation [m], >= 0 (TRANSLATE)
float64 direction      # direction of the translation in the body frame [rad] (TRANSLATE)
float64 angle          # rotation [rad], positive counterclockwise (ROTATE)
float64 step_size      # motion per motor cycle: [m] (TRANSLATE) or [rad] (ROTATE);
                       # 0 = the planner chooses
