"""``cia402.drive``: a CANopen CiA 402 velocity drive (carriage or wheel) on a shared ``can.bus``.

Contract
--------
* Ports: reads ``cmd`` (m/s for ``quantity: linear``, rad/s for ``angular``); writes ``vel``
  (same unit), ``pos`` (m or rad) and ``statusword`` (as a float). Units: motor rev/s =
  ``cmd / lead`` (linear) or ``cmd * gear_ratio / 2 pi`` (angular); one unit of 0x60FF/0x606C is
  ``velocity_unit`` motor rev/s (null: one encoder count/s); 0x6064 is in encoder counts
  (``counts_per_rev`` per motor rev).
* ``link()`` resolves ``bus`` to a ``can.bus`` device (``Component.resource``: a ``StationError``
  naming the key otherwise) and takes the drive's place in its per-scan transmit queue.
* ``configure()`` (no motion): the bus's shared canopen Network (:mod:`hilsplc_cia402.share`),
  ``add_node(node_id, eds)`` as a ``BaseNode402``, NMT PRE-OPERATIONAL, the PDO mapping by SDO
  (RPDO 1 = controlword + target velocity, asynchronous; TPDO 1 = statusword + velocity actual,
  TPDO 2 = position actual, both on every SYNC), the producer heartbeat 0x1017 = ``heartbeat``,
  the identity 0x1018 for ``info()``. A drive that does not answer, or refuses a write, is a
  ``DeviceError`` naming the node, the object and the SDO abort.
* ``activate()``: a drive in FAULT is reset (``fault_reset: true``) or refused with how to reset
  it; NMT OPERATIONAL; mode 0x6060 written and read back from 0x6061 (``mode not accepted``
  otherwise); target 0; abort-connection option 0x6007 = quick stop; the watchdog armed before
  any enable (:meth:`Cia402Drive._arm_watchdog`): hilsplc's heartbeat running, consumer heartbeat
  0x1016 = ``consumer_heartbeat`` written, then one heartbeat sent and confirmed, which arms it (the
  shared end-of-scan keeps sending it); then shutdown -> switch on -> enable operation, each
  verified from the statusword (``refused to enable`` names the state reached). Every wait is
  bounded by ``timeout``.
* ``read(t)`` never blocks: FAULT on an EMCY (code and text), a statusword in FAULT / FAULT
  REACTION (with 0x603F's text when an EMCY gave it), a drive that left OPERATION ENABLED
  (names the state), a drive heartbeat older than ``watchdog`` or an NMT state that is not
  OPERATIONAL; then it writes vel, pos, statusword from the newest TPDOs (none yet since
  ``activate()``: the image keeps the values activate read by SDO) and returns STALE when the
  newest TPDO 1 is more than ``max_missed_syncs`` SYNCs old (or none came yet), OK otherwise. A
  stale TPDO's statusword is still checked as above. Malformed frames are ``malformed_frame``
  warnings.
* ``write(t)``: RPDO 1 with controlword = enable operation and the target in drive units (clipped
  to int32), packed into its one preallocated frame and queued on the bus (``Sender.queue``: no
  allocation, no I/O); the bus's end-of-scan sends the queued RPDOs, then the SYNC (one per scan
  for all drives of the bus). An RPDO whose send failed (the bus's ``bus_error`` warning) is also
  a ``send_failed`` warning of the drive, counted in its next ``write``.
* ``safe()``: RPDO quick stop (0x02) with target 0, then by SDO quick stop, target 0, disable
  voltage (0x00); each SDO bounded (``sdo_timeout``). Done only when the drive answered the quick
  stop or the disable voltage SDO; else (or a node never attached) a
  :class:`hilsplc.NotConfirmedError`. ``safe_open()`` only attaches the node to
  the network (no mapping, no identity): a drive in fault still gets its stop.
  ``deactivate()`` disarms the consumer heartbeat. ``close()`` removes the listener.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.profiles.p402 import BaseNode402

from hilsplc import DeviceError, NotConfirmedError, Param, Ports, StationError, Status
from hilsplc.ports import Claim
from hilsplc_can import BUS_PARAM, CanDevice

from . import cia402 as c
from .share import BusShare, share_of

SDO_TIMEOUT = 0.3
"""Seconds an SDO request waits for the drive's answer, by default (canopen's; ``sdo_timeout``)."""
INT32 = (-(2**31), 2**31 - 1)
COB_IDS = ((0x080, "EMCY"), (0x180, "TPDO1"), (0x200, "RPDO1"), (0x280, "TPDO2"), (0x300, "RPDO2"),
           (0x380, "TPDO3"), (0x400, "RPDO3"), (0x480, "TPDO4"), (0x500, "RPDO4"), (0x580, "SDO response"),
           (0x600, "SDO request"), (0x700, "heartbeat"))
"""CiA 301's predefined connection set: COB-ID = base + node id (the ids a drive's node uses)."""
DEFAULT_EDS = Path(__file__).with_name("data") / "cia402-generic.eds"


class SdoFailure(Exception):
    """An SDO transfer failed; the message names the object."""


class Cia402Drive(CanDevice):
    """A CiA 402 drive in velocity mode; see the module docstring."""

    TYPE = "cia402.drive"
    SAFE_TIMEOUT = 4.0
    PARAMS = (
        BUS_PARAM,
        Param("node_id", "int", minimum=1, maximum=127, doc="the drive's CANopen node id"),
        Param("eds", "str", None, nullable=True,
              doc="EDS/DCF file of the drive, relative to the station file (null: the plugin's generic CiA 402 EDS)"),
        Param("mode", "choice", "profile_velocity", choices=tuple(c.MODES),
              doc="mode of operation: profile_velocity (3) or cyclic_sync_velocity (9)"),
        Param("quantity", "choice", "angular", choices=("linear", "angular"),
              doc="linear: cmd/vel in m/s and pos in m (a ball screw of lead); angular: rad/s and rad"),
        Param("lead", "float", None, unit="m", minimum=0.0, exclusive_minimum=True, nullable=True,
              doc="ball-screw lead [m per motor rev] (quantity: linear)"),
        Param("gear_ratio", "float", 1.0, minimum=0.0, exclusive_minimum=True,
              doc="motor revs per output rev (quantity: angular)"),
        Param("counts_per_rev", "int", 4096, minimum=1, doc="encoder counts per motor rev (0x6064)"),
        Param("velocity_unit", "float", None, minimum=0.0, exclusive_minimum=True, nullable=True,
              doc="motor rev/s that one unit of 0x60FF/0x606C means (null: one encoder count/s)"),
        Param("heartbeat", "float", 0.05, unit="s", minimum=0.001, maximum=65.535,
              doc="the drive's producer heartbeat period (0x1017)"),
        Param("consumer_heartbeat", "float", 0.3, unit="s", minimum=0.001, maximum=65.535,
              doc="the drive's own watchdog on hilsplc's heartbeat (0x1016); it quick-stops after it (0x6007)"),
        Param("watchdog", "float", 0.2, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="FAULT when the drive's heartbeat is older than this"),
        Param("max_missed_syncs", "int", 3, minimum=1, doc="STALE when no TPDO came for this many SYNCs"),
        Param("fault_reset", "bool", False, doc="at activate, reset a drive in FAULT (else: refuse to start)"),
        Param("timeout", "float", 1.0, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="wait for each state change of the enable sequence and the mode read-back"),
        Param("sdo_timeout", "float", SDO_TIMEOUT, unit="s", minimum=0.001, maximum=5.0,
              doc="wait for the drive's answer to each SDO request (one try); raise it for a slow "
                  "gateway or a drive emulated on a busy host"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Any):
        """Keep the parameters; open nothing."""
        super().__init__(name, params, ctx)
        p = self.params
        if p["quantity"] == "linear" and p["lead"] is None:
            raise StationError("quantity: linear needs lead (the ball-screw lead, m per motor rev)",
                               key=f"devices.{name}.lead")
        self.node_id: int = p["node_id"]
        rev_per_unit = p["velocity_unit"] if p["velocity_unit"] is not None else 1.0 / p["counts_per_rev"]
        out_per_rev = p["lead"] if p["quantity"] == "linear" else 2.0 * math.pi / p["gear_ratio"]
        self._vel_scale = rev_per_unit * out_per_rev                 # output unit per drive velocity unit
        self._pos_scale = out_per_rev / p["counts_per_rev"]          # output unit per count
        self.share: BusShare | None = None
        self.node: BaseNode402 | None = None
        self.decoder = c.FrameDecoder(self.node_id)
        self.identity: dict[str, int] = {}
        self._listener_on = False
        self._sync_at_tpdo = 0
        self._tpdo_seen = -1
        self._malformed_seen = 0
        self._armed = False
        self._slots = (0, 0, 0, 0)
        self._rpdo = can.Message(arbitration_id=0x200 + self.node_id, data=bytes(6), is_extended_id=False)

    def ports(self) -> Ports:
        unit = "m/s" if self.params["quantity"] == "linear" else "rad/s"
        pos = "m" if self.params["quantity"] == "linear" else "rad"
        return Ports({"cmd": unit}, {"vel": unit, "pos": pos, "statusword": "1"})

    def on_bind(self) -> None:
        s = self.slot
        self._slots = (s["cmd"], s["vel"], s["pos"], s["statusword"])

    def claims(self) -> list[Claim]:
        """The node id and the CAN ids of CiA 301's predefined connection set for it; NMT, SYNC and hilsplc's
        heartbeat are shared by the CANopen drives of the bus."""
        n, bus = self.node_id, self.params["bus"]
        out = [Claim(("canopen-node", bus, n), f"CANopen node id {n} on bus {bus}")]
        for base, name in COB_IDS:
            out.append(self.id_claim(base + n, f"{name} of CANopen node {n}"))
        out += [self.id_claim(0x000, "CANopen NMT", shared="canopen"),
                self.id_claim(c.SYNC_ID, "CANopen SYNC", shared="canopen"),
                self.id_claim(0x700 + c.MASTER_NODE_ID, "hilsplc's CANopen heartbeat", shared="canopen")]
        return out

    # ---------------------------------------------------------------- configure

    def _eds_path(self) -> str:
        eds = self.params["eds"]
        if eds is None:
            return str(DEFAULT_EDS)
        path = Path(eds)
        if not path.is_absolute():
            path = Path(self.ctx.station_dir) / path
        if not path.is_file():
            raise DeviceError(self.name, f"eds {eds!r}: no such file ({path})")
        return str(path)

    def _attach(self) -> BaseNode402:
        """The node on the bus's shared network, listening; no SDO yet."""
        if self.can is None:
            self.link()
        assert self.can is not None
        if self.can.bus is None:
            raise DeviceError(self.name, f"bus {self.params['bus']!r} is not open")
        self.share = share_of(self.can)
        network = self.share.network
        if self.node_id in network:
            raise DeviceError(self.name, f"node {self.node_id} is already used by another drive on bus "
                                         f"{self.params['bus']!r}")
        try:
            node = BaseNode402(self.node_id, self._eds_path())
        except (OSError, ValueError, KeyError) as exc:
            raise DeviceError(self.name, f"cannot read eds: {type(exc).__name__}: {exc}") from None
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = float(self.params["sdo_timeout"])
        node.sdo.MAX_RETRIES = 1                 # one try (0 would retry forever in canopen 2.4.1)
        self.node = node
        if not self._listener_on:
            self.can.add_listener(self._on_frame)
            self._listener_on = True
        return node

    def _on_frame(self, msg: can.Message) -> None:
        self.decoder.feed(msg.arbitration_id, msg.data, time.monotonic())

    def _sdo_write(self, index: int, sub: int | None, value: int, what: str) -> None:
        assert self.node is not None
        try:
            var = self.node.sdo[index] if sub is None else self.node.sdo[index][sub]
            var.raw = value
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError, can.CanError, OSError, KeyError) as exc:
            where = f"0x{index:04X}" + ("" if sub is None else f":{sub}")
            raise SdoFailure(f"node {self.node_id}: writing {what} ({where} = {value}) failed: {exc}") from None

    def _sdo_read(self, index: int, sub: int | None, what: str) -> int:
        assert self.node is not None
        try:
            var = self.node.sdo[index] if sub is None else self.node.sdo[index][sub]
            return int(var.raw)
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError, can.CanError, OSError, KeyError) as exc:
            where = f"0x{index:04X}" + ("" if sub is None else f":{sub}")
            raise SdoFailure(f"node {self.node_id}: reading {what} ({where}) failed: {exc}") from None

    def on_configure(self) -> None:
        """Node, PRE-OPERATIONAL, PDO mapping, producer heartbeat, identity; no motion."""
        node = self._attach()
        try:
            node.nmt.state = "PRE-OPERATIONAL"
            self.identity = {"vendor_id": self._sdo_read(0x1018, 1, "the vendor id"),
                             "product_code": self._sdo_read(0x1018, 2, "the product code"),
                             "revision": self._sdo_read(0x1018, 3, "the revision"),
                             "serial": self._sdo_read(0x1018, 4, "the serial number")}
            self._map_pdos()
            self._sdo_write(c.OBJ_PRODUCER_HEARTBEAT, None, round(self.params["heartbeat"] * 1000),
                            "the producer heartbeat")
        except SdoFailure as exc:
            raise DeviceError(self.name, f"{exc} (drive off, wrong node_id or bit rate?)") from None
        except (can.CanError, OSError) as exc:
            raise DeviceError(self.name, f"node {self.node_id}: CAN error at configure: {exc}") from None

    def _map_pdos(self) -> None:
        n = self.node_id
        specs = (  # (com index, map index, cob id, transmission type, objects)
            (0x1400, 0x1600, 0x200 + n, 255, ((c.OBJ_CONTROLWORD, 16), (c.OBJ_TARGET_VELOCITY, 32))),
            (0x1800, 0x1A00, 0x180 + n, 1, ((c.OBJ_STATUSWORD, 16), (c.OBJ_VELOCITY, 32))),
            (0x1801, 0x1A01, 0x280 + n, 1, ((c.OBJ_POSITION, 32),)),
        )
        for com, mapping, cob, trans, objects in specs:
            what = f"the PDO mapping {mapping:04X}h"
            self._sdo_write(com, 1, cob | 0x8000_0000, what)                # disable while mapping
            self._sdo_write(com, 2, trans, what)
            self._sdo_write(mapping, 0, 0, what)
            for k, (index, bits) in enumerate(objects, 1):
                self._sdo_write(mapping, k, index << 16 | bits, what)
            self._sdo_write(mapping, 0, len(objects), what)
            self._sdo_write(com, 1, cob, what)

    def on_safe_open(self) -> None:
        """Attach the node to the network only (``hilsplc safe``): no mapping, no identity."""
        self._attach()

    # ---------------------------------------------------------------- activate

    def _wait_state(self, wanted: str, step: str) -> int:
        deadline = time.monotonic() + self.params["timeout"]
        while True:
            sw = self._sdo_read(c.OBJ_STATUSWORD, None, "the statusword")
            if c.state_name(sw) == wanted:
                return sw
            if c.is_fault(sw) or time.monotonic() >= deadline:
                raise DeviceError(self.name, f"node {self.node_id} refused to enable: after {step} the statusword "
                                             f"is 0x{sw:04X} ({c.state_name(sw)}), expected {wanted}"
                                             f"{self._error_code_text(sw)}")
            time.sleep(0.005)

    def _error_code_text(self, sw: int) -> str:
        if not c.is_fault(sw):
            return ""
        try:
            code = self._sdo_read(c.OBJ_ERROR_CODE, None, "the error code")
        except SdoFailure:
            return ""
        return f"; error code 0x{code:04X} ({c.emcy_text(code)})"

    def on_activate(self) -> None:
        """Fault check/reset, OPERATIONAL, mode read back, watchdogs armed, enable sequence."""
        assert self.node is not None and self.share is not None
        p = self.params
        try:
            sw = self._sdo_read(c.OBJ_STATUSWORD, None, "the statusword")
            if c.is_fault(sw):
                text = self._error_code_text(sw)
                if not p["fault_reset"]:
                    raise DeviceError(self.name, f"node {self.node_id} is in FAULT (statusword 0x{sw:04X}{text}); "
                                                 f"reset it with fault_reset: true or python -m hilsplc_cia402.reset "
                                                 f"STATION {self.name}")
                self.fault_reset()
            self.node.nmt.state = "OPERATIONAL"
            self._sdo_write(c.OBJ_TARGET_VELOCITY, None, 0, "the target velocity")
            mode = c.MODES[p["mode"]]
            self._sdo_write(c.OBJ_MODE, None, mode, "the mode of operation")
            deadline = time.monotonic() + p["timeout"]
            while (shown := self._sdo_read(c.OBJ_MODE_DISPLAY, None, "the mode display")) != mode:
                if time.monotonic() >= deadline:
                    raise DeviceError(self.name, f"node {self.node_id}: mode not accepted: asked {mode} ({p['mode']}), "
                                                 f"0x6061 shows {shown} ({c.MODE_NAMES.get(shown, 'unknown')})")
                time.sleep(0.005)
            self._sdo_write(c.OBJ_ABORT_OPTION, None, c.ABORT_QUICK_STOP, "the abort connection option")
            self._arm_watchdog()
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_SHUTDOWN, "shutdown")
            self._wait_state("READY TO SWITCH ON", "shutdown (0x06)")
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_SWITCH_ON, "switch on")
            self._wait_state("SWITCHED ON", "switch on (0x07)")
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_ENABLE_OPERATION, "enable operation")
            sw = self._wait_state("OPERATION ENABLED", "enable operation (0x0F)")
            # the actual values now, by SDO: the first scan's read is STALE until the first TPDO answers
            # the first SYNC, and holds these (never the image's initial 0 for the position)
            vel = self._sdo_read(c.OBJ_VELOCITY, None, "the velocity actual")
            pos = self._sdo_read(c.OBJ_POSITION, None, "the position actual")
        except SdoFailure as exc:
            raise DeviceError(self.name, str(exc)) from None
        _, s_vel, s_pos, s_sw = self._slots
        img = self.image
        img[s_vel], img[s_pos], img[s_sw] = vel * self._vel_scale, pos * self._pos_scale, float(sw)
        self._send_rpdo(c.CW_ENABLE_OPERATION, 0)
        self._wait_operational_heartbeat()
        self.decoder.emcy = None
        self.decoder.tpdo1 = self.decoder.tpdo2 = None  # a TPDO of an earlier activation is older than the SDO values
        self._sync_at_tpdo = self.share.syncs
        self._tpdo_seen = self.decoder.tpdo1_count

    def _arm_watchdog(self) -> None:
        """Arm the drive's consumer heartbeat (0x1016) on a heartbeat that is already running, so that the
        drive is never enabled with its watchdog written but not armed.

        CiA 301: a consumer heartbeat arms on the first heartbeat it receives after it is written. So:
        hilsplc's heartbeat producer runs first (the bridge, a periodic task until scan 1), then 0x1016 is
        written (confirmed by the SDO answer), then one heartbeat is sent and confirmed (the adapter
        acknowledged it: :meth:`hilsplc_can.CanBus.send_confirmed`). The drive handles frames in bus order,
        so the enable sequence's SDOs that follow, each answered, come after the drive received that
        heartbeat: when it is enabled its watchdog is armed and running, and it quick-stops if the
        heartbeats stop (a SIGKILL at any moment from here on). A heartbeat that cannot be confirmed is a
        DeviceError: the drive is not enabled."""
        assert self.share is not None and self.can is not None
        p = self.params
        consumer_ms = round(p["consumer_heartbeat"] * 1000)
        self.share.want_heartbeat(min(p["consumer_heartbeat"] / 3.0, p["heartbeat"]))
        self.share.bridge_heartbeat()
        self._sdo_write(c.OBJ_CONSUMER_HEARTBEAT, 1, c.consumer_heartbeat_entry(c.MASTER_NODE_ID, consumer_ms),
                        "the consumer heartbeat")
        self._armed = True
        why = self.share.send_heartbeat_confirmed()
        if why:
            raise DeviceError(self.name, f"node {self.node_id}: the consumer heartbeat 0x1016 was written but the "
                                         f"heartbeat that arms it was not sent ({why}): the drive is not enabled")

    def _wait_operational_heartbeat(self) -> None:
        """Wait (bounded) for a heartbeat of the drive that shows OPERATIONAL."""
        wait = max(self.params["timeout"], 3.0 * self.params["heartbeat"])
        deadline = time.monotonic() + wait
        since = time.monotonic()
        while True:
            hb = self.decoder.heartbeat
            if hb is not None and hb[1] >= since and hb[0] == c.NMT_OPERATIONAL:
                return
            if time.monotonic() >= deadline:
                seen = "none came" if hb is None else f"the last shows {c.NMT_STATES.get(hb[0], hb[0])}"
                raise DeviceError(self.name, f"node {self.node_id}: no OPERATIONAL heartbeat within {wait:g} s "
                                             f"({seen}; producer heartbeat 0x1017 = "
                                             f"{round(self.params['heartbeat'] * 1000)} ms)")
            time.sleep(0.002)

    def fault_reset(self) -> None:
        """Reset a drive in FAULT (controlword 0x00 then a rising edge of bit 7); DeviceError if it stays."""
        try:
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_DISABLE_VOLTAGE, "disable voltage")
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_FAULT_RESET, "fault reset")
            deadline = time.monotonic() + self.params["timeout"]
            while c.is_fault(sw := self._sdo_read(c.OBJ_STATUSWORD, None, "the statusword")):
                if time.monotonic() >= deadline:
                    raise DeviceError(self.name, f"node {self.node_id}: the fault reset did not clear the fault "
                                                 f"(statusword 0x{sw:04X}{self._error_code_text(sw)})")
                time.sleep(0.005)
            self._sdo_write(c.OBJ_CONTROLWORD, None, c.CW_DISABLE_VOLTAGE, "disable voltage")
        except SdoFailure as exc:
            raise DeviceError(self.name, str(exc)) from None
        self.log.info("node %d: fault reset", self.node_id)

    # ---------------------------------------------------------------- per scan

    def read(self, t: float) -> Status:
        d = self.decoder
        assert self.share is not None
        if d.malformed != self._malformed_seen:
            self._malformed_seen = d.malformed
            self.warn("malformed_frame", "a TPDO, EMCY or heartbeat frame of the wrong length")
        emcy = d.emcy
        if emcy is not None:
            self.fault_reason = (f"node {self.node_id}: EMCY 0x{emcy[0]:04X} ({c.emcy_text(emcy[0])}), "
                                 f"error register 0x{emcy[1]:02X}")
            return Status.FAULT
        now = time.monotonic()
        hb = d.heartbeat
        if hb is None or now - hb[1] > self.params["watchdog"]:
            age = "never came" if hb is None else f"is {now - hb[1]:.3f} s old"
            self.fault_reason = (f"node {self.node_id}: the drive's heartbeat {age} "
                                 f"(watchdog {self.params['watchdog']:g} s)")
            return Status.FAULT
        if hb[0] != c.NMT_OPERATIONAL:
            self.fault_reason = (f"node {self.node_id} left OPERATIONAL: NMT state "
                                 f"{c.NMT_STATES.get(hb[0], hb[0])}")
            return Status.FAULT
        tp = d.tpdo1
        if d.tpdo1_count != self._tpdo_seen:
            self._tpdo_seen = d.tpdo1_count
            self._sync_at_tpdo = self.share.syncs
        if tp is None:  # none since activate: the image holds the actual values activate() read by SDO
            self.stale_reason = f"node {self.node_id}: no TPDO for {self.share.syncs - self._sync_at_tpdo} SYNCs"
            return Status.STALE
        sw, vel, _ = tp
        if c.is_fault(sw):
            self.fault_reason = f"node {self.node_id}: statusword 0x{sw:04X} ({c.state_name(sw)})"
            return Status.FAULT
        if sw & 0x6F != 0x27:
            self.fault_reason = (f"node {self.node_id} left OPERATION ENABLED: statusword 0x{sw:04X} "
                                 f"({c.state_name(sw)})")
            return Status.FAULT
        img = self.image
        _, s_vel, s_pos, s_sw = self._slots
        img[s_vel] = vel * self._vel_scale
        tp2 = d.tpdo2
        if tp2 is not None:
            img[s_pos] = tp2[0] * self._pos_scale
        img[s_sw] = float(sw)
        if self.share.syncs - self._sync_at_tpdo > self.params["max_missed_syncs"]:  # held: the newest TPDO
            self.stale_reason = f"node {self.node_id}: no TPDO for {self.share.syncs - self._sync_at_tpdo} SYNCs"
            return Status.STALE
        return Status.OK

    def write(self, t: float) -> Status:
        tx = self.tx  # set by link(), which configure() needs
        if tx.failed != tx.reported:
            tx.report(self)
        cmd = self.image[self._slots[0]]
        if not math.isfinite(cmd):
            self.fault_reason = f"node {self.node_id}: non-finite velocity command {cmd!r}"
            return Status.FAULT
        target = min(max(round(cmd / self._vel_scale), INT32[0]), INT32[1])
        c.RPDO1.pack_into(self._rpdo.data, 0, c.CW_ENABLE_OPERATION, target)
        tx.queue(self._rpdo)       # sent by the bus's end of scan, before the SYNC
        return Status.OK

    def _send_rpdo(self, controlword: int, target: int) -> bool:
        """RPDO 1 now, off the scan path (activate, safe): the preallocated message, packed in place."""
        assert self.can is not None
        c.RPDO1.pack_into(self._rpdo.data, 0, controlword & 0xFFFF, target)
        return self.can.send(self._rpdo)

    # ---------------------------------------------------------------- stopping

    def on_safe(self) -> None:
        """Quick stop by RPDO, then by SDO quick stop, target 0, disable voltage; bounded. Confirmed when the
        drive answered the SDO quick stop or the disable voltage; else a NotConfirmedError."""
        if self.can is None or self.node is None:
            raise NotConfirmedError(self.name, f"node {self.node_id}: no stop was sent: the node is not attached "
                                               f"to bus {self.params['bus']!r} (its configure failed)")
        self._send_rpdo(c.CW_QUICK_STOP, 0)
        errors = []
        stopped = False  # the drive answered the quick stop or the disable voltage
        for index, value, what in ((c.OBJ_CONTROLWORD, c.CW_QUICK_STOP, "quick stop"),
                                   (c.OBJ_TARGET_VELOCITY, 0, "target 0"),
                                   (c.OBJ_CONTROLWORD, c.CW_DISABLE_VOLTAGE, "disable voltage")):
            try:
                self._sdo_write(index, None, value, what)
                stopped = stopped or index == c.OBJ_CONTROLWORD
            except SdoFailure as exc:
                errors.append(str(exc))
        if self.share is not None:
            self.share.stop_bridge()
        if not stopped:
            raise NotConfirmedError(self.name, "the stop was sent by RPDO but the drive confirmed neither quick "
                                               f"stop nor disable voltage: {errors[0]}")

    def on_deactivate(self) -> None:
        """Disarm the consumer heartbeat (0x1016)."""
        if self._armed:
            self._armed = False
            try:
                self._sdo_write(c.OBJ_CONSUMER_HEARTBEAT, 1, 0, "the consumer heartbeat (disarm)")
            except SdoFailure as exc:
                raise DeviceError(self.name, str(exc)) from None

    def on_close(self) -> None:
        if self.can is not None and self._listener_on:
            self.can.remove_listener(self._on_frame)
            self._listener_on = False
        if self.share is not None and self.node is not None and self.node_id in self.share.network:
            del self.share.network[self.node_id]
        self.node = None

    def info(self) -> Mapping[str, Any]:
        p = self.params
        return {"node_id": self.node_id, "mode": p["mode"], **self.identity,
                "hardware_watchdog": f"heartbeat consumer {round(p['consumer_heartbeat'] * 1000)} ms, "
                                     f"then quick stop (0x6007 = 3)",
                "emcy": self.decoder.emcy_count, "malformed": self.decoder.malformed}
