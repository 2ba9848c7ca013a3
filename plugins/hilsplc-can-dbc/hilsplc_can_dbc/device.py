"""``dbc.device``: a generic CAN device described by a DBC file, on a station's ``can.bus``.

Parameters (resolved against the DBC at build time by :mod:`hilsplc_can_dbc.dbc`, so
``hilsplc check`` refuses a bad one with the file, the message and the signal): ``bus`` (a
``can.bus`` device of the station, declared before this one), ``dbc`` (path relative to the
station file), ``inputs`` / ``outputs`` (port -> ``MESSAGE.SIGNAL``), ``units`` (port -> unit,
converted from the DBC's, with the offset of an offset unit; the unit of the values of a signal whose DBC unit is
unknown or empty), ``max_age``, ``send``, ``defaults``, ``safe_values``,
``first_timeout``.

Contract:

* ``configure()`` listens on the bus and waits (wall time, at most ``first_timeout``) until every
  received message has arrived once; a message still missing then is a ``DeviceError`` naming
  its id and name. ``safe_open()`` only listens (a missing sensor must not keep its command
  from being made safe).
* ``read(t)`` never blocks: it writes the newest decoded value of each input port (decoding
  happens in the bus's Notifier thread, :mod:`hilsplc_can_dbc.decoder`) and returns ``STALE``
  when a port's message is older than its ``max_age`` (``time.monotonic()``), with the reason
  "CAN message 0x181 ForceSensor missing for 35 ms". Frames of the wrong length
  (``bad_dlc``), values outside the DBC range (``out_of_range``, still used) and undecodable
  frames (``corrupt_frame``) are counted warnings, reported from ``read``.
* ``write(t)`` encodes each transmitted message from its output ports (converted to the DBC
  unit) and its other signals' defaults into its one preallocated frame, in place and only when
  the data changed (a plain little-endian message: the raw bits computed directly,
  :func:`hilsplc_can_dbc.packer.layout`; any other: cantools), and queues it on the bus
  (``Sender.queue``: the bus's end of scan sends it; never raises), every scan or, with
  ``send: cycle_time``, every round(cycle time / period) scans, counting scans. An output outside
  its DBC range is **clamped** to the range and counted (``clamped``); a non-finite one is
  replaced by its safe value and counted (``non_finite``). A frame whose send failed (the bus's
  ``bus_error`` warning) is a ``send_failed`` warning of the device at its next ``write``.
* ``safe()`` sends each transmitted message once with its outputs at their safe values
  (bounded: one send per message, with the bus's ``send_timeout``, confirmed: on slcan the adapter
  acknowledged it, :meth:`hilsplc_can.CanBus.send_confirmed`); a message not sent (or the bus not
  open) is a :class:`hilsplc.NotConfirmedError` naming it, so the run reports the device's safe
  outputs as NOT confirmed instead of written. The bus itself reports
  error frames, failed sends and an adapter that fails (its ``end_of_scan``).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import can

from hilsplc import Context, DeviceError, NotConfirmedError, Param, Ports, StationError, Status
from hilsplc.ports import Claim
from hilsplc_can import BUS_PARAM, CanBus, CanDevice

from . import dbc
from .decoder import RxDecoder
from .packer import Field, layout, packer

OutSignal = tuple[str, int, float, float, float, float, float, float, int, int]
"""An output signal on the per-scan path: (signal name, slot, factor port -> DBC unit, lo, hi, safe
value, then the :func:`~hilsplc_can_dbc.packer.layout` field: scale, offset, start bit, mask). With
``x`` the port value, ``v = x * factor`` is the DBC value minus ``b = -port_offset / to_port`` (0 but
between offset units, a ``degC`` signal as a ``K`` port): lo, hi and safe are shifted by ``-b`` at bind
time, and so is the field's offset (0 on cantools' path, which has no field): the packed path costs
nothing more; cantools' path subtracts that slot (``-b``) from ``v`` before encoding."""



def _out_signal(p: dbc.Port, slot: int, safe: float, field: Field | None) -> OutSignal:
    """The :data:`OutSignal` of output port ``p`` (``safe``: its safe value, DBC unit; ``field``: its
    :func:`~hilsplc_can_dbc.packer.layout` field, None on cantools' path)."""
    b = -p.port_offset / p.to_port
    scale, offset, start, mask = (1.0, 0.0, 0, 0) if field is None else field
    return p.signal.name, slot, 1.0 / p.to_port, p.lo - b, p.hi - b, safe - b, scale, offset - b, start, mask


class DbcDevice(CanDevice):
    """Inputs and outputs are signals of the CAN messages of a DBC file."""

    TYPE = "dbc.device"
    SAFE_TIMEOUT = 1.0
    PARAMS = (
        BUS_PARAM,
        Param("dbc", "str", doc="the DBC file, relative to the station file"),
        Param("inputs", "mapping", default={}, doc="input port -> MESSAGE.SIGNAL of a received message"),
        Param("outputs", "mapping", default={}, doc="output port -> MESSAGE.SIGNAL of a transmitted message"),
        Param("units", "mapping", default={},
              doc="port -> unit of the port, converted from the DBC signal's unit (the unit of its values when the "
                  "DBC's is unknown or empty)"),
        Param("max_age", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="a received message older than this is STALE (null: 3 x its DBC cycle time)"),
        Param("send", "choice", default="every_scan", choices=("every_scan", "cycle_time"),
              doc="send transmitted messages every scan, or at their DBC cycle time"),
        Param("defaults", "mapping", default={},
              doc="MESSAGE.SIGNAL -> value (DBC unit) of the other signals of a transmitted message"),
        Param("safe_values", "mapping", default={},
              doc="output port -> safe value (port unit; default the DBC initial value, else 0)"),
        Param("first_timeout", unit="s", default=1.0, minimum=0.0, exclusive_minimum=True,
              doc="configure waits this long for every received message to arrive once"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        for key in ("inputs", "outputs", "units"):
            for port, value in params[key].items():
                if not isinstance(port, str) or not isinstance(value, str):
                    raise StationError(f"{key}: expected port -> string, got {port!r}: {value!r}",
                                       key=f"devices.{name}.{key}")
        self.plan = dbc.plan(params, ctx.station_dir, ctx.period, f"devices.{name}")
        self._in_ports = tuple(self.plan.inputs)
        self.decoder = RxDecoder(self.plan.rx, self._in_ports)
        self._listening = False
        self._scan = 0
        self._seen = (0, 0, 0)
        # per input port: (slot, max_age, message text for the stale reason); filled in on_bind
        self._in: tuple[tuple[int, float, str], ...] = ()
        # per transmitted message: (every, its frame, base bits (None: encode with cantools), output
        # signals, values dict for cantools, encoder (safe(), cantools path), TxMessage)
        self._out: list[tuple[int, can.Message, int | None, tuple[OutSignal, ...], dict[str, float],
                              Callable[[Mapping[str, float]], bytes], dbc.TxMessage]] = []
        self._last: list[object] = []   # per transmitted message: its last encoding (raw int or values)

    def claims(self) -> list[Claim]:
        """The ids of the messages it sends (received ones are not claimed: listening takes nothing)."""
        return [self.id_claim(tx.message.frame_id, f"message {tx.message.name} sent by a dbc.device",
                              extended=tx.message.is_extended_frame) for tx in self.plan.tx]

    def ports(self) -> Ports:
        """Inputs are signals this device writes into the image; outputs, signals it reads from it."""
        return Ports({p.port: p.unit for p in self.plan.outputs.values()},
                     {p.port: p.unit for p in self.plan.inputs.values()})

    def on_bind(self) -> None:
        ages = {p.port: r.max_age for r in self.plan.rx for p in r.inputs}
        ins = []
        for port in self._in_ports:
            p = self.plan.inputs[port]
            what = f"CAN message 0x{p.message.frame_id:X} {p.message.name}"
            if p.message.is_multiplexed():
                what += f" (multiplexed signal {p.signal.name})"
            ins.append((self.slot[port], ages[port], what))
        self._in = tuple(ins)
        self._out = []
        for tx in self.plan.tx:
            m = tx.message
            frame = can.Message(arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame,
                                data=bytes(m.length))
            names = [p.signal.name for p in tx.outputs]
            fast = layout(m, names, tx.defaults)
            fields: tuple[Field | None, ...] = fast[1] if fast is not None else (None,) * len(names)
            sigs = tuple(_out_signal(p, self.slot[p.port], tx.safe[p.signal.name], f)
                         for p, f in zip(tx.outputs, fields))
            self._out.append((tx.every, frame, None if fast is None else fast[0], sigs, dict(tx.defaults),
                              packer(m), tx))
        self._last = [None] * len(self._out)

    # ---- lifecycle -------------------------------------------------------------------------
    def _listen(self) -> CanBus:
        bus = self.can
        if bus is None:
            raise DeviceError(self.name, "configure() before link(): no can.bus")
        if not self._listening:
            bus.add_listener(self.decoder)
            self._listening = True
        return bus

    def on_configure(self) -> None:
        """Listen, and wait until every input port has a value (each multiplexer value of a message too)."""
        self._listen()
        stamps = self.decoder.stamps
        deadline = time.monotonic() + self.params["first_timeout"]
        while not all(s > -math.inf for s in stamps) and time.monotonic() < deadline:
            time.sleep(0.002)
        missing = {p.message.frame_id: p.message for p, s in zip(self.plan.inputs.values(), stamps) if s == -math.inf}
        if missing:
            seen = self.decoder.seen
            names = ", ".join(f"0x{m.frame_id:X} {m.name}" + (" (some multiplexed signals)" if i in seen else "")
                              for i, m in missing.items())
            raise DeviceError(self.name, f"no CAN message {names} received within {self.params['first_timeout']:g} s "
                                         f"on bus {self.params['bus']!r} ({self.plan.path.name})")

    def on_safe_open(self) -> None:
        """Only listen: ``safe()`` needs no received message."""
        self._listen()

    def on_activate(self) -> None:
        self._scan = 0
        self._last = [None] * len(self._out)

    def on_safe(self) -> None:
        """Send every transmitted message once with its outputs at their safe values, each confirmed
        (:meth:`hilsplc_can.CanBus.send_confirmed`); one that is not makes it a :class:`NotConfirmedError`."""
        bus = self.can
        if not self._out:
            return              # an input-only device: no safe output to send
        if bus is None or bus.bus is None:
            raise NotConfirmedError(self.name, f"the safe values were not sent: the bus {self.params['bus']!r} "
                                               "is not open")
        lost = []
        for _every, frame, _base, _sigs, _values, encode, tx in self._out:
            frame.data[:] = encode({**tx.defaults, **tx.safe})
            why = bus.send_confirmed(frame)
            if why:
                lost.append(f"message 0x{tx.message.frame_id:X} {tx.message.name}: {why}")
        self._last = [None] * len(self._out)
        if lost:
            raise NotConfirmedError(self.name, "the safe values were not sent: " + "; ".join(lost))

    def on_close(self) -> None:
        if self.can is not None and self._listening:
            self.can.remove_listener(self.decoder)
            self._listening = False

    def info(self) -> Mapping[str, Any]:
        d = self.decoder
        return {"dbc": str(self.plan.path), "bus": self.params["bus"],
                "received": {f"0x{r.message.frame_id:X}": r.message.name for r in self.plan.rx},
                "transmitted": {f"0x{t.message.frame_id:X}": t.message.name for t in self.plan.tx},
                "frames": d.frames, "bad_dlc": d.bad_dlc, "out_of_range": d.out_of_range, "corrupt": d.corrupt}

    # ---- per scan --------------------------------------------------------------------------
    def read(self, t: float) -> Status:
        d = self.decoder
        counts = (d.bad_dlc, d.out_of_range, d.corrupt)
        if counts != self._seen:
            self._report(counts)
        now = time.monotonic()
        values = d.values
        stamps = d.stamps
        image = self.image
        stale = -1
        for k, (slot, max_age, _) in enumerate(self._in):
            if now - stamps[k] > max_age and stale < 0:
                stale = k
            image[slot] = values[k]  # the newest value, also when STALE: held, never the image's initial 0
        if stale < 0:
            return Status.OK
        age = now - stamps[stale]
        what = self._in[stale][2]
        self.stale_reason = (f"{what} missing for {age * 1000:.0f} ms" if math.isfinite(age)
                             else f"{what} never received")
        return Status.STALE

    def _report(self, counts: tuple[int, int, int]) -> None:
        detail = self.decoder.last_problem
        for kind, now, before in zip(("bad_dlc", "out_of_range", "corrupt_frame"), counts, self._seen):
            for _ in range(now - before):
                self.warn(kind, detail)
        self._seen = counts

    def write(self, t: float) -> Status:
        tx = self.tx  # set by link(), which configure() needs
        if tx.failed != tx.reported:
            tx.report(self)
        scan = self._scan
        self._scan = scan + 1
        image = self.image
        last = self._last
        for j, (every, frame, base, sigs, values, encode, _) in enumerate(self._out):
            if scan % every:
                continue
            if base is not None:            # plain little-endian: the raw bits, no dict, no cantools
                raw = base
                for name, slot, factor, lo, hi, safe, scale, offset, start, mask in sigs:
                    v = image[slot] * factor
                    if v - v or not lo <= v <= hi:     # non-finite (v - v is NaN) or out of range
                        v = self._fix(name, v, lo, hi, safe)
                    raw |= (round((v - offset) / scale) & mask) << start
                if raw != last[j]:
                    last[j] = raw
                    frame.data[:] = raw.to_bytes(len(frame.data), "little")
            else:
                for name, slot, factor, lo, hi, safe, _s, minus_b, _st, _m in sigs:
                    v = image[slot] * factor
                    if v - v or not lo <= v <= hi:
                        v = self._fix(name, v, lo, hi, safe)
                    values[name] = v - minus_b
                key = tuple(values.values())
                if key != last[j]:
                    last[j] = key
                    frame.data[:] = encode(values)
            tx.queue(frame)                 # sent by the bus's end of scan
        return Status.OK

    def _fix(self, name: str, v: float, lo: float, hi: float, safe: float) -> float:
        """An output that is non-finite (-> its safe value) or outside its DBC range (-> clamped), counted."""
        if v - v != 0.0:
            self.warn("non_finite", name)
            return safe
        self.warn("clamped", name)
        return lo if v < lo else hi
