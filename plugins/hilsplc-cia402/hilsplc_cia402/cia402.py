"""CiA 402 / CiA 301 facts and the frame decoder of ``cia402.drive`` (pure code, no I/O).

Contract
--------
* :func:`state_name` names the CiA 402 state of a statusword (``"OPERATION ENABLED"``, ...;
  ``"UNKNOWN"`` when no pattern matches); :func:`emcy_text` describes an EMCY error code.
* :class:`FrameDecoder` takes every frame of the bus (``feed(can_id, data, now)``, called in the
  notifier thread) and keeps, for one node, the newest TPDO 1 (statusword, velocity actual),
  TPDO 2 (position actual), EMCY (code, error register) and heartbeat (NMT state, arrival time).
  Each is published as one tuple (an atomic attribute store; the scan thread reads without a
  lock). A frame of a known id with the wrong length is counted in ``malformed`` and otherwise
  ignored; frames of other ids are ignored. ``feed`` never raises for any id or payload.
"""
from __future__ import annotations

import struct

# controlwords
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_FAULT_RESET = 0x80

# statusword patterns (mask, value, name), most specific first
STATES = (
    (0x4F, 0x0F, "FAULT REACTION ACTIVE"),
    (0x4F, 0x08, "FAULT"),
    (0x4F, 0x00, "NOT READY TO SWITCH ON"),
    (0x4F, 0x40, "SWITCH ON DISABLED"),
    (0x6F, 0x21, "READY TO SWITCH ON"),
    (0x6F, 0x23, "SWITCHED ON"),
    (0x6F, 0x27, "OPERATION ENABLED"),
    (0x6F, 0x07, "QUICK STOP ACTIVE"),
)
SW_VALUES = {name: value for _, value, name in STATES}

MODES = {"profile_velocity": 3, "cyclic_sync_velocity": 9}
MODE_NAMES = {v: k for k, v in MODES.items()}

NMT_STATES = {0: "INITIALISING", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}
NMT_OPERATIONAL = 5

OBJ_CONTROLWORD = 0x6040
OBJ_STATUSWORD = 0x6041
OBJ_MODE = 0x6060
OBJ_MODE_DISPLAY = 0x6061
OBJ_POSITION = 0x6064
OBJ_VELOCITY = 0x606C
OBJ_TARGET_VELOCITY = 0x60FF
OBJ_ERROR_CODE = 0x603F
OBJ_ABORT_OPTION = 0x6007
OBJ_CONSUMER_HEARTBEAT = 0x1016
OBJ_PRODUCER_HEARTBEAT = 0x1017

ABORT_QUICK_STOP = 3
"""0x6007 value: on a heartbeat (connection) loss, the drive executes a quick stop."""

MASTER_NODE_ID = 0x7F
"""The node id hilsplc's heartbeat is sent as (0x700 + 0x7F), the producer the drives' 0x1016 watches."""

SYNC_ID = 0x080

_EMCY_CODES = {
    0x0000: "no error / error reset", 0x1000: "generic error", 0x2310: "continuous over-current",
    0x2320: "short circuit at outputs", 0x3210: "DC link over-voltage", 0x3220: "DC link under-voltage",
    0x4210: "excess temperature device", 0x5530: "data storage (non-volatile memory) error",
    0x7121: "motor blocked", 0x7305: "incremental sensor 1 fault", 0x8130: "heartbeat or life guard error",
    0x8400: "velocity speed controller (following error)", 0x8611: "following error",
    0xFF00: "device specific",
}
_EMCY_CLASSES = (
    (0xFF00, 0x1000, "generic error"), (0xF000, 0x2000, "current"), (0xF000, 0x3000, "voltage"),
    (0xF000, 0x4000, "temperature"), (0xFF00, 0x5000, "device hardware"), (0xF000, 0x6000, "device software"),
    (0xFF00, 0x7000, "additional modules"), (0xF000, 0x8000, "monitoring"), (0xFF00, 0x9000, "external error"),
    (0xFF00, 0xF000, "additional functions"), (0xFF00, 0xFF00, "device specific"),
)

_TPDO1 = struct.Struct("<Hi")
RPDO1 = _TPDO1
"""RPDO 1 and TPDO 1 layout: a U16 (controlword / statusword) and an I32 (target / actual velocity)."""
_TPDO2 = struct.Struct("<i")
_EMCY = struct.Struct("<HB")


def state_name(statusword: int) -> str:
    """The CiA 402 state a statusword shows."""
    for mask, value, name in STATES:
        if statusword & mask == value:
            return name
    return "UNKNOWN"


def is_fault(statusword: int) -> bool:
    """True in FAULT or FAULT REACTION ACTIVE."""
    return statusword & 0x4F in (0x08, 0x0F)


def emcy_text(code: int) -> str:
    """A short description of an EMCY / 0x603F error code."""
    if code in _EMCY_CODES:
        return _EMCY_CODES[code]
    for mask, value, text in _EMCY_CLASSES:
        if code & mask == value:
            return text
    return "unknown error"


def consumer_heartbeat_entry(producer_id: int, time_ms: int) -> int:
    """The 0x1016 sub-entry value: producer node id in bits 16-23, time [ms] in bits 0-15."""
    return (producer_id & 0x7F) << 16 | (time_ms & 0xFFFF)


class FrameDecoder:
    """The newest TPDO, EMCY and heartbeat values of one node; see the module docstring."""

    def __init__(self, node_id: int):
        self.node_id = node_id
        self.tpdo1_id = 0x180 + node_id
        self.tpdo2_id = 0x280 + node_id
        self.emcy_id = 0x080 + node_id
        self.heartbeat_id = 0x700 + node_id
        self.tpdo1: tuple[int, int, float] | None = None     # statusword, velocity [counts], arrival
        self.tpdo2: tuple[int, float] | None = None          # position [counts], arrival
        self.emcy: tuple[int, int, float] | None = None      # code, error register, arrival (None: none/reset)
        self.emcy_count = 0
        self.heartbeat: tuple[int, float] | None = None      # NMT state, arrival
        self.tpdo1_count = 0
        self.malformed = 0

    def feed(self, can_id: int, data: bytes | bytearray, now: float) -> None:
        """Take one frame (any id, any payload); never raises."""
        n = len(data)
        if can_id == self.tpdo1_id:
            if n < 6:
                self.malformed += 1
                return
            sw, vel = _TPDO1.unpack_from(data)
            self.tpdo1 = (sw, vel, now)
            self.tpdo1_count += 1
        elif can_id == self.tpdo2_id:
            if n < 4:
                self.malformed += 1
                return
            self.tpdo2 = (_TPDO2.unpack_from(data)[0], now)
        elif can_id == self.emcy_id:
            if n != 8:
                self.malformed += 1
                return
            code, register = _EMCY.unpack_from(data)
            self.emcy = None if code == 0 else (code, register, now)
            self.emcy_count += 1
        elif can_id == self.heartbeat_id:
            if n != 1:
                self.malformed += 1
                return
            self.heartbeat = (data[0] & 0x7F, now)
