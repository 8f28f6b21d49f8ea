# Request a number of identical motion steps (one step per motor cycle).

std_msgs/Header header     # stamp: time of the request; frame_id: base_link
geometry_msgs/Twist step   # per motor cycle, in the body frame:
                           #   linear.x, linear.y: displacement per cycle [m]
                           #   angular.z: rotation per cycle [rad], positive counterclockwise
                           #   linear.z, angular.x, angular.y: unused, must be 0
uint32 cycles              # number of motor cycles to run [-]; 0 = stop
