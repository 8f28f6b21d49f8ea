"""
The motor board of the physical platform: serial protocol, backends, bridge logic, emulator.

No ROS here (the ROS adapter is :mod:`vibrobot_ros.nodes.hardware_bridge`):

- :mod:`.protocol`: the framed binary protocol of ``docs/hardware_protocol.md``
  (CRC-16/CCITT-FALSE, sequence numbers, versions 1-3: voltages, speeds, stop,
  step programs, status reports) and a streaming decoder that resynchronises
  after garbage and counts what it rejects;
- :mod:`.backend`: the backend contract, modelled on ros2_control's
  ``SystemInterface`` life cycle (configure, activate, deactivate, read,
  write, error -> safe state), and the host commands;
- :mod:`.serial_backend`: that contract over a serial port (pyserial);
- :mod:`.bridge`: what the hardware bridge decides (limits, what a board of
  each kind takes, status of a lost link or a pass-through board);
- :mod:`.motor_bank`: Eq. 11 for the three motors, with the PWM stage's angle
  stop (the emulator's motors, and the bridge's estimate for a board without
  speed sensing);
- :mod:`.emulator`: the board firmware (:mod:`vibrobot_ros.board`) on its own
  clock behind a pseudo-terminal, for tests and for trying the bridge
  without hardware (``vibrobot board-emulator``).
"""
