"""``leptrino.ft_sensor``: a Leptrino 6-axis force-torque sensor on a (USB virtual) serial port.

Contract
--------
* Ports: writes ``F_hat`` [N] = ``sign * (value - tare)`` of ``axis``, and one port per axis named
  in ``extra_ports`` (``Fx Fy Fz`` [N], ``Mx My Mz`` [N*m]), each ``value - tare`` (no sign).
  Reads nothing. ``value = count * rated / 10000``; the rated values always come from the sensor.
* ``configure()`` takes the port (:func:`hilsplc.ports.lock_port`: a port another run holds is refused,
  naming its pid and command line, before it is opened), opens it (exclusive, read timeout
  ``READ_TIMEOUT``), sends STOP and waits
  at most ``timeout`` [s] of wall time for its reply (measurement frames still in flight are
  skipped), drains the input, then asks for the product info and the rated values. It does not
  start the stream. Every failure is a :class:`hilsplc.DeviceError` naming the port: a port that
  does not exist, is busy or refused; a port that answers but is not a Leptrino (no reply, garbage,
  a NAK, an error result, a reply of the wrong size) says what came back.
* ``activate()`` sends START and starts a daemon reader thread that decodes frames
  (:class:`~hilsplc_leptrino.protocol.Decoder`) and publishes the newest sample, with its arrival
  time (``time.monotonic``), as one tuple (an atomic attribute store: no lock). It waits at most
  ``timeout`` for the first sample; with ``tare: activate`` it averages the next ``tare_samples``
  samples as the tare (none of them may carry a fault bit). ``tare`` may also be six numbers.
* ``read(t)`` never blocks and never allocates beyond a few floats: it returns ``FAULT`` (with
  ``fault_reason``) when the reader hit an I/O error (port unplugged) or the newest sample has the
  ROM-correction, sensor-error or overload bit set (``"overload (status 0x04)"``); otherwise it
  writes the ports from the newest sample and returns ``STALE`` (with ``stale_reason``) when that
  sample is older than ``max_age`` (default: 3 output periods from the product info, at least
  20 ms), ``OK`` when it is not. So a STALE read holds the newest sample, never the image's 0.
  Decoder errors are warnings, counted through :meth:`Device.warn`: ``corrupt_frame`` (bad BCC,
  bad length byte, too long, bad escape) and ``garbage`` (bytes between frames); ``nak`` for a
  ``DLE NAK``. ``read`` reports them, so the warning counts are touched by the scan thread only.
* ``safe()`` sends STOP (best effort: one write with a write timeout); ``close()`` stops the
  reader (join bounded by ``JOIN_TIMEOUT``) and closes the port. Both stay well inside
  ``SAFE_TIMEOUT``; ``close()`` is idempotent.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from typing import Any

import serial

from hilsplc import Device, DeviceError, Param, Ports, Status
from hilsplc.ports import Claim, PortLock, close_serial, lock_port, open_serial, serial_port_claims

from . import messages as msg
from .protocol import NAK_BODY, Decoder, command

READ_TIMEOUT = 0.02
"""Read timeout [s] of the reader thread: how soon it notices close()."""
WRITE_TIMEOUT = 0.2
"""Write timeout [s] of commands (STOP in safe() included)."""
JOIN_TIMEOUT = 0.5
"""close() waits at most this long for the reader thread."""
MIN_MAX_AGE = 0.02
"""Lower bound [s] of the default max_age."""

_CORRUPT_KINDS = ("bad_bcc", "bad_length", "too_long", "bad_escape")
FAULT_BITS = msg.FAULT_BITS


def _check_tare(value: Any) -> str | None:
    if value in ("activate", "none"):
        return None
    if (isinstance(value, (list, tuple)) and len(value) == 6
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")
                    for v in value)):
        return None
    return "expected activate, none or a list of six finite numbers (Fx Fy Fz [N], Mx My Mz [N m])"


def _check_axes(value: Any) -> str | None:
    bad = [a for a in value if a not in msg.AXES]
    if bad:
        return f"unknown axis {bad[0]!r} (axes: {', '.join(msg.AXES)})"
    if len(set(value)) != len(value):
        return "an axis is listed twice"
    return None


class LeptrinoFTSensor(Device):
    """Leptrino 6-axis force-torque sensor, streaming; see the module docstring."""

    TYPE = "leptrino.ft_sensor"
    PARAMS = (
        Param("port", "str", doc="serial device (/dev/ttyACM0, /dev/serial/by-id/...) or pyserial URL"),
        Param("baudrate", "int", 460800, minimum=50, maximum=4_000_000, doc="baud rate (ignored over USB CDC)"),
        Param("axis", "choice", "Fx", choices=msg.AXES, doc="the axis written to F_hat"),
        Param("sign", "choice", 1, choices=(1, -1), doc="F_hat = sign * (value - tare)"),
        Param("tare", "any", "none", check=_check_tare,
              doc="activate (average tare_samples at activate), none, or six numbers Fx Fy Fz Mx My Mz"),
        Param("tare_samples", "int", 100, minimum=1, maximum=100_000, doc="samples averaged by tare: activate"),
        Param("extra_ports", "names", (), check=_check_axes, doc="axes also written to ports of their name"),
        Param("max_age", "float", None, unit="s", minimum=0.0, exclusive_minimum=True, nullable=True,
              doc="STALE when the newest sample is older; null = 3 output periods, at least 20 ms"),
        Param("timeout", "float", 1.0, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="wait for each configure-time reply, the first sample and the tare"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Any):
        """Keep the parameters; open nothing."""
        super().__init__(name, params, ctx)
        p = self.params
        self._port: str = p["port"]
        self._port_lock: PortLock | None = None
        self._axis = msg.AXES.index(p["axis"])
        self._sign = float(p["sign"])
        self._extra = tuple(msg.AXES.index(a) for a in p["extra_ports"])
        tare = p["tare"]
        self._tare: tuple[float, ...] = tuple(float(v) for v in tare) if isinstance(tare, (list, tuple)) else (0.0,) * 6
        self._timeout = float(p["timeout"])
        self._max_age = MIN_MAX_AGE if p["max_age"] is None else float(p["max_age"])
        self._ser: Any = None
        self._decoder = Decoder()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._scale: tuple[float, ...] = (0.0,) * 6
        self.product: msg.ProductInfo | None = None
        self.rated: tuple[float, ...] | None = None
        # published by the reader thread: (values, status, arrival time, sequence number)
        self._latest: tuple[tuple[float, ...], int, float, int] | None = None
        self._io_error = ""
        self.samples = 0                       # measurement frames of the current activation
        self._first = threading.Event()        # the first sample arrived, or the reader failed
        self._tare_want = 0
        self._tare_got: list[tuple[tuple[float, ...], int]] = []
        self._tare_done = threading.Event()
        self._seen = dict.fromkeys(("bad_bcc", "bad_length", "too_long", "bad_escape", "garbage", "nak"), 0)
        self._slot_f = -1
        self._slots: tuple[tuple[int, int], ...] = ()

    def ports(self) -> Ports:
        """``F_hat`` plus one port per ``extra_ports`` axis."""
        writes = {"F_hat": "N"}
        for a in self.params["extra_ports"]:
            writes[a] = msg.AXIS_UNITS[a]
        return Ports({}, writes)

    def on_bind(self) -> None:
        self._slot_f = self.slot["F_hat"]
        self._slots = tuple((self.slot[msg.AXES[i]], i) for i in self._extra)

    # ---------------------------------------------------------------- configure

    def on_configure(self) -> None:
        """Open the port; STOP, drain, product info, rated values. No START."""
        self._open()
        try:
            self._transact(msg.STOP, "STOP")       # measurement frames before its reply are skipped
            self._ser.reset_input_buffer()
            self._decoder.reset()
            try:
                self.product = msg.parse_info(self._transact(msg.INFO, "product info"))
                self.rated = msg.parse_rated(self._transact(msg.RATED, "rated values"))
            except ValueError as exc:
                raise DeviceError(self.name, f"port {self._port}: {exc}") from None
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(self.name, f"port {self._port}: I/O error: {exc}") from None
        self._scale = tuple(r / msg.FULL_SCALE_COUNTS for r in self.rated)
        if self.params["max_age"] is None and self.product.rate:
            self._max_age = max(MIN_MAX_AGE, 3.0 / self.product.rate)

    def _open(self) -> None:
        kwargs: dict[str, Any] = dict(baudrate=self.params["baudrate"], timeout=READ_TIMEOUT,
                                      write_timeout=WRITE_TIMEOUT)
        if self._port_lock is None:  # before the port is opened: one held by another run is never touched
            self._port_lock = lock_port(self._port, self.name)
        try:
            self._ser = open_serial(self._port, self.name, **kwargs)
        except DeviceError:
            self._release_port()
            raise

    def _release_port(self) -> None:
        lock, self._port_lock = self._port_lock, None
        if lock is not None:
            lock.release()

    def claims(self) -> list[Claim]:
        """The serial port (resolved: two names of one tty are one port)."""
        return serial_port_claims(self._port)

    def _transact(self, cmd: int, what: str) -> bytes:
        """Send ``cmd``; return its reply body (configure time only, bounded by ``timeout``)."""
        ser = self._ser
        ser.write(command(cmd))
        deadline = time.monotonic() + self._timeout
        seen = bytearray()
        while True:
            chunk = ser.read(max(1, ser.in_waiting))
            if len(seen) < 64:
                seen += chunk[:64 - len(seen)]
            for body in self._decoder.feed(chunk):
                if body == NAK_BODY:
                    raise DeviceError(self.name, f"port {self._port}: the device answered {what} with a NAK "
                                                 f"(10 15): is this a Leptrino sensor?")
                if len(body) > 2 and body[2] == cmd:
                    if body[3] != 0:
                        raise DeviceError(self.name, f"port {self._port}: {what}: the sensor answered "
                                                     f"{msg.result_text(body)}")
                    return body
            if time.monotonic() >= deadline:
                if seen:
                    errors = ", ".join(f"{k} {v}" for k, v in self._decoder.errors.items() if v)
                    came = f"got {bytes(seen).hex(' ')}{'...' if len(seen) >= 64 else ''}" + \
                           (f" ({errors})" if errors else "")
                else:
                    came = "nothing came back"
                raise DeviceError(self.name, f"port {self._port}: no reply to {what} (command 0x{cmd:02X}) within "
                                             f"{self._timeout:g} s; {came}: is this a Leptrino sensor?")

    # ---------------------------------------------------------------- activate

    def on_activate(self) -> None:
        """START; the reader thread; the first sample (and the tare), each within ``timeout``."""
        ser = self._ser
        if ser is None:
            raise DeviceError(self.name, f"port {self._port} is not open (configure() first)")
        if self.params["tare"] == "activate":
            self._tare_got = []
            self._tare_done.clear()
            self._tare_want = self.params["tare_samples"]
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"leptrino {self.name} {self._port}", daemon=True)
        self._thread.start()
        try:
            ser.write(command(msg.START))
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(self.name, f"port {self._port}: START: I/O error: {exc}") from None
        self._first.wait(self._timeout)
        if self._io_error:
            raise DeviceError(self.name, self._io_error)
        if self._latest is None:
            raise DeviceError(self.name, f"port {self._port}: no measurement within {self._timeout:g} s of START")
        if self.params["tare"] == "activate":  # not _tare_want: the reader zeroes it once it has the samples
            self._take_tare()

    def _take_tare(self) -> None:
        n = self.params["tare_samples"]
        rate = self.product.rate if self.product and self.product.rate else 100.0
        wait = self._timeout + n / rate
        if not self._tare_done.wait(wait):
            self._tare_want = 0
            raise DeviceError(self.name, f"port {self._port}: tare: {len(self._tare_got)} of {n} samples "
                                         f"within {wait:.3g} s")
        faults = [s for _, s in self._tare_got if s & msg.FAULT_BITS]
        if faults:
            raise DeviceError(self.name, f"port {self._port}: tare: a sample reports {msg.status_text(faults[0])}")
        values = [v for v, _ in self._tare_got]
        self._tare = tuple(sum(col) / n for col in zip(*values))

    # ---------------------------------------------------------------- reader thread

    def _reader(self) -> None:
        ser, dec, stop = self._ser, self._decoder, self._stop
        scale = self._scale
        seq = 0
        mono = time.monotonic
        try:
            while not stop.is_set():
                chunk = ser.read(max(1, ser.in_waiting))
                if not chunk:
                    continue
                now = mono()
                for body in dec.feed(chunk):
                    if len(body) == 20 and body[2] == msg.START:
                        c = msg.counts_of(body)
                        values = (c[0] * scale[0], c[1] * scale[1], c[2] * scale[2],
                                  c[3] * scale[3], c[4] * scale[4], c[5] * scale[5])
                        seq += 1
                        self._latest = (values, body[18], now, seq)
                        self.samples = seq
                        if seq == 1:
                            self._first.set()
                        if self._tare_want:
                            self._tare_got.append((values, body[18]))
                            if len(self._tare_got) >= self._tare_want:
                                self._tare_want = 0
                                self._tare_done.set()
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            if not stop.is_set():                      # pyserial raises TypeError/AttributeError on a closed port
                self._io_error = f"port {self._port}: I/O error (unplugged?): {exc}"
        finally:
            self._first.set()

    # ---------------------------------------------------------------- per scan

    def read(self, t: float) -> Status:
        dec = self._decoder
        if dec.events != self._reported:
            self._report_warnings()
        if self._io_error:
            self.fault_reason = self._io_error
            return Status.FAULT
        latest = self._latest
        if latest is None:
            self.fault_reason = f"port {self._port}: not streaming (activate() first)"
            return Status.FAULT
        values, status, arrived, _ = latest
        if status & FAULT_BITS:
            self.fault_reason = f"port {self._port}: {msg.status_text(status)}"
            return Status.FAULT
        tare = self._tare
        image = self.image
        a = self._axis
        image[self._slot_f] = self._sign * (values[a] - tare[a])  # the newest sample, also when STALE
        for slot, i in self._slots:
            image[slot] = values[i] - tare[i]
        age = time.monotonic() - arrived
        if age > self._max_age:
            self.stale_reason = f"no sample for {age * 1e3:.0f} ms (max_age {self._max_age * 1e3:g} ms)"
            return Status.STALE
        return Status.OK

    _reported = 0

    def _report_warnings(self) -> None:
        """Turn new decoder errors into warnings (scan thread only)."""
        dec = self._decoder
        errors = dec.errors
        for kind in _CORRUPT_KINDS + ("garbage",):
            new = errors[kind] - self._seen[kind]
            if new > 0:
                self._seen[kind] = errors[kind]
                warn_kind = "garbage" if kind == "garbage" else "corrupt_frame"
                detail = dec.last_error.get(kind, kind)
                for _ in range(new):
                    self.warn(warn_kind, detail)
        new_naks = dec.naks - self._seen["nak"]
        if new_naks > 0:
            self._seen["nak"] = dec.naks
            for _ in range(new_naks):
                self.warn("nak", "DLE NAK from the sensor")
        self._reported = dec.events

    # ---------------------------------------------------------------- shutdown

    def on_safe(self) -> None:
        """STOP the stream, best effort (one bounded write)."""
        ser = self._ser
        if ser is not None:
            try:
                ser.write(command(msg.STOP))
            except Exception as exc:  # noqa: BLE001 - best effort: the port may be gone
                self.log.warning("port %s: STOP not sent: %s", self._port, exc)

    def on_deactivate(self) -> None:
        """Stop the reader thread (the stream was stopped by safe()); activate() may start again."""
        self._stop_reader()
        self._latest = None
        self._first.clear()

    def on_close(self) -> None:
        """Stop the reader (bounded join) and close the port."""
        self._stop_reader()
        ser, self._ser = self._ser, None
        close_serial(ser)
        self._release_port()

    def _stop_reader(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(JOIN_TIMEOUT)

    def info(self) -> Mapping[str, Any]:
        """Model, serial, firmware, output rate, rated values, tare and the decoder's counts."""
        p, dec = self.product, self._decoder
        return {
            "port": self._port,
            "model": p.model if p else None,
            "serial": p.serial if p else None,
            "firmware": p.firmware if p else None,
            "output_rate": p.rate_text if p else None,
            "rated": dict(zip(msg.AXES, self.rated)) if self.rated else None,
            "tare": dict(zip(msg.AXES, self._tare)),
            "max_age": self._max_age,
            "frames": dec.frames,
            "corrupt": sum(dec.errors[k] for k in _CORRUPT_KINDS),
            "garbage": dec.errors["garbage"],
            "garbage_bytes": dec.garbage_bytes,
            "naks": dec.naks,
            "samples": self.samples,
        }
