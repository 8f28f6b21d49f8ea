# One block of a step program (StepProgram): what the motor board runs on its own clock.
#
# The board synchronises the motors that share a speed (phase lock below omega_sl, where the
# platform cannot move), releases them at the next zero crossing of the reference motor's
# phase s*theta (the reference motor is the first of D, E, F that runs; s its sense of
# rotation), counts that motor's revolutions from there, and after `revolutions` of them
# cuts every motor to 0 V at the next crossing of `stop_phase`; once the motors are at
# rest the next block starts.

uint32 block_id           # the sender's id of the block (reported back in BoardStatus)
float64[] omega           # signed speeds of D, E, F [rad/s] (positive counterclockwise);
                          # exactly 3 entries, at least one nonzero
uint32 revolutions        # whole revolutions of the reference motor after the release;
                          # 0 = run until stopped or replaced (last block only)
float64 stop_phase        # the reference motor's phase s*theta mod 2 pi at which the block
                          # ends [rad], in [0, 2 pi)
