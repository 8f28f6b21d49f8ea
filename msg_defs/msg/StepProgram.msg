# A step program: blocks the motor board runs back to back, with no host in the loop.
#
# Sent to the driver (service `load_program`), which checks it and forwards it on
# `board/program` to the board. Progress comes back on `board/status` (BoardStatus).

std_msgs/Header header            # stamp: time the program was sent; frame_id unused
uint32 program_id                 # the sender's id, >= 1 (0 is the board's own id of
                                  # MotorCommand motions)
bool append                       # false: stop what runs (cut to 0 V), then run these
                                  # blocks; true: queue them after the running program's
vibrobot_interfaces/MotorBlock[] blocks   # at most 1024; none (with append false) stops
