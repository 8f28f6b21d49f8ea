# Command for the three vibration motors D, E and F of the platform.

std_msgs/Header header    # stamp: time the command was issued; frame_id unused

# Values of `mode`.
uint8 VOLTAGE=0           # `value` holds armature voltages [V]
uint8 OMEGA=1             # `value` holds motor speeds [rad/s], signed by sense of rotation
                          # (positive = counterclockwise seen from above, along +z of base_link)

uint8 mode                # VOLTAGE or OMEGA
float64[3] value          # per motor, order D, E, F: volts [V] (VOLTAGE) or rad/s (OMEGA)
