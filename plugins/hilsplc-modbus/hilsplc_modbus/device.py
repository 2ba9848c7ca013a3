"""``modbus.device``: a Modbus server (one unit id) on a station's ``modbus.client``, described by its register map.

Parameters: ``bus`` (the ``modbus.client``, declared before), ``unit_id``, ``inputs`` / ``outputs``
(port -> register entry, :mod:`hilsplc_modbus.regmap`), ``status`` (an entry with ``fault_mask`` and
``stale_mask``), ``max_age``, ``write_check`` (``readback`` or ``echo``), ``resend``, ``first_timeout``.
The map is checked at build time, so ``hilsplc check`` refuses a bad one naming the key.

Contract:

* The link thread (:class:`~hilsplc_modbus.link.ModbusClient`) calls :meth:`ModbusDevice.poll`: it reads
  the device's merged requests and, when every one succeeded and every value is finite, publishes one
  sample (the values in port order, the status word, the time of its first request) as one tuple
  (an atomic store). A timeout, an exception reply or a non-finite value publishes nothing and is a
  warning (``timeout``, ``exception``, ``non_finite_input``) naming the unit id, the registers, the
  ports and the exception code, queued for the scan thread.
* ``read(t)`` never blocks: it reports the queued warnings, writes the newest sample's values, and
  returns FAULT when the status word has a ``fault_mask`` bit, STALE when the sample is older than
  ``max_age`` (the reason says how old and the newest error) or the status has a ``stale_mask`` bit.
  The executive faults after the device's ``stale_limit`` STALE scans.
* ``write(t)`` never blocks: it takes each output from the image, replaces a non-finite one by its safe
  value (``non_finite``) and clamps one outside ``min``/``max`` (``clamped``), both counted warnings, and
  queues the command; the link writes the newest command before its next poll, when it differs from the
  last one written (or ``resend`` seconds after it; after a failed write, the next scan's command is
  written whatever it is) (FC 5/6 for one
  register or coil, 15/16 for a run; with ``write_check: readback`` each write is read back and a
  difference is a ``write_mismatch`` warning). While the newest write failed, ``write`` is STALE.
* ``configure()`` waits (wall time, at most ``first_timeout``) for the first complete sample; a device
  that never answers is a :class:`hilsplc.DeviceError` with the last error. ``activate()`` writes the
  safe values (confirmed, as ``safe()``), so the outputs start from a known state.
* ``safe()`` drops any queued command, then writes every output's ``safe`` value on the link thread and
  confirms it: FC 5/6 echo the value (``write_check: echo``); a FC 16/15 write, and every write with
  ``write_check: readback``, is read back and compared. When that cannot be done (no reply, an
  exception, a different value, the link down) it raises :class:`hilsplc.NotConfirmedError` naming
  the unit and the registers, so the run says the safe outputs were NOT confirmed for this device.
"""
from __future__ import annotations

import collections
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

from hilsplc import Device, DeviceError, NotConfirmedError, Param, Ports, Status

from . import regmap
from .link import LinkFailed, ModbusClient
from .wire import ExceptionReply, Timeout, bits, read_request, registers, write_request

_monotonic = time.monotonic
MAX_EVENTS = 1000
"""Warnings queued for the scan thread at most (more between two scans are dropped, counted in ``dropped``)."""


class ModbusDevice(Device):
    """One unit id on a ``modbus.client``: inputs, outputs and a status word from its register map."""

    TYPE = "modbus.device"
    SAFE_TIMEOUT = 2.0
    PARAMS = (
        Param("bus", "str", doc="the station's modbus.client device (declared before this one)"),
        Param("unit_id", "int", minimum=0, maximum=247, doc="the server's unit id (slave address)"),
        Param("inputs", "mapping", default={}, doc="input port -> register entry {table, address, type, ...}"),
        Param("outputs", "mapping", default={}, doc="output port -> register entry, with min, max, safe"),
        Param("status", "mapping", default=None, nullable=True,
              doc="status word {table, address, type, fault_mask, stale_mask}"),
        Param("max_age", unit="s", default=0.1, minimum=0.0, exclusive_minimum=True,
              doc="a sample older than this is STALE"),
        Param("write_check", "choice", default="echo", choices=("echo", "readback"),
              doc="confirm writes by the reply's echo (FC 5/6; FC 15/16 read back), or read every write back"),
        Param("resend", unit="s", default=None, nullable=True, minimum=0.0,
              doc="write an unchanged command again after this long (null: only a changed command is written; "
                  "0: every scan's)"),
        Param("first_timeout", unit="s", default=1.0, minimum=0.0, exclusive_minimum=True,
              doc="configure waits this long for the first complete sample"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Any):
        super().__init__(name, params, ctx)
        self.plan = regmap.plan(self.params, f"devices.{name}")
        self.unit: int = self.params["unit_id"]
        self.mb: ModbusClient | None = None
        self._readback = self.params["write_check"] == "readback"
        self._max_age: float = self.params["max_age"]
        st = self.plan.status
        self._fault_mask = st.fault_mask if st else 0
        self._stale_mask = st.stale_mask if st else 0
        index = {f.port: k for k, f in enumerate(self.plan.inputs)}
        # per read block: (PDU, block, ((index into the sample or -1 for the status, field, offset), ...), text)
        self._reads = tuple((read_request(regmap.READ_FC[b.table], b.start, b.count), b,
                             tuple((-1 if st is not None and f is st.field else index[f.port], f, f.address - b.start)
                                   for f in b.fields),
                             f"{b.where} ({', '.join(f.port for f in b.fields)})") for b in self.plan.reads)
        self._in_slots: tuple[int, ...] = ()
        self._out: tuple[tuple[int, float, float, float, str], ...] = ()
        self.events: collections.deque[tuple[str, str]] = collections.deque(maxlen=MAX_EVENTS)
        self.dropped = 0
        self.why = "no reply yet"          # the newest error of the link thread, for the stale reason
        self._sample: tuple[tuple[float, ...], int, float] | None = None
        self._cmd: tuple[int, tuple[float, ...]] | None = None   # (sequence number, outputs), from write()
        self._seq = 0
        self._sent = 0
        self._written: tuple[float, ...] | None = None   # the newest command written without a problem
        self._written_at = 0.0
        self._resend: float | None = self.params["resend"]
        self._safed = False
        self.write_error = ""              # the newest write failed ("" when it succeeded)
        self.samples = self.writes = self.timeouts = self.exceptions = self.mismatches = 0

    def ports(self) -> Ports:
        """Outputs are read from the image (by ``write``); inputs written into it (by ``read``)."""
        return Ports({f.port: f.unit for f in self.plan.outputs}, {f.port: f.unit for f in self.plan.inputs})

    def link(self) -> None:
        self.mb = self.resource("bus", ModbusClient)
        self.mb.attach(self)

    def on_bind(self) -> None:
        self._in_slots = tuple(self.slot[f.port] for f in self.plan.inputs)
        self._out = tuple((self.slot[f.port], f.lo, f.hi, f.safe, f.port) for f in self.plan.outputs)

    # ---- the link thread -------------------------------------------------------------------
    def _event(self, kind: str, detail: str) -> None:
        if len(self.events) >= MAX_EVENTS:
            self.dropped += 1
        self.events.append((kind, detail))
        self.why = detail

    def _transact(self, wire: Any, pdu: bytes, what: str) -> bytes | None:
        """One transaction; a timeout or an exception reply is a warning (None returned)."""
        try:
            return bytes(wire.transact(self.unit, pdu))
        except Timeout:
            self.timeouts += 1
            self._event("timeout", f"unit {self.unit}: no reply within {wire.timeout * 1000:g} ms {what}")
        except ExceptionReply as exc:
            self.exceptions += 1
            self._event("exception", f"unit {self.unit}: {exc} {what}")
        return None

    def poll(self, wire: Any) -> None:
        """Read every block; publish one complete sample (module docstring). Link thread only."""
        if not self._reads:
            return
        values = [0.0] * len(self.plan.inputs)
        status = 0
        stamp = time.monotonic()
        for pdu, block, fields, text in self._reads:
            reply = self._transact(wire, pdu, f"reading {text}")
            if reply is None:
                return
            data = bits(reply, block.count) if block.table in regmap.BIT_TABLES else registers(reply)
            for k, f, at in fields:
                if k < 0:
                    status = int(regmap.decode_raw(f, data, at))
                    continue
                v = regmap.decode(f, data, at)
                if not math.isfinite(v):
                    self._event("non_finite_input", f"unit {self.unit}: {f.port} at {f.where} is {v}")
                    return
                values[k] = v
        self._sample = (tuple(values), status, stamp)
        self.samples += 1

    def _write(self, wire: Any, values: Sequence[float], confirm: bool) -> str:
        """Write ``values`` (one per output); "" when done (and confirmed with ``confirm``), else why not."""
        problems = []
        by_port = {f.port: v for f, v in zip(self.plan.outputs, values)}
        for block in self.plan.writes:
            regs = [r for f in block.fields for r in regmap.encode(f, by_port[f.port])]
            text = f"{block.where} ({', '.join(f.port for f in block.fields)})"
            if self._transact(wire, write_request(block.table, block.start, regs), f"writing {text}") is None:
                problems.append(f"no confirmed write of {text}: {self.why}")
                continue
            if self._readback or (confirm and block.count > 1):
                fc = regmap.READ_FC[block.table]
                reply = self._transact(wire, read_request(fc, block.start, block.count), f"reading back {text}")
                if reply is None:
                    problems.append(f"no read-back of {text}: {self.why}")
                    continue
                got = bits(reply, block.count) if block.table == "coil" else registers(reply)
                if got != regs:
                    self.mismatches += 1
                    detail = f"unit {self.unit}: {text} read back {got}, written {regs}"
                    self._event("write_mismatch", detail)
                    problems.append(detail)
        self.writes += 1
        return "; ".join(problems)

    def flush_writes(self, wire: Any) -> None:
        """Write the newest queued command, once. Link thread only."""
        cmd = self._cmd
        if cmd is None or cmd[0] == self._sent or self._safed or not self._out:
            return
        self._sent = cmd[0]
        values = cmd[1]
        now = time.monotonic()
        if values == self._written and (self._resend is None or now - self._written_at < self._resend):
            return
        why = self._write(wire, values, confirm=False)
        self.write_error = why
        self._written, self._written_at = (None, 0.0) if why else (values, now)

    def _apply_safe(self, wire: Any) -> str:
        self._safed = True
        self._cmd = None
        values = tuple(f.safe for f in self.plan.outputs)
        why = self._write(wire, values, confirm=True)
        self._written, self._written_at = (None, 0.0) if why else (values, time.monotonic())
        return why

    # ---- lifecycle -------------------------------------------------------------------------
    def _link(self) -> ModbusClient:
        if self.mb is None:
            raise DeviceError(self.name, "configure() before link(): no modbus.client")
        return self.mb

    def on_configure(self) -> None:
        mb = self._link()
        if not self._reads:
            return
        deadline = time.monotonic() + self.params["first_timeout"]
        while self._sample is None and time.monotonic() < deadline and mb.running:
            time.sleep(0.002)
        if self._sample is None:
            raise DeviceError(self.name, f"no complete sample from unit {self.unit} on {mb.where} within "
                                         f"{self.params['first_timeout']:g} s: {self.why}")

    def on_safe_open(self) -> None:
        self._link()

    def on_activate(self) -> None:
        if not self.plan.outputs:
            return
        self._safed = False
        try:
            why = self._link().call(self._apply_safe, self.SAFE_TIMEOUT)
        except (LinkFailed, TimeoutError) as exc:
            why = str(exc) or "the link did not answer in time"
        if why:
            raise DeviceError(self.name, f"cannot write the initial (safe) outputs: {why}")
        self._safed = False

    def on_safe(self) -> None:
        if not self.plan.outputs:
            return               # an input-only device: no safe output to write
        mb = self.mb
        try:
            if mb is None:
                raise LinkFailed("no modbus.client")
            why = mb.call(self._apply_safe, self.SAFE_TIMEOUT * 0.8)
        except (LinkFailed, TimeoutError) as exc:
            why = f"the link did not write them: {exc or 'no answer in time'}"
        if why:
            raise NotConfirmedError(self.name, f"the safe outputs of unit {self.unit} were not confirmed: {why}")

    @property
    def age(self) -> float | None:
        """Seconds since the newest complete sample's first request (None: no sample yet)."""
        s = self._sample
        return None if s is None else _monotonic() - s[2]

    def info(self) -> Mapping[str, Any]:
        age = self.age
        return {"unit_id": self.unit, "link": self.params["bus"], "requests_per_sample": len(self._reads),
                "sample_age_ms": None if age is None else round(age * 1000, 1),
                "samples": self.samples, "writes": self.writes, "timeouts": self.timeouts,
                "exceptions": self.exceptions, "write_mismatches": self.mismatches, "dropped_warnings": self.dropped}

    # ---- per scan --------------------------------------------------------------------------
    def _report(self) -> None:
        q = self.events
        while q:
            kind, detail = q.popleft()
            self.warn(kind, detail)

    def read(self, t: float) -> Status:
        if self.events:
            self._report()
        s = self._sample
        if s is None:
            self.stale_reason = "no complete sample yet"
            return Status.STALE
        values, status, stamp = s
        image = self.image
        for slot, v in zip(self._in_slots, values):
            image[slot] = v
        if status & self._fault_mask:
            self.fault_reason = f"unit {self.unit}: status 0x{status:04X} has a fault bit (fault_mask " \
                                f"0x{self._fault_mask:04X})"
            return Status.FAULT
        age = _monotonic() - stamp
        if age > self._max_age:
            self.stale_reason = f"no complete sample from unit {self.unit} for {age * 1000:.0f} ms " \
                                f"(max_age {self._max_age * 1000:g} ms): {self.why}"
            return Status.STALE
        if status & self._stale_mask:
            self.stale_reason = f"unit {self.unit}: status 0x{status:04X} has a stale bit (stale_mask " \
                                f"0x{self._stale_mask:04X})"
            return Status.STALE
        return Status.OK

    def write(self, t: float) -> Status:
        if self.events:
            self._report()
        if not self._out:
            return Status.OK
        image = self.image
        out = []
        for slot, lo, hi, safe, port in self._out:
            v = image[slot]
            if v - v != 0.0:          # NaN or an infinity
                self.warn("non_finite", port)
                v = safe
            elif v < lo:
                self.warn("clamped", port)
                v = lo
            elif v > hi:
                self.warn("clamped", port)
                v = hi
            out.append(v)
        self._seq += 1
        self._cmd = (self._seq, tuple(out))
        if self.write_error:
            self.stale_reason = f"the newest write failed: {self.write_error}"
            return Status.STALE
        return Status.OK
