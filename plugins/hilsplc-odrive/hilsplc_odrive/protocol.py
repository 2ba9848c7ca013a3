"""ODrive "CAN simple" (firmware 0.5): frame ids, payload encoding and decoding.

Contract
--------
* An 11-bit id is ``node_id << 5 | cmd_id`` (node 0..0x3F, command 0..0x1F); payloads are
  little-endian. :func:`frame_id` / :func:`split_id` build and split it.
* Encoders (``set_axis_state``, ``controller_mode``, ``set_input_vel``, ``estop``,
  ``clear_errors``) return the payload bytes of one command; the emulator uses
  ``heartbeat`` and ``encoder_estimates``.
* :func:`decode` turns one received payload into a :class:`Heartbeat` or an
  :class:`EncoderEstimates`, returns None for a command this module does not decode, and
  raises :class:`FrameError` for a payload of the wrong length or a non-finite float. It
  never raises anything else, for any ``cmd_id`` and any bytes (the fuzz test holds it to that).
* :func:`axis_error_text` names the common axis error bits (unknown bits in hex).
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

HEARTBEAT = 0x001
ESTOP = 0x002
SET_AXIS_STATE = 0x007
ENCODER_ESTIMATES = 0x009
SET_CONTROLLER_MODE = 0x00B
SET_INPUT_VEL = 0x00D
CLEAR_ERRORS = 0x018

MAX_NODE = 0x3F

STATE_IDLE = 1
STATE_CLOSED_LOOP = 8
AXIS_STATES = {
    0: "UNDEFINED", 1: "IDLE", 2: "STARTUP_SEQUENCE", 3: "FULL_CALIBRATION_SEQUENCE",
    4: "MOTOR_CALIBRATION", 6: "ENCODER_INDEX_SEARCH", 7: "ENCODER_OFFSET_CALIBRATION",
    8: "CLOSED_LOOP_CONTROL", 9: "LOCKIN_SPIN", 10: "ENCODER_DIR_FIND", 11: "HOMING",
    12: "ENCODER_HALL_POLARITY_CALIBRATION", 13: "ENCODER_HALL_PHASE_CALIBRATION",
}

CONTROL_VELOCITY = 2
INPUT_PASSTHROUGH = 1
INPUT_VEL_RAMP = 2

AXIS_ERRORS = {
    0x00000001: "INVALID_STATE",
    0x00000040: "MOTOR_FAILED",
    0x00000080: "SENSORLESS_ESTIMATOR_FAILED",
    0x00000100: "ENCODER_FAILED",
    0x00000200: "CONTROLLER_FAILED",
    0x00000800: "WATCHDOG_TIMER_EXPIRED",
    0x00001000: "MIN_ENDSTOP_PRESSED",
    0x00002000: "MAX_ENDSTOP_PRESSED",
    0x00004000: "ESTOP_REQUESTED",
    0x00020000: "HOMING_WITHOUT_ENDSTOP",
    0x00040000: "OVER_TEMP",
    0x00080000: "UNKNOWN_POSITION",
}
"""The axis error bits of ODrive firmware 0.5 (``AxisError``)."""

_HB = struct.Struct("<IBBB")
_FF = struct.Struct("<ff")
_I = struct.Struct("<I")
_II = struct.Struct("<II")


class FrameError(ValueError):
    """A payload that cannot be what its command id says (wrong length, non-finite value)."""


class Heartbeat(NamedTuple):
    axis_error: int
    axis_state: int
    procedure_result: int
    trajectory_done: bool


class EncoderEstimates(NamedTuple):
    pos: float
    """[rev] of the motor."""
    vel: float
    """[rev/s] of the motor."""


def frame_id(node_id: int, cmd_id: int) -> int:
    """The 11-bit arbitration id of ``cmd_id`` for ``node_id``."""
    if not 0 <= node_id <= MAX_NODE or not 0 <= cmd_id <= 0x1F:
        raise ValueError(f"node {node_id} / command {cmd_id} out of range (node 0..0x3F, command 0..0x1F)")
    return node_id << 5 | cmd_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """``(node_id, cmd_id)`` of an 11-bit id."""
    return (arbitration_id >> 5) & MAX_NODE, arbitration_id & 0x1F


def set_axis_state(state: int) -> bytes:
    return _I.pack(state)


def controller_mode(control_mode: int, input_mode: int) -> bytes:
    return _II.pack(control_mode, input_mode)


def set_input_vel(vel: float, torque_ff: float = 0.0) -> bytes:
    """[rev/s], [N m]."""
    return _FF.pack(vel, torque_ff)


def pack_input_vel(buf: bytearray, vel: float, torque_ff: float = 0.0) -> None:
    """:func:`set_input_vel` into an 8-byte ``buf`` (the per-scan path: no allocation)."""
    _FF.pack_into(buf, 0, vel, torque_ff)


def estop() -> bytes:
    return b""


def clear_errors() -> bytes:
    return b""


def heartbeat(axis_error: int, axis_state: int, procedure_result: int = 0, trajectory_done: bool = True) -> bytes:
    return _HB.pack(axis_error, axis_state, procedure_result, 1 if trajectory_done else 0) + b"\x00"


def encoder_estimates(pos: float, vel: float) -> bytes:
    return _FF.pack(pos, vel)


def decode(cmd_id: int, data: bytes | bytearray) -> Heartbeat | EncoderEstimates | None:
    """Decode a received payload; see the module docstring."""
    if cmd_id == HEARTBEAT:
        if not 7 <= len(data) <= 8:
            raise FrameError(f"heartbeat of {len(data)} bytes (expected 7 or 8)")
        err, state, result, flags = _HB.unpack_from(data)
        return Heartbeat(err, state, result, bool(flags & 1))
    if cmd_id == ENCODER_ESTIMATES:
        if len(data) != 8:
            raise FrameError(f"encoder estimates of {len(data)} bytes (expected 8)")
        pos, vel = _FF.unpack_from(data)
        if not (math.isfinite(pos) and math.isfinite(vel)):
            raise FrameError("encoder estimates not finite")
        return EncoderEstimates(pos, vel)
    return None


def axis_error_text(bits: int) -> str:
    """``"MOTOR_FAILED | OVER_TEMP"``, with unknown bits in hex; ``"none"`` for 0."""
    if not bits:
        return "none"
    names = [name for bit, name in AXIS_ERRORS.items() if bits & bit]
    rest = bits & ~sum(AXIS_ERRORS)
    if rest:
        names.append(f"0x{rest:X}")
    return " | ".join(names)


def state_text(state: int) -> str:
    return f"{AXIS_STATES.get(state, 'UNKNOWN')} ({state})"
