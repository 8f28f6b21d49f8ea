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
