# Command for the three vibration motors D, E and F of the platform.

std_msgs/Header header    # stamp: time the command was issued; frame_id unused

# Values of `mode`.
uint8 VOLTAGE=0           # `value` holds armature voltages [V]
uint8 OMEGA=1             # `value` holds motor speeds [rad/s], signed by sense of rotation
                          # (positive = counterclockwise seen from above, along +z of base_link)

uint8 mode                # VOLTAGE or OMEGA
float64[3] value          # per motor, order D, E, F: volts [V] (VOLTAGE) or rad/s (OMEGA)

# Angle-locked voltage terms [V], VOLTAGE mode only (all 0 in OMEGA mode). Motor i is driven
# at value[i] + sin_term[i] * sin(theta_i) + cos_term[i] * cos(theta_i), where theta_i is its
# shaft angle (the /joint_states position; 0 = eccentric mass at its lowest point, Eq. 11).
# The motor board applies them from its angle sensor at its PWM rate. The driver sets
# sin_term = (R / k_T) m g r, which cancels Eq. 11's gravity torque, so that the motor speed
# does not ripple within a revolution. All 0: plain voltages.
float64[3] sin_term
float64[3] cos_term

# Angle stop: ends a run of motor cycles on the motor board, at an angle, so that a zero
# command that comes late (a loaded host, DDS) adds no revolutions. With stop_sense +1
# (-1), once motor stop_motor (0, 1, 2 = D, E, F) has turned counterclockwise (clockwise)
# to stop_angle or past it [rad, its unwrapped /joint_states position], every motor is
# driven at 0 V (in OMEGA mode at 0 rad/s), angle terms included, for as long as the
# commands carry this same stop (sense, motor and angle); a command with another stop, or
# none, releases it. stop_sense 0: no stop (the other two fields are then ignored).
int8 STOP_CCW=1
int8 STOP_NONE=0
int8 STOP_CW=-1
int8 stop_sense
uint8 stop_motor
float64 stop_angle
