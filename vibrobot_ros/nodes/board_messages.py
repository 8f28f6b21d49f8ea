"""
The motor board's messages and the board's own classes: conversion both ways, checks.

One implementation for every node that talks to a board: the driver (checks
and forwards), the simulator (its simulated board), the hardware bridge (the
serial board) and the planner (programs out, status in).  Kilted's generated
messages skip field checks unless ``ROS_PYTHON_CHECK_FIELDS=1``, so a
received message is checked here field by field; a failed check is a reason
in words naming the field.
"""

from .common import decode_message, seconds_of, stamp_from_seconds
from ..board.program import Block, MAX_BLOCKS, Program
from ..board.status import BoardStatus

__all__ = [
    'block_to_msg', 'decode_program', 'program_from_msg', 'program_to_msg', 'status_from_msg',
    'status_to_msg',
]


def _message_types():
    from vibrobot_interfaces.msg import BoardStatus as BoardStatusMsg
    from vibrobot_interfaces.msg import MotorBlock, StepProgram
    return BoardStatusMsg, MotorBlock, StepProgram


def block_to_msg(block):
    """Return a ``vibrobot_interfaces/MotorBlock`` of a :class:`~vibrobot_ros.board.Block`."""
    _, MotorBlock, _ = _message_types()
    return MotorBlock(block_id=int(block.block_id), omega=[float(w) for w in block.omega],
                      revolutions=int(block.revolutions), stop_phase=float(block.stop_phase))


def program_to_msg(program, append=False, stamp_s=None):
    """Return a ``vibrobot_interfaces/StepProgram`` of a :class:`~vibrobot_ros.board.Program`."""
    _, _, StepProgram = _message_types()
    msg = StepProgram(program_id=int(program.program_id), append=bool(append),
                      blocks=[block_to_msg(b) for b in program.blocks])
    if stamp_s is not None:
        msg.header.stamp = stamp_from_seconds(stamp_s)
    return msg


def program_from_msg(msg):
    """
    Check a received ``StepProgram``; return ``(program, append, '')`` or ``(None, None, reason)``.

    Every field is checked (numbers, lengths, finite values, ranges; see
    :class:`~vibrobot_ros.board.program.Block`); the reason names the block
    and the field.  Speed limits are the board's (and the driver's) to check.
    """
    try:
        blocks_msg = list(msg.blocks)
    except TypeError:
        return None, None, f"field 'blocks' must be a list of MotorBlock, got {msg.blocks!r}"
    if len(blocks_msg) > MAX_BLOCKS:
        return None, None, f"field 'blocks' holds {len(blocks_msg)} blocks; at most {MAX_BLOCKS}"
    append = msg.append
    if not isinstance(append, bool):
        return None, None, f"field 'append' must be a bool, got {append!r}"
    blocks = []
    for k, b in enumerate(blocks_msg):
        try:
            omega = list(b.omega)
        except TypeError:
            return None, None, f'blocks[{k}].omega must be 3 numbers (D, E, F)'
        try:   # omega is unbounded (float64[]): Block refuses any length but 3, by name
            blocks.append(Block(tuple(omega), b.revolutions, b.stop_phase, b.block_id))
        except (TypeError, ValueError) as exc:
            return None, None, f'blocks[{k}]: {exc}'
    try:
        program = Program(tuple(blocks), msg.program_id)
    except (TypeError, ValueError) as exc:
        return None, None, str(exc)
    return program, append, ''


def decode_program(data):
    """
    Decode serialized StepProgram bytes; return ``(msg, '')`` or ``(None, reason)``.

    Nodes subscribe raw and decode here (:func:`~.common.decode_message`), so
    that bytes which do not convert are refused with a reason instead of
    raising inside the executor.
    """
    _, _, StepProgram = _message_types()
    return decode_message(data, StepProgram)


def status_to_msg(status, msg=None):
    """Fill (or create) a ``vibrobot_interfaces/BoardStatus`` from a :class:`BoardStatus`."""
    BoardStatusMsg, _, _ = _message_types()
    if msg is None:
        msg = BoardStatusMsg()
    msg.header.stamp = stamp_from_seconds(status.t)
    msg.state = int(status.state)
    msg.fault = int(status.fault)
    msg.event = int(status.event)
    msg.program_id = int(status.program_id)
    msg.block_index = int(status.block_index)
    msg.block_id = int(status.block_id)
    msg.blocks_done = int(status.blocks_done)
    msg.blocks_total = int(status.blocks_total)
    msg.revolutions = float(status.revolutions)
    msg.speed = [float(v) for v in status.speed]
    msg.setpoint = [float(v) for v in status.setpoint]
    msg.voltage = [float(v) for v in status.voltage]
    msg.phase_error = [float(v) for v in status.phase_error]
    msg.message = str(status.message)
    return msg


def status_from_msg(msg):
    """Return the :class:`BoardStatus` of a received ``BoardStatus`` message."""
    return BoardStatus(
        t=seconds_of(msg.header.stamp), state=int(msg.state), fault=int(msg.fault),
        event=int(msg.event),
        program_id=int(msg.program_id), block_index=int(msg.block_index),
        block_id=int(msg.block_id), blocks_done=int(msg.blocks_done),
        blocks_total=int(msg.blocks_total), revolutions=float(msg.revolutions),
        speed=tuple(msg.speed), setpoint=tuple(msg.setpoint), voltage=tuple(msg.voltage),
        phase_error=tuple(msg.phase_error), message=str(msg.message))
