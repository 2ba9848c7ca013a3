"""An emulated CiA 402 velocity drive (a canopen ``LocalNode``), in-process or behind a fake slcan adapter.

Contract
--------
* :class:`DriveEmulator` joins a python-can bus (``interface``/``channel``; ``virtual`` in
  tests) with its own canopen Network and serves node ``node_id`` from the plugin's EDS: SDO
  server, NMT slave with the producer heartbeat (0x1017), EMCY producer. It ties its PDOs to
  the object dictionary itself: the maps the master wrote by SDO are read when the master
  starts the node (NMT OPERATIONAL) and whenever a 0x1400-0x1BFF write changed them; an RPDO
  sets the controlword / target velocity; each SYNC sends the synchronous TPDOs with the
  statusword and actual values. A tick thread (``tick`` s) runs a first-order lag of the
  velocity to the target (time constant ``tau``; ``quick_stop_tau`` in QUICK STOP ACTIVE or
  when disabled), integrates the position, and watches hilsplc's heartbeat: when the consumer
  heartbeat (0x1016:1, armed from the first heartbeat after it is written) expires in
  OPERATION ENABLED, the drive sends EMCY 0x8130 and executes 0x6007 (quick stop).
  ``velocity`` / ``position`` / ``statusword`` are its state, for tests.
* Fault modes (``faults`` at construction, :meth:`inject` at any time): ``no_heartbeat``
  (the producer stops), ``emcy`` (EMCY 0x2310 and FAULT), ``refuse_enable`` (enable operation
  is ignored), ``mode_rejected`` (0x6061 stays 0), ``fault`` (FAULT with 0x603F = 0x5530,
  an EMCY; a fault reset clears it), ``no_tpdo`` (SYNCs are not answered).
* ``python -m hilsplc_cia402.emulator --node 2 [--fault MODE ...]`` runs one behind the fake
  slcan adapter :class:`hilsplc_can.slcan_emulator.SlcanAdapter`, prints the
  pty path on its first line and then ``vel=<counts/s> sw=0x....`` lines every ``--print-every``
  seconds; lines on stdin switch the adapter's fault modes (``bus_off``, ``recover``,
  ``drop_tx on|off``, ``flags 0xA0``, ``unplug``: :func:`hilsplc_can.slcan_emulator.adapter_command`)
  and the drive's (``inject MODE``); it stops on SIGTERM / SIGINT (not at the end of stdin).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can
import canopen

from hilsplc_can.slcan_emulator import SlcanAdapter, adapter_command

from . import cia402 as c

EDS = Path(__file__).with_name("data") / "cia402-generic.eds"
FAULT_MODES = ("no_heartbeat", "emcy", "refuse_enable", "mode_rejected", "fault", "no_tpdo")

SOD, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = (
    c.SW_VALUES[n] for n in ("SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
                             "QUICK STOP ACTIVE", "FAULT"))


class DriveEmulator:
    """One emulated CiA 402 drive; see the module docstring."""

    def __init__(self, channel: Any, node_id: int = 2, *, interface: str = "virtual", faults: Iterable[str] = (),
                 tau: float = 0.02, quick_stop_tau: float = 0.01, tick: float = 0.002, heartbeat_ms: int = 50):
        self.node_id = node_id
        self.faults = set(faults)
        unknown = self.faults - set(FAULT_MODES)
        if unknown:
            raise ValueError(f"unknown fault mode(s) {sorted(unknown)} (modes: {', '.join(FAULT_MODES)})")
        self.tau, self.quick_stop_tau, self.tick = tau, quick_stop_tau, tick
        self.state = SOD
        self.controlword = 0
        self.target = 0
        self.mode = 0
        self.mode_display = 0
        self.error_code = 0
        self.velocity = 0.0
        self.position = 0.0
        self.consumer_ms = 0
        self.consumer_producer = 0
        self.abort_option = 1
        self.last_master_heartbeat: float | None = None
        self.heartbeat_expired = False
        self.syncs = 0
        self.tpdo_maps_written = 0
        self._lock = threading.RLock()
        self._maps_dirty = True
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05      # close() returns within this
        self.network.connect(interface=interface, channel=channel, receive_own_messages=False)
        self.node = self.network.create_node(node_id, str(EDS))
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        assert self.node.rpdo.map is not None and self.node.tpdo.map is not None
        for pdo_map in self.node.rpdo.map.values():
            pdo_map.add_callback(self._on_rpdo)
        self.network.subscribe(0, self._on_nmt)
        self.network.subscribe(c.SYNC_ID, self._on_sync)
        self.network.subscribe(0x700 + c.MASTER_NODE_ID, self._on_master_heartbeat)
        self.node.nmt.state = "PRE-OPERATIONAL"
        self.node.sdo[c.OBJ_PRODUCER_HEARTBEAT].raw = heartbeat_ms  # type: ignore[union-attr]  # a VAR
        if "fault" in self.faults:
            self._enter_fault(0x5530)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"cia402-emulator-{node_id}", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- faults

    def inject(self, mode: str) -> None:
        """Switch a fault mode on now."""
        if mode not in FAULT_MODES:
            raise ValueError(f"unknown fault mode {mode!r} (modes: {', '.join(FAULT_MODES)})")
        with self._lock:
            self.faults.add(mode)
            if mode == "no_heartbeat":
                self.node.nmt.stop_heartbeat()
            elif mode == "emcy":
                self._enter_fault(0x2310)
            elif mode == "fault":
                self._enter_fault(0x5530)

    def _enter_fault(self, code: int) -> None:
        self.state = FAULT
        self.error_code = code
        if self.node.network is not None:
            try:
                self.node.emcy.send(code, 0x01)
            except (can.CanError, RuntimeError):
                pass

    # ---------------------------------------------------------------- object dictionary

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self._lock:
            values = {c.OBJ_STATUSWORD: self.state, c.OBJ_CONTROLWORD: self.controlword,
                      c.OBJ_VELOCITY: int(round(self.velocity)), c.OBJ_POSITION: int(round(self.position)) & 0xFFFFFFFF,
                      c.OBJ_TARGET_VELOCITY: self.target, c.OBJ_MODE_DISPLAY: self.mode_display,
                      c.OBJ_MODE: self.mode, c.OBJ_ERROR_CODE: self.error_code, c.OBJ_ABORT_OPTION: self.abort_option}
            if index == c.OBJ_POSITION:
                return int(round(self.position))
            return values.get(index)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        with self._lock:
            if index == c.OBJ_CONTROLWORD:
                self._controlword(value)
            elif index == c.OBJ_TARGET_VELOCITY:
                self.target = value
            elif index == c.OBJ_MODE:
                self.mode = value
                if "mode_rejected" not in self.faults and value in c.MODE_NAMES:
                    self.mode_display = value
            elif index == c.OBJ_ABORT_OPTION:
                self.abort_option = value
            elif index == c.OBJ_CONSUMER_HEARTBEAT and subindex == 1:
                self.consumer_ms = value & 0xFFFF
                self.consumer_producer = (value >> 16) & 0x7F
                self.last_master_heartbeat = None
                self.heartbeat_expired = False
            elif index == c.OBJ_PRODUCER_HEARTBEAT:
                if "no_heartbeat" not in self.faults:
                    self.node.nmt.on_write(index=index, data=data)
            elif 0x1400 <= index <= 0x1BFF:
                self._maps_dirty = True
                self.tpdo_maps_written += 0x1800 <= index


    def _controlword(self, cw: int) -> None:
        old, self.controlword = self.controlword, cw
        s = self.state
        if s == FAULT:
            if cw & 0x80 and not old & 0x80:
                self.faults.discard("fault")
                self.faults.discard("emcy")
                self.state, self.error_code = SOD, 0
            return
        if cw & 0x02 == 0:                                     # disable voltage
            self.state = SOD
        elif cw & 0x06 == 0x02:                                # quick stop
            self.state = QUICK_STOP if s == ENABLED else (s if s == QUICK_STOP else SOD)
        elif cw & 0x87 == 0x06:                                # shutdown
            if s in (SOD, SWITCHED_ON, ENABLED):
                self.state = READY
        elif cw & 0x8F == 0x07:                                # switch on / disable operation
            if s in (READY, ENABLED):
                self.state = SWITCHED_ON
        elif cw & 0x8F == 0x0F:                                # enable operation
            if s == SWITCHED_ON and "refuse_enable" not in self.faults:
                self.state = ENABLED

    def _on_rpdo(self, pdo_map: Any) -> None:
        with self._lock:
            for var in pdo_map:
                if var.index == c.OBJ_CONTROLWORD:
                    self._controlword(var.raw)
                elif var.index == c.OBJ_TARGET_VELOCITY:
                    self.target = var.raw

    # ---------------------------------------------------------------- NMT, SYNC, heartbeat

    def _read_maps(self) -> None:
        self._maps_dirty = False
        self.node.rpdo.read()
        self.node.tpdo.read()

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) >= 2 and data[0] == 0x01 and data[1] in (0, self.node_id):
            with self._lock:
                self._read_maps()

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.last_master_heartbeat = time.monotonic()

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.syncs += 1
            if self.node.nmt.state != "OPERATIONAL" or "no_tpdo" in self.faults:
                return
            if self._maps_dirty:
                self._read_maps()
            values = {c.OBJ_STATUSWORD: self.state, c.OBJ_VELOCITY: int(round(self.velocity)),
                      c.OBJ_POSITION: int(round(self.position)), c.OBJ_MODE_DISPLAY: self.mode_display,
                      c.OBJ_ERROR_CODE: self.error_code}
            assert self.node.tpdo.map is not None
            maps = [m for m in self.node.tpdo.map.values() if m.enabled and 1 <= (m.trans_type or 0) <= 240]
            for m in maps:
                for var in m:
                    var.raw = values.get(var.index, 0)
        for m in maps:
            try:
                m.transmit()
            except (can.CanError, RuntimeError):
                pass

    # ---------------------------------------------------------------- model

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self.tick):
            now = time.monotonic()
            dt, last = now - last, now
            with self._lock:
                self._watch_master(now)
                if self.state == ENABLED and self.mode_display in c.MODE_NAMES:
                    goal, tau = float(self.target), self.tau
                else:
                    goal, tau = 0.0, self.quick_stop_tau
                self.velocity += (goal - self.velocity) * (1.0 - math.exp(-dt / tau))
                if abs(self.velocity) < 1e-3:
                    self.velocity = 0.0
                self.position += self.velocity * dt

    def _watch_master(self, now: float) -> None:
        if not self.consumer_ms or self.last_master_heartbeat is None or self.heartbeat_expired:
            return
        if now - self.last_master_heartbeat > self.consumer_ms / 1000.0:
            self.heartbeat_expired = True
            if self.state == ENABLED:
                try:
                    self.node.emcy.send(0x8130, 0x11)
                except (can.CanError, RuntimeError):
                    pass
                if self.abort_option == c.ABORT_QUICK_STOP:
                    self.state = QUICK_STOP
                elif self.abort_option == 2:
                    self.state = SOD
                else:
                    self.state, self.error_code = FAULT, 0x8130

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.node.nmt.stop_heartbeat()
        self.network.disconnect()

    def __enter__(self) -> DriveEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _commands(adapter: SlcanAdapter, emu: DriveEmulator) -> None:
    """Apply the fault-mode lines of stdin (see the module docstring); errors go to stderr."""
    for line in sys.stdin:
        words = line.split()
        try:
            if words[:1] == ["inject"] and len(words) == 2:
                emu.inject(words[1])
            elif words and not adapter_command(adapter, words):
                raise ValueError(f"unknown command {line.strip()!r}")
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m hilsplc_cia402.emulator``: a drive behind a fake slcan adapter; prints the pty."""
    ap = argparse.ArgumentParser(description="An emulated CiA 402 drive behind a fake slcan adapter on a pty.")
    ap.add_argument("--node", type=int, default=2, help="node id (default 2)")
    ap.add_argument("--fault", action="append", default=[], choices=FAULT_MODES, help="a fault mode (repeatable)")
    ap.add_argument("--tau", type=float, default=0.02, help="velocity time constant [s]")
    ap.add_argument("--print-every", type=float, default=0.02, help="state line period [s]")
    args = ap.parse_args(argv)
    channel = f"cia402-emulator-{os.getpid()}"
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    with SlcanAdapter(channel) as adapter, DriveEmulator(channel, args.node, faults=args.fault, tau=args.tau) as emu:
        print(adapter.port, flush=True)
        threading.Thread(target=_commands, args=(adapter, emu), daemon=True, name="cia402-stdin").start()
        while not stop.wait(args.print_every):
            print(f"vel={emu.velocity:.3f} sw=0x{emu.state:04X} target={emu.target}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
