"""``modbus.client``: the shared Modbus link (RTU on a serial port, or TCP), polling its devices in its own thread.

Contract
--------
* A shared resource (``SHARED_RESOURCE = True``): no signals; the ``modbus.device`` devices that name it
  in ``bus`` attach to it in ``link()`` and are polled in station order. Declare it before them.
* ``configure()`` (and ``safe_open()``) takes the serial port (:func:`hilsplc.ports.lock_port`, before
  opening it; then pyserial's ``exclusive=True``) or connects to the TCP server, and starts the link
  thread. Every failure is a :class:`hilsplc.DeviceError` naming the port or address.
* The link thread loops: it runs the jobs handed to it with :meth:`ModbusClient.call` (a device's
  ``safe()`` and ``activate()`` writes), then writes every device's newest queued command
  (``write()`` only queues it), then reads every device (its merged requests, publishing one complete
  sample with its time), then waits until ``poll_period`` has passed since the cycle began (null: no
  wait on RTU, the line's own pace; 2 ms on TCP, so a local server cannot take the scan's CPU). The
  scan thread never waits for the wire.
* An exception reply or a timeout is a counted warning of the device concerned (reported by its
  ``read``/``write``); a failed serial port (unplugged) ends the thread: ``end_of_scan`` returns FAULT
  with the reason, and the devices go STALE. A TCP connection that fails is retried every
  ``RECONNECT`` seconds (the devices are STALE meanwhile).
* ``close()`` stops the thread (join bounded by ``JOIN_TIMEOUT``), closes the port, releases the lock.
"""
from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any, TypeVar

import serial

from hilsplc import Device, DeviceError, Param, StationError, Status
from hilsplc.ports import Claim, PortLock, close_serial, lock_port, open_serial, serial_port_claims

from .wire import RtuWire, TcpWire

if TYPE_CHECKING:
    from .device import ModbusDevice

T = TypeVar("T")
JOIN_TIMEOUT = 1.0
"""close() waits at most this long for the link thread."""
RECONNECT = 0.2
"""Seconds between two TCP connection attempts."""
TCP_MIN_POLL = 0.002
"""The wait between two polling cycles on TCP when ``poll_period`` is null."""
PARITY = {"N": serial.PARITY_NONE, "E": serial.PARITY_EVEN, "O": serial.PARITY_ODD}


class LinkFailed(Exception):
    """The link thread is not running (never started, stopped, or failed)."""


class ModbusClient(Device):
    """The Modbus link of a station: one master on one RTU line or one TCP connection."""

    TYPE = "modbus.client"
    SHARED_RESOURCE = True
    SAFE_TIMEOUT = 2.0
    PARAMS = (
        Param("transport", "choice", default="rtu", choices=("rtu", "tcp"), doc="rtu (serial line) or tcp"),
        Param("port", "str", default=None, nullable=True,
              doc="rtu: the serial port (/dev/ttyUSB0, /dev/serial/by-id/...)"),
        Param("baudrate", "int", default=19200, minimum=300, maximum=4_000_000, doc="rtu: baud rate"),
        Param("parity", "choice", default="N", choices=("N", "E", "O"), doc="rtu: parity (8 data bits)"),
        Param("stopbits", "int", default=1, minimum=1, maximum=2, doc="rtu: stop bits"),
        Param("host", "str", default="127.0.0.1", doc="tcp: the server's address"),
        Param("tcp_port", "int", default=502, minimum=1, maximum=65535, doc="tcp: the server's port"),
        Param("timeout", unit="s", default=0.1, minimum=0.0, exclusive_minimum=True,
              doc="a reply not complete this long after its request is a timeout"),
        Param("poll_period", unit="s", default=None, nullable=True, minimum=0.0,
              doc="start a polling cycle at most this often (null: as fast as the line allows)"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Any):
        super().__init__(name, params, ctx)
        p = self.params
        if p["transport"] == "rtu" and not p["port"]:
            raise StationError("transport rtu needs a port", key=f"devices.{name}.port")
        self.devices: list[ModbusDevice] = []
        self.wire: RtuWire | TcpWire | None = None
        self._ser: Any = None
        self._lock: PortLock | None = None
        self._jobs: queue.SimpleQueue[tuple[Callable[[Any], Any], Future[Any]]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.failure = ""            # why the thread ended ("" while it runs or never ran)
        self.connect_error = ""      # TCP: the newest failed connection attempt ("" when connected)
        self.cycles = 0
        self._started = 0.0

    @property
    def where(self) -> str:
        p = self.params
        return f"port {p['port']}" if p["transport"] == "rtu" else f"{p['host']}:{p['tcp_port']}"

    def claims(self) -> list[Claim]:
        p = self.params
        if p["transport"] == "rtu":
            return serial_port_claims(p["port"])
        return [Claim(("modbus-tcp", p["host"], p["tcp_port"]), f"Modbus TCP server {p['host']}:{p['tcp_port']}")]

    def attach(self, device: ModbusDevice) -> None:
        """Poll ``device`` (its ``link()`` calls this); a unit id used twice on one link is a StationError."""
        for d in self.devices:
            if d is device:
                return
            if d.unit == device.unit:
                raise StationError(f"unit_id {device.unit} is also device {d.name!r} on link {self.name!r}",
                                   key=f"devices.{device.name}.unit_id")
        self.devices.append(device)

    # ---- lifecycle -------------------------------------------------------------------------
    def on_configure(self) -> None:
        self._open()
        self._stop.clear()
        self.failure = ""
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"modbus-link {self.name}", daemon=True)
        self._thread.start()

    def _open(self) -> None:
        p = self.params
        if p["transport"] == "tcp":
            wire = TcpWire(p["host"], p["tcp_port"], p["timeout"])
            try:
                wire.connect()
            except OSError as exc:
                raise DeviceError(self.name, f"cannot connect to the Modbus TCP server {self.where}: "
                                             f"{exc.strerror or exc}") from None
            self.wire = wire
            return
        port = p["port"]
        if self._lock is None:           # before the port is opened: one another run holds is never touched
            self._lock = lock_port(port, self.name)
        kwargs = dict(baudrate=p["baudrate"], parity=PARITY[p["parity"]], stopbits=p["stopbits"], bytesize=8,
                      timeout=p["timeout"], write_timeout=max(1.0, p["timeout"]))
        try:
            self._ser = open_serial(port, self.name, **kwargs)
        except DeviceError:
            self._release()
            raise
        bits = 1 + 8 + (p["parity"] != "N") + p["stopbits"]
        self.wire = RtuWire(self._ser, p["baudrate"], p["timeout"], bits)

    def on_close(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(JOIN_TIMEOUT)
        if isinstance(self.wire, TcpWire):
            self.wire.close()
        ser, self._ser = self._ser, None
        close_serial(ser)
        self._release()

    def _release(self) -> None:
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()

    def info(self) -> Mapping[str, Any]:
        wire = self.wire
        elapsed = time.monotonic() - self._started if self._started else 0.0
        return {"transport": self.params["transport"], "where": self.where, "cycles": self.cycles,
                "cycles_per_s": round(self.cycles / elapsed, 1) if elapsed > 0 else None,
                "discarded_bytes": wire.discarded if wire else 0, "drained_bytes": wire.drained if wire else 0,
                "failure": self.failure or None}

    # ---- the link thread -------------------------------------------------------------------
    @property
    def running(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive() and not self.failure

    def call(self, fn: Callable[[Any], T], timeout: float) -> T:
        """Run ``fn(wire)`` on the link thread, before its next write or poll; wait at most ``timeout`` seconds.

        Raises :class:`LinkFailed` when the thread is not running, ``TimeoutError`` when it did not finish."""
        if not self.running:
            raise LinkFailed(self.failure or f"the link {self.name!r} is not open")
        fut: Future[T] = Future()
        self._jobs.put((fn, fut))
        deadline = time.monotonic() + timeout
        while True:
            try:
                return fut.result(timeout=0.02)
            except TimeoutError:
                if not self.running:
                    raise LinkFailed(self.failure or f"the link {self.name!r} stopped") from None
                if time.monotonic() >= deadline:
                    raise

    def _run_jobs(self, wire: Any) -> None:
        while True:
            try:
                fn, fut = self._jobs.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                try:
                    fut.set_result(fn(wire))
                except BaseException as exc:  # noqa: BLE001 - handed to the caller
                    fut.set_exception(exc)

    def _run(self) -> None:
        wire = self.wire
        assert wire is not None
        period = self.params["poll_period"]
        if period is None:
            period = TCP_MIN_POLL if isinstance(wire, TcpWire) else 0.0
        tcp = isinstance(wire, TcpWire)
        try:
            while not self._stop.is_set():
                began = time.monotonic()
                try:
                    if tcp and wire.sock is None:   # type: ignore[union-attr]
                        wire.connect()              # type: ignore[union-attr]
                    self.connect_error = ""
                    self._run_jobs(wire)
                    for dev in self.devices:
                        dev.flush_writes(wire)
                        self._run_jobs(wire)
                    for dev in self.devices:
                        dev.poll(wire)
                        self._run_jobs(wire)
                except OSError as exc:
                    if not tcp:
                        raise
                    self.connect_error = f"{self.where}: {exc.strerror or exc}"
                    for dev in self.devices:
                        dev.why = f"the link {self.name!r} is down: {self.connect_error}"
                    self._stop.wait(RECONNECT)
                    continue
                self.cycles += 1
                wait = began + period - time.monotonic()
                if wait > 0:
                    self._stop.wait(wait)
        except Exception as exc:  # noqa: BLE001 - a failed port ends the thread; end_of_scan reports it
            self.failure = f"the link {self.name!r} failed on {self.where}: {type(exc).__name__}: {exc}"
            for dev in self.devices:
                dev.why = self.failure
        finally:
            while True:                            # jobs still queued: refuse them
                try:
                    _fn, fut = self._jobs.get_nowait()
                except queue.Empty:
                    break
                if fut.set_running_or_notify_cancel():
                    fut.set_exception(LinkFailed(self.failure or f"the link {self.name!r} stopped"))

    def end_of_scan(self, t: float) -> Status:
        """FAULT once the link thread failed (the port is gone), quoting why."""
        if self.failure:
            self.fault_reason = self.failure
            return Status.FAULT
        return Status.OK
