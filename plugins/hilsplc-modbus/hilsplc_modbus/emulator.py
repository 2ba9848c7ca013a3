"""A Modbus emulator: a load-cell amplifier (unit 1), a wheel drive (unit 2) and a carriage drive (unit 3),
over RTU on a pseudo-terminal or over TCP on 127.0.0.1, with fault modes.

In-process::

    with ModbusEmulator() as emu:                 # RTU on a pty: emu.port; ModbusEmulator(tcp=True): emu.tcp_port
        emu.set_mode(1, silent=True)              # also exception=2, slow=0.3 (seconds late)
        emu.fault = True                          # the load cell's status fault bit (stale: its stale bit)

As a process (prints the port, ``/dev/pts/N`` or ``127.0.0.1:PORT``, then ``ready``; commands on stdin)::

    python -m hilsplc_modbus.emulator [--tcp [--tcp-port N]] [--baudrate 115200] [--force 4.33] [--no-physics]

Register map (the one of ``stations/modbus-example.yaml``):

* unit 1, load cell: input register 0 ``F`` int16 [0.01 N]; holding registers 2..3 ``T`` float32 [N m]
  (big word order, the wheel torque ``F r``); input register 10 status (bit 0 fault, bit 1 stale);
* unit 2, wheel drive: holding 100..101 ``omega_cmd`` int32 [0.001 rad/s] (big word order); input
  200..201 ``omega`` int32 [0.001 rad/s], following the command with the motor lag ``tau_motor``; coils
  0..2 (plain storage, e.g. an enable) and discrete inputs 0 (1: ready) and 1 (0);
* unit 3, carriage drive: holding 300..301 ``v_cmd`` int32 [1 um/s]; input 400..401 ``v`` [1 um/s], following
  with the servo lag ``tau_servo``.

Physics: with the rig emulator installed (plugin hilsplc-rig-emulator), ``F`` is
:class:`hilsplc_rig_emulator.physics.SoilPhysics`'s measured drawbar pull at the drives' actual ``v`` and
``omega`` (``sim.testbed``'s Toyoura sand and defaults), stepped every ``STEP`` seconds of wall time, plus
``force``; without it (or ``physics=False``) ``F`` is ``force``. So a HILS loop closed through units 1-3 is
physically consistent, as the emulated rig's.

Contract: one background thread owns the pty master (or the listening socket and its connections) and the
model. Requests are decoded and replies built by pymodbus's framers and PDU classes (an implementation
independent of the plugin's own wire code). Unknown units are ignored (RTU: no reply, as on a bus). A
reply is sent after the line time of request and reply at ``baudrate`` and the 3.5-character silence before
it (RTU, ``pace``: the requests one after the other, as on a line), plus ``slow``
seconds; a ``silent`` unit never answers; ``exception=N`` answers every request with exception code N.
An address outside a unit's map is exception 2. ``writes`` counts accepted writes per unit.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymodbus.framer import FramerRTU, FramerSocket
from pymodbus.pdu import DecodePDU, ExceptionResponse, ModbusPDU
from pymodbus.pdu import bit_message as B
from pymodbus.pdu import register_message as R

from hilsplc.testing import EmulatorThread, close_fds, open_raw_pty

STEP = 0.001
"""Seconds between two model steps."""
STATUS_FAULT, STATUS_STALE = 0x0001, 0x0002


@dataclass
class Unit:
    """One emulated server: its registers (16-bit values by table and address) and its fault modes."""

    tables: dict[str, dict[int, int]]
    silent: bool = False
    exception: int = 0
    slow: float = 0.0
    writes: int = 0
    requests: int = 0
    replies: list[float] = field(default_factory=list)


def _int32(value: float) -> tuple[int, int]:
    raw = int(round(value)) & 0xFFFFFFFF
    return raw >> 16, raw & 0xFFFF


def _from_int32(hi: int, lo: int) -> int:
    raw = (hi << 16) | lo
    return raw - (1 << 32) if raw & 0x80000000 else raw


class ModbusEmulator(EmulatorThread):
    """The three units on RTU (a pty) or TCP; see the module docstring."""

    def __init__(self, *, tcp: bool = False, tcp_port: int = 0, baudrate: int = 115200, pace: bool = True,
                 physics: bool = True, force: float = 0.0, **rig: Any):
        super().__init__()
        self.tcp, self.tcp_port, self.baudrate, self.pace = tcp, tcp_port, baudrate, pace
        self.force = float(force)
        self.fault = False
        self.stale = False
        self._lock = threading.Lock()
        self.units = {
            1: Unit({"input": {0: 0, 10: 0}, "holding": {2: 0, 3: 0}}),
            2: Unit({"holding": {100: 0, 101: 0}, "input": {200: 0, 201: 0},
                     "coil": {0: 0, 1: 0, 2: 0}, "discrete": {0: 1, 1: 0}}),
            3: Unit({"holding": {300: 0, 301: 0}, "input": {400: 0, 401: 0}}),
        }
        self.omega = self.v = 0.0
        self.F = 0.0
        self.soil: Any = None
        self.r = 0.1
        self._tau = (0.02, 0.05)
        if physics:
            try:
                from hilsplc_rig_emulator.physics import RigParams, SoilPhysics
            except ImportError:   # the simple model: F = force
                pass
            else:
                params = RigParams.from_mapping(rig)
                self.soil = SoilPhysics(params)
                self.r = params.r
                self._tau = (params.tau_motor, params.tau_servo)
        self.port = ""
        self._master = self._slave = -1
        self._server: socket.socket | None = None
        self._conns: dict[socket.socket, bytearray] = {}
        self._rtu_in = bytearray()
        self._due: list[tuple[float, Any, ModbusPDU, Any]] = []  # (when, connection (None: the pty), request, framer)
        self._busy_until = 0.0
        self._decoder = DecodePDU(is_server=True)
        self._rtu = FramerRTU(self._decoder)
        self._sock = FramerSocket(self._decoder)
        self._update(0.0)

    # ---- control (any thread) ---------------------------------------------------------------
    def set_mode(self, unit: int | None = None, *, silent: bool | None = None, exception: int | None = None,
                 slow: float | None = None) -> None:
        """Set the fault modes of ``unit`` (None: every unit)."""
        with self._lock:
            for k, u in self.units.items():
                if unit is None or k == unit:
                    if silent is not None:
                        u.silent = silent
                    if exception is not None:
                        u.exception = exception
                    if slow is not None:
                        u.slow = slow

    def registers(self, unit: int, table: str, address: int, count: int = 1) -> list[int]:
        """The current values of registers ``address..address+count-1``."""
        with self._lock:
            regs = self.units[unit].tables[table]
            return [regs[a] for a in range(address, address + count)]

    @property
    def omega_cmd(self) -> float:
        """The wheel drive's command [rad/s]."""
        return _from_int32(*self.registers(2, "holding", 100, 2)) * 0.001

    # ---- the model ----------------------------------------------------------------------------
    def _update(self, dt: float) -> None:
        with self._lock:
            u2, u3 = self.units[2].tables, self.units[3].tables
            omega_cmd = _from_int32(u2["holding"][100], u2["holding"][101]) * 0.001
            v_cmd = _from_int32(u3["holding"][300], u3["holding"][301]) * 1e-6
            for name, cmd, tau in (("omega", omega_cmd, self._tau[0]), ("v", v_cmd, self._tau[1])):
                x = getattr(self, name)
                gain = 1.0 if tau <= 0 else -math.expm1(-dt / tau)
                setattr(self, name, x + (cmd - x) * gain)
            if self.soil is not None and dt > 0:
                self.soil.step(dt, self.v, self.omega)
            F = (self.soil.f_meas if self.soil is not None else 0.0) + self.force
            F = F if math.isfinite(F) else 0.0
            self.F = F
            u1 = self.units[1].tables
            u1["input"][0] = int(round(max(-32768, min(32767, F * 100)))) & 0xFFFF
            t_bytes = struct.pack(">f", F * self.r)
            u1["holding"][2], u1["holding"][3] = int.from_bytes(t_bytes[:2], "big"), int.from_bytes(t_bytes[2:], "big")
            u1["input"][10] = (STATUS_FAULT if self.fault else 0) | (STATUS_STALE if self.stale else 0)
            u2["input"][200], u2["input"][201] = _int32(self.omega * 1000)
            u3["input"][400], u3["input"][401] = _int32(self.v * 1e6)

    # ---- requests -----------------------------------------------------------------------------
    def _serve(self, req: ModbusPDU) -> ModbusPDU | None:
        """The reply to one decoded request (None: no reply)."""
        with self._lock:
            unit = self.units.get(req.dev_id)
            if unit is None or unit.silent:
                return None
            unit.requests += 1
            fc = req.function_code
            if unit.exception:
                return self._exc(req, unit.exception)
            table = {1: "coil", 2: "discrete", 3: "holding", 4: "input", 5: "coil", 6: "holding", 15: "coil",
                     16: "holding"}.get(fc)
            if table is None:
                return self._exc(req, 1)
            regs = unit.tables.get(table, {})
            if fc in (1, 2, 3, 4):
                addrs = range(req.address, req.address + req.count)
                if not all(a in regs for a in addrs):
                    return self._exc(req, 2)
                values = [regs[a] for a in addrs]
                dev, tid = req.dev_id, req.transaction_id
                if fc == 1:
                    return B.ReadCoilsResponse(bits=[bool(v) for v in values], dev_id=dev, transaction_id=tid)
                if fc == 2:
                    return B.ReadDiscreteInputsResponse(bits=[bool(v) for v in values], dev_id=dev,
                                                        transaction_id=tid)
                if fc == 3:
                    return R.ReadHoldingRegistersResponse(registers=values, dev_id=dev, transaction_id=tid)
                return R.ReadInputRegistersResponse(registers=values, dev_id=dev, transaction_id=tid)
            new = [int(b) for b in req.bits] if fc in (5, 15) else list(req.registers)
            if not all(a in regs for a in range(req.address, req.address + len(new))):
                return self._exc(req, 2)
            for k, v in enumerate(new):
                regs[req.address + k] = v
            unit.writes += 1
            dev, tid, address = req.dev_id, req.transaction_id, req.address
            if fc == 5:
                return B.WriteSingleCoilResponse(bits=[bool(new[0])], dev_id=dev, transaction_id=tid, address=address)
            if fc == 6:
                return R.WriteSingleRegisterResponse(registers=new, dev_id=dev, transaction_id=tid, address=address)
            if fc == 15:
                return B.WriteMultipleCoilsResponse(count=len(new), dev_id=dev, transaction_id=tid, address=address)
            return R.WriteMultipleRegistersResponse(count=len(new), dev_id=dev, transaction_id=tid, address=address)

    @staticmethod
    def _exc(req: ModbusPDU, code: int) -> ModbusPDU:
        reply = ExceptionResponse(req.function_code, code)
        reply.dev_id, reply.transaction_id = req.dev_id, req.transaction_id
        return reply

    def _delay(self, req: ModbusPDU, request_len: int) -> float:
        unit = self.units.get(req.dev_id)
        count = getattr(req, "count", 0) or 0
        fc = req.function_code
        reply_len = 5 + (2 * count if fc in (3, 4) else (count + 7) // 8) if fc in (1, 2, 3, 4) else 8
        gap = 3.5 * 11 / self.baudrate if self.baudrate <= 19200 else 0.00175   # the silence before the reply
        line = (request_len + reply_len) * 11 / self.baudrate + gap if self.pace and not self.tcp else 0.0
        return line + (unit.slow if unit is not None else 0.0)

    def _handle(self, data: bytearray, framer: Any, conn: Any) -> None:
        """Decode the requests in ``data``; each is served (and its write applied) when its reply is due: one
        after the other, as a server that works through its requests in turn."""
        while data:
            try:
                used, req = framer.handleFrame(bytes(data), 0, 0)
            except Exception:  # noqa: BLE001 - a request pymodbus cannot decode: drop it
                data.clear()
                return
            if not used:
                return
            del data[:used]
            if req is None:
                continue
            when = max(time.monotonic(), self._busy_until) + self._delay(req, used)
            self._busy_until = when
            self._due.append((when, conn, req, framer))

    # ---- the thread -----------------------------------------------------------------------------
    def _open(self) -> None:
        if self.tcp:
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind(("127.0.0.1", self.tcp_port))
            srv.listen(4)
            srv.setblocking(False)
            self._server = srv
            self.tcp_port = srv.getsockname()[1]
            self.port = f"127.0.0.1:{self.tcp_port}"
        else:
            self._master, self._slave, self.port = open_raw_pty()

    def _close(self) -> None:
        for conn in list(self._conns):
            conn.close()
        self._conns.clear()
        if self._server is not None:
            self._server.close()
            self._server = None
        close_fds(self._master, self._slave)
        self._master = self._slave = -1

    def _thread_name(self) -> str:
        return f"modbus-emulator {self.port}"

    def _send(self, conn: Any, frame: bytes) -> None:
        try:
            if conn is None:
                os.write(self._master, frame)
            else:
                conn.sendall(frame)
        except (BlockingIOError, InterruptedError):
            pass                       # the client does not read: dropped, as on a line
        except OSError:
            if conn is not None:
                self._conns.pop(conn, None)
                conn.close()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            wait = STEP if not self._due else max(0.0, min(STEP, self._due[0][0] - now))
            watch: list[Any] = [self._server, *self._conns] if self.tcp else [self._master]
            try:
                ready, _, _ = select.select(watch, [], [], wait)
            except (OSError, ValueError):
                return
            for r in ready:
                if r is self._server and self._server is not None:
                    try:
                        conn, _ = self._server.accept()
                    except OSError:
                        continue
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self._conns[conn] = bytearray()
                    continue
                try:
                    data = os.read(r, 4096) if r == self._master else r.recv(4096)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    if r == self._master:
                        return
                    data = b""
                if not data and r != self._master:
                    self._conns.pop(r, None)
                    r.close()
                    continue
                if r == self._master:
                    self._rtu_in += data
                    self._handle(self._rtu_in, self._rtu, None)
                else:
                    buf = self._conns[r]
                    buf += data
                    self._handle(buf, self._sock, r)
            now = time.monotonic()
            while self._due and self._due[0][0] <= now:
                _, conn, req, framer = self._due.pop(0)
                reply = self._serve(req)
                if reply is not None:
                    self._send(conn, framer.buildFrame(reply))
            if now - last >= STEP:
                self._update(now - last)
                last = now


def command(emu: ModbusEmulator, line: str) -> str:
    """Apply one stdin command; the answer line (``ok ...`` or ``error ...``)."""
    words = line.split()
    try:
        if not words:
            return "error empty command"
        cmd, args = words[0], words[1:]
        unit = int(args[1]) if len(args) > 1 and cmd in ("silence", "exception", "slow") else None
        if cmd == "silence":
            emu.set_mode(unit, silent=args[0] == "on")
        elif cmd == "exception":
            emu.set_mode(unit, exception=0 if args[0] == "off" else int(args[0]))
        elif cmd == "slow":
            emu.set_mode(unit, slow=float(args[0]))
        elif cmd in ("fault", "stale"):
            setattr(emu, cmd, args[0] == "on")
        elif cmd == "force":
            emu.force = float(args[0])
        elif cmd == "get":
            regs = emu.registers(int(args[0]), args[1], int(args[2]), int(args[3]) if len(args) > 3 else 1)
            return f"ok {line.strip()} = {' '.join(map(str, regs))}"
        elif cmd == "state":
            return f"ok state omega={emu.omega:.6g} v={emu.v:.6g} F={emu.F:.6g} omega_cmd={emu.omega_cmd:.6g}"
        else:
            return f"error unknown command {cmd!r} (silence, exception, slow, fault, stale, force, get, state)"
    except (IndexError, ValueError, KeyError) as exc:
        return f"error {line.strip()!r}: {exc!r}"
    return f"ok {line.strip()}"


def main(argv: list[str] | None = None) -> int:
    """Command line: serve until stdin closes, SIGTERM or Ctrl-C; print the port, then ``ready``."""
    ap = argparse.ArgumentParser(prog="python -m hilsplc_modbus.emulator",
                                 description="Modbus load cell (unit 1), wheel drive (2) and carriage (3), "
                                             "over RTU on a pseudo-terminal or TCP on 127.0.0.1.")
    ap.add_argument("--tcp", action="store_true", help="serve Modbus TCP on 127.0.0.1 instead of RTU on a pty")
    ap.add_argument("--tcp-port", type=int, default=0, help="TCP port (default: a free one)")
    ap.add_argument("--baudrate", type=int, default=115200, help="RTU: the line speed it paces replies to")
    ap.add_argument("--no-pace", action="store_true", help="RTU: reply at once, not at the line's speed")
    ap.add_argument("--force", type=float, default=0.0, help="N added to the load cell's force (the whole force "
                                                             "without physics)")
    ap.add_argument("--no-physics", action="store_true", help="the force is --force, not the soil's")
    args = ap.parse_args(argv)
    emu = ModbusEmulator(tcp=args.tcp, tcp_port=args.tcp_port, baudrate=args.baudrate, pace=not args.no_pace,
                         physics=not args.no_physics, force=args.force)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with emu:
        print(emu.port, flush=True)
        print("ready", flush=True)
        try:
            for line in sys.stdin:
                if line.strip() in ("quit", "exit"):
                    break
                print(command(emu, line), flush=True)
            else:
                while True:           # stdin closed (run in the background): serve until a signal
                    time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
