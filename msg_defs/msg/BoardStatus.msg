# Status of the motor board: its state, faults and the progress of a program.
#
# Published on `board/status` by the simulator (its simulated board) or the hardware
# bridge (from the board's STATUS reports): periodically (50 Hz of board time by default)
# and at once on every event.

std_msgs/Header header    # stamp: board time (simulation time in the simulator)

# Values of `state`.
uint8 STATE_IDLE=0        # motors off, nothing queued
uint8 STATE_VOLTAGE=1     # a VOLTAGE command drives the motors
uint8 STATE_SYNC=2        # a block's motors synchronise their phases (platform still)
uint8 STATE_RUN=3         # a block runs: speed loop and phase lock, counting revolutions
uint8 STATE_COAST=4       # cut to 0 V (stop phase reached, stop or replace): coasting
uint8 STATE_FAULT=5       # a fault stopped the motors; the next command clears it
uint8 state

# Values of `fault`.
uint8 FAULT_NONE=0
uint8 FAULT_PHASE_LOCK=1  # a group did not come in step (sync timeout) or lost step
uint8 FAULT_WATCHDOG=2    # no host message during an open-ended motion
uint8 FAULT_OVERSPEED=3   # a motor above its pattern's speed limit (tipping guard)
uint8 FAULT_STALL=4       # a driven motor does not turn
uint8 FAULT_LINK=5        # hardware bridge: the board does not answer
uint8 FAULT_COLLISION=6   # simulator world: the base touched another platform's
uint8 FAULT_FELL=7        # simulator world: a leg left the workspace (off the table)
uint8 fault

# Values of `event`: why this report was made.
uint8 EVENT_PERIODIC=0
uint8 EVENT_ACCEPTED=1    # a program or command was accepted
uint8 EVENT_REJECTED=2    # a program or command was refused (`message` says why)
uint8 EVENT_BLOCK_STARTED=3
uint8 EVENT_BLOCK_DONE=4
uint8 EVENT_PROGRAM_DONE=5  # every block done and the motors at rest
uint8 EVENT_FAULT=6
uint8 EVENT_STATE=7       # another change of state (released, stopped coasting)
uint8 EVENT_STOPPED=8     # stopped on request (the motors coast)
uint8 event

uint32 program_id         # program running or last run (0: a MotorCommand motion)
int32 block_index         # index of the block running or last run in it (-1: none yet)
uint32 block_id           # its MotorBlock.block_id
uint32 blocks_done        # blocks of the program completed
uint32 blocks_total       # blocks of the program
float64 revolutions       # revolutions of the current block since its release [-]
float64[3] speed          # revolution-averaged motor speeds D, E, F [rad/s]
float64[3] setpoint       # the speed loop's setpoints [rad/s]
float64[3] voltage        # output voltages [V]
float64[3] phase_error    # phase errors of the phase-locked motors [rad]
string message            # the reason of a fault or a refusal, or a note
