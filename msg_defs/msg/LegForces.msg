# Contact forces at the three legs A, B and C and the resulting motion state.

std_msgs/Header header                 # stamp: simulation time; frame_id: base_link

float64[3] normal                      # normal (vertical) ground reaction per leg A, B, C [N]
geometry_msgs/Vector3[3] friction      # friction force per leg A, B, C [N], in base_link
bool[3] sliding                        # true where the leg slides on the ground (A, B, C)

# Values of `state`: motion state of the platform.
uint8 STATE_STUCK=0                    # no leg slides
uint8 STATE_SLIDING=1                  # all legs slide
uint8 STATE_PIVOT_A=2                  # the platform pivots about leg A
uint8 STATE_PIVOT_B=3                  # the platform pivots about leg B
uint8 STATE_PIVOT_C=4                  # the platform pivots about leg C
uint8 STATE_TIPPED=5                   # a normal force fell to zero: a leg left the ground

uint8 state                            # one of STATE_*
string mode                            # operating mode: static, closed_orbit, locomotion, tipping
