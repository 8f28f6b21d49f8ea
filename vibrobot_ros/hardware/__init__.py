"""
The motor board of the physical platform: serial protocol, backends, board emulator.

No ROS here (the ROS adapter is :mod:`vibrobot_ros.nodes.hardware_bridge`):

- :mod:`.protocol`: the framed binary protocol of ``docs/hardware_protocol.md``
  (CRC-16/CCITT-FALSE, sequence numbers, versioned messages) and a streaming
  decoder that resynchronises after garbage and counts what it rejects;
- :mod:`.backend`: the backend contract, modelled on ros2_control's
  ``SystemInterface`` life cycle (configure, activate, deactivate, read,
  write, error -> safe state);
- :mod:`.serial_backend`: that contract over a serial port (pyserial);
- :mod:`.motor_bank`: Eq. 11 for the three motors in real time (the
  emulator's motors, and the bridge's speed estimate for a board without
  speed sensing);
- :mod:`.emulator`: a board emulator behind a pseudo-terminal, for tests and
  for trying the bridge without hardware (``vibrobot board-emulator``).
"""
