"""An emulated ODrive axis speaking CAN simple on a python-can bus, with fault modes.

Contract
--------
* :class:`ODriveEmulator` ``(bus, node_id)`` answers the commands of one node on ``bus`` (any
  python-can bus; in tests a ``virtual`` one) from a daemon thread started by :meth:`start` and
  stopped (bounded join) by :meth:`stop`; it is a context manager. It sends a heartbeat every
  ``heartbeat_period`` (100 ms) and encoder estimates every ``encoder_period`` (10 ms), and
  answers an RTR for encoder estimates.
* Model: set axis state 8 enters closed loop (1 is idle); set input vel sets the target
  [rev/s]; in closed loop the velocity follows it (passthrough: first-order lag ``tau``; vel ramp:
  at most ``ramp_rate`` rev/s^2); out of it the velocity decays to 0. Position integrates.
  Estop sets ``ESTOP_REQUESTED`` and idles; clear errors clears the axis error.
* Fault modes (attributes, settable while running): ``send_heartbeat`` / ``send_encoder``
  False (silent), :meth:`inject_error` (error bits, axis to idle), ``refuse_closed_loop`` (a
  request for closed loop sets ``INVALID_STATE`` and stays idle), ``error_frames`` (an error
  frame with every encoder message), ``watchdog`` [s] (closed loop without set input vel for that
  long: ``WATCHDOG_TIMER_EXPIRED``, idle, like the firmware's axis watchdog).
* ``python -m hilsplc_odrive.emulator --node 1 ...`` runs it in its own process behind a fake
  slcan (LAWICEL) adapter on a pseudo-terminal and prints the pty path on the first line of stdout.
  (:class:`hilsplc_can.slcan_emulator.SlcanAdapter`). Lines on stdin change it while it runs:
  ``heartbeat off|on``, ``encoder off|on``, ``error 0x40``, ``refuse on|off``, the adapter's fault
  modes (``unplug``: close the pty, the adapter is gone; ``bus_off``, ``recover``,
  ``drop_tx on|off``, ``flags 0xA0``: :func:`hilsplc_can.slcan_emulator.adapter_command`), ``quit``;
  end of stdin also quits.
"""
from __future__ import annotations

import argparse
import collections
import math
import sys
import threading
import time
import uuid

import can

from hilsplc.testing import EmulatorThread
from hilsplc_can.slcan_emulator import SlcanAdapter, adapter_command

from . import protocol as p


class ODriveEmulator(EmulatorThread):
    """One emulated ODrive axis on a python-can bus; see the module docstring."""

    def __init__(self, bus: can.BusABC, node_id: int = 0, *, heartbeat_period: float = 0.1,
                 encoder_period: float = 0.01, tau: float = 0.02, ramp_rate: float = 10.0):
        super().__init__()
        self.bus = bus
        self.node_id = node_id
        self.heartbeat_period = heartbeat_period
        self.encoder_period = encoder_period
        self.tau = tau
        self.ramp_rate = ramp_rate
        self.state = p.STATE_IDLE
        self.axis_error = 0
        self.control_mode = p.CONTROL_VELOCITY
        self.input_mode = p.INPUT_PASSTHROUGH
        self.input_vel = 0.0
        self.torque_ff = 0.0
        self.vel = 0.0
        self.pos = 0.0
        self.send_heartbeat = True
        self.send_encoder = True
        self.refuse_closed_loop = False
        self.error_frames = False
        self.watchdog: float | None = None
        self.received: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=10_000)
        self._last_input = time.monotonic()
        self._lock = threading.Lock()

    # ---------------------------------------------------------------- control
    JOIN = 1.0

    def _thread_name(self) -> str:
        return f"odrive-emulator-{self.node_id}"

    def inject_error(self, bits: int) -> None:
        """Set axis error ``bits`` and drop to idle, as the firmware does on a fault."""
        with self._lock:
            self.axis_error |= bits
            self.state = p.STATE_IDLE

    def commands(self, cmd_id: int) -> list[bytes]:
        """The payloads received for ``cmd_id`` so far."""
        return [d for c, d in list(self.received) if c == cmd_id]

    # ---------------------------------------------------------------- the loop
    def _run(self) -> None:
        now = time.monotonic()
        next_hb = now
        next_enc = now
        last = now
        while not self._stop.is_set():
            timeout = max(0.0, min(next_hb, next_enc) - time.monotonic())
            try:
                msg = self.bus.recv(timeout=min(timeout, 0.01))
            except (can.CanError, OSError):
                return
            if msg is not None:
                self._handle(msg)
            now = time.monotonic()
            self._advance(now - last, now)
            last = now
            if now >= next_enc:
                next_enc = max(next_enc + self.encoder_period, now)
                if self.send_encoder:
                    self._send(p.ENCODER_ESTIMATES, p.encoder_estimates(self.pos, self.vel))
                if self.error_frames:
                    self._send_error_frame()
            if now >= next_hb:
                next_hb = max(next_hb + self.heartbeat_period, now)
                if self.send_heartbeat:
                    self._send(p.HEARTBEAT, p.heartbeat(self.axis_error, self.state))

    def _advance(self, dt: float, now: float) -> None:
        with self._lock:
            if self.state == p.STATE_CLOSED_LOOP and self.watchdog is not None \
                    and now - self._last_input > self.watchdog:
                self.axis_error |= 0x800
                self.state = p.STATE_IDLE
            target = self.input_vel if self.state == p.STATE_CLOSED_LOOP else 0.0
            if self.state == p.STATE_CLOSED_LOOP and self.input_mode == p.INPUT_VEL_RAMP:
                step = self.ramp_rate * dt
                self.vel += max(-step, min(step, target - self.vel))
            else:
                self.vel += (target - self.vel) * (1.0 - math.exp(-dt / self.tau))
            self.pos += self.vel * dt

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id:
            return
        node, cmd = p.split_id(msg.arbitration_id)
        if node != self.node_id:
            return
        data = bytes(msg.data)
        self.received.append((cmd, data))
        if msg.is_remote_frame:
            if cmd == p.ENCODER_ESTIMATES:
                self._send(p.ENCODER_ESTIMATES, p.encoder_estimates(self.pos, self.vel))
            return
        with self._lock:
            if cmd == p.SET_AXIS_STATE and len(data) >= 4:
                want = int.from_bytes(data[:4], "little")
                if want == p.STATE_CLOSED_LOOP:
                    if self.refuse_closed_loop or self.axis_error:
                        self.axis_error |= 0x1
                        self.state = p.STATE_IDLE
                    else:
                        self.state = want
                        self._last_input = time.monotonic()
                elif want == p.STATE_IDLE:
                    self.state = want
            elif cmd == p.SET_INPUT_VEL and len(data) == 8:
                vel, ff = p._FF.unpack(data)
                self.input_vel, self.torque_ff = vel, ff
                self._last_input = time.monotonic()
            elif cmd == p.SET_CONTROLLER_MODE and len(data) == 8:
                self.control_mode, self.input_mode = p._II.unpack(data)
            elif cmd == p.ESTOP:
                self.axis_error |= 0x4000
                self.state = p.STATE_IDLE
            elif cmd == p.CLEAR_ERRORS:
                self.axis_error = 0

    def _send(self, cmd: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=p.frame_id(self.node_id, cmd), data=data,
                                      is_extended_id=False))
        except (can.CanError, OSError):
            pass

    def _send_error_frame(self) -> None:
        try:
            self.bus.send(can.Message(is_error_frame=True, arbitration_id=0x4, data=bytes(8)))
        except (can.CanError, OSError):
            pass


def _apply(line: str, emu: ODriveEmulator, adapter: SlcanAdapter) -> bool:
    """Apply one stdin command; False to quit."""
    words = line.split()
    if not words:
        return True
    on = len(words) > 1 and words[1] == "on"
    if words[0] == "quit":
        return False
    if words[0] == "heartbeat":
        emu.send_heartbeat = on
    elif words[0] == "encoder":
        emu.send_encoder = on
    elif words[0] == "refuse":
        emu.refuse_closed_loop = on
    elif words[0] == "error" and len(words) > 1:
        emu.inject_error(int(words[1], 0))
    else:
        try:
            known = adapter_command(adapter, words)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            return True
        if not known:
            print(f"unknown command {line.strip()!r}", file=sys.stderr, flush=True)
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilsplc_odrive.emulator",
                                 description="An emulated ODrive axis behind a fake slcan adapter on a pty.")
    ap.add_argument("--node", type=lambda s: int(s, 0), default=0, help="node id (0..0x3F)")
    ap.add_argument("--no-heartbeat", action="store_true", help="never send a heartbeat")
    ap.add_argument("--axis-error", type=lambda s: int(s, 0), default=0, help="start with these axis error bits")
    ap.add_argument("--refuse-closed-loop", action="store_true", help="refuse to enter closed loop")
    ap.add_argument("--watchdog", type=float, default=None, help="axis watchdog timeout [s]")
    ap.add_argument("--ramp-rate", type=float, default=10.0, help="vel ramp rate [rev/s^2]")
    args = ap.parse_args(argv)
    channel = f"odrive-emulator-{uuid.uuid4().hex}"
    with SlcanAdapter(channel) as adapter:
        emu_bus = can.Bus(interface="virtual", channel=channel)
        emu = ODriveEmulator(emu_bus, args.node, ramp_rate=args.ramp_rate)
        emu.send_heartbeat = not args.no_heartbeat
        emu.refuse_closed_loop = args.refuse_closed_loop
        emu.watchdog = args.watchdog
        if args.axis_error:
            emu.inject_error(args.axis_error)
        emu.start()
        print(adapter.port, flush=True)
        try:
            for line in sys.stdin:
                if not _apply(line, emu, adapter):
                    break
        except KeyboardInterrupt:
            pass
        emu.stop()
        emu_bus.shutdown()
    return 0


__all__ = ["ODriveEmulator", "main"]

if __name__ == "__main__":
    raise SystemExit(main())
