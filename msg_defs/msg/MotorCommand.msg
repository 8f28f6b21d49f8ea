# Command for the three vibration motors D, E and F, in the form the motor board takes.
#
# The driver node takes it on `motor_command`, checks it (finite, 3 values, voltage limit,
# speeds below the tipping / hopping limits) and forwards it on `board/motor_command` to the
# motor board: the simulator's, or the real one through the hardware bridge. It runs until
# the next command; the board stops the motors (WATCHDOG fault) when no command or program
# comes for its command timeout (0.5 s of board time by default), so send it at 10 Hz or
# more. All zeros stops the motors. For motion that must end at a revolution, send a
# StepProgram instead (the board counts the revolutions itself).

std_msgs/Header header    # stamp: time the command was issued; frame_id unused

# Values of `mode`.
uint8 VOLTAGE=0           # `value` holds armature voltages [V]: passed through to the motors
uint8 OMEGA=1             # `value` holds motor speeds [rad/s], signed by sense of rotation
                          # (positive = counterclockwise seen from above, along +z of
                          # base_link): the board's speed loop and phase lock hold them

uint8 mode                # VOLTAGE or OMEGA
float64[] value           # per motor, order D, E, F: volts [V] (VOLTAGE) or rad/s (OMEGA);
                          # exactly 3 entries (the length travels with the message, as in
                          # sensor_msgs/JointState: a receiver refuses any other length)

# Angle-locked voltage terms [V], VOLTAGE mode only (all 0 in OMEGA mode, where the board
# adds its own gravity compensation). Motor i is driven at value[i] + sin_term[i] *
# sin(theta_i) + cos_term[i] * cos(theta_i), where theta_i is its shaft angle (the
# joint_states position; 0 = eccentric mass at its lowest point, Eq. 11), applied by the
# board from its angle sensor at its PWM rate. sin_term = (R / k_T) m g r cancels Eq. 11's
# gravity torque. All 0: plain voltages. Each holds 3 entries (D, E, F), or none at all,
# which means all 0.
float64[] sin_term
float64[] cos_term
