"""A DBC node on a python-can bus, for tests and benches without hardware, with fault modes.

:class:`DbcEmulator` plays one node of a DBC file (``node``; default the first sender of the
file's first message): it sends that node's messages at their DBC cycle times (100 ms when the
DBC gives none), one frame per multiplexer value per cycle for a multiplexed message, with the
signal values of :meth:`DbcEmulator.set` (DBC units; default the initial value, else 0; a value
outside the DBC range is sent as it is, for the out-of-range fault), and it decodes every other
message of the DBC it receives (``received``: message name -> the newest decoded signals).

Fault modes (change them at any time): ``missing`` (message names not sent), ``bad_dlc``
(message names sent one byte short), ``error_frames`` (an error frame with every cycle:
python-can's ``virtual`` carries them, LAWICEL does not), and :meth:`DbcEmulator.unplug`
(stops sending; behind the fake adapter it also closes the pseudo-terminal).

Run one in another process behind the fake slcan adapter of the bus plugin
(:class:`hilsplc_can.slcan_emulator.SlcanAdapter`) with

    python -m hilsplc_can_dbc.emulator --dbc FILE [--node N] [--set MSG.SIG=VALUE ...]

which prints the pty path on its first line, then takes commands on stdin, one a line:
``set MSG.SIG VALUE``, ``missing MSG``, ``present MSG``, ``bad_dlc MSG``, ``good_dlc MSG``,
``received MSG`` (answered ``ok received MSG SIG=VALUE ...`` with the newest decoded frame of a
message the node receives, ``none`` before the first),
``unplug`` (the emulator stops and the adapter's pty is closed), and the adapter's other fault
modes ``bus_off``, ``recover``, ``drop_tx on|off``, ``flags 0xA0``, ``inject HEX`` (raw bytes to the host)
(:func:`hilsplc_can.slcan_emulator.adapter_command`); each is answered ``ok LINE`` or
``error LINE: REASON``; it exits at the end of stdin.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database, Message

from hilsplc_can.slcan_emulator import SlcanAdapter, adapter_command

EXAMPLE_DBC = Path(__file__).with_name("example.dbc")
"""The example DBC shipped with the plugin: ForceSensor (0x181, multiplexed), WheelCommand (0x201)."""
DEFAULT_CYCLE = 0.1
"""Cycle [s] of a sent message without a DBC cycle time."""


def _mux_values(message: Message) -> list[int | None]:
    """The multiplexer values of ``message`` ([None] for a plain message)."""
    ids: set[int] = set()
    for s in message.signals:
        ids.update(s.multiplexer_ids or ())
    return list(sorted(ids)) if ids else [None]


class DbcEmulator:
    """One node of a DBC file on a python-can bus (see the module docstring)."""

    def __init__(self, dbc: str | Path = EXAMPLE_DBC, *, channel: Any = "dbc-emulator", interface: str = "virtual",
                 node: str | None = None, values: Mapping[str, float] | None = None, missing: Iterable[str] = ()):
        loaded = cantools.database.load_file(str(dbc), database_format="dbc")
        assert isinstance(loaded, Database)
        self.db = loaded
        self.node = node or self.db.messages[0].senders[0]
        self.sends = [m for m in self.db.messages if self.node in m.senders]
        self.values: dict[str, dict[str, float]] = {
            m.name: {s.name: float(s.initial) if isinstance(s.initial, int | float) else 0.0 for s in m.signals}
            for m in self.sends}
        for ref, v in (values or {}).items():
            self.set(ref, v)
        self.missing: set[str] = set(missing)
        self.bad_dlc: set[str] = set()
        self.error_frames = False
        self.received: dict[str, dict[str, float]] = {}
        self.received_count: dict[str, int] = {}
        self.sent = 0
        self._by_id = {(m.frame_id, m.is_extended_frame): m for m in self.db.messages if m not in self.sends}
        self.bus = can.Bus(interface=interface, channel=channel)
        self._stop = threading.Event()
        self._unplugged = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dbc-emulator", daemon=True)
        self._thread.start()

    def set(self, ref: str, value: float) -> None:
        """Send ``MESSAGE.SIGNAL`` as ``value`` (DBC unit) from now on."""
        msg_name, _, sig_name = ref.partition(".")
        if msg_name not in self.values or sig_name not in self.values[msg_name]:
            raise KeyError(f"{ref!r} is not a signal of a message node {self.node} sends")
        self.values[msg_name][sig_name] = float(value)

    def unplug(self) -> None:
        """Stop sending and receiving, as an adapter pulled out of the rig would."""
        self._unplugged.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.bus.shutdown()

    def __enter__(self) -> DbcEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _frames(self, message: Message) -> list[can.Message]:
        values = self.values[message.name]
        out = []
        for mux in _mux_values(message):
            data = dict(values)
            if mux is not None:
                selector = next(s for s in message.signals if s.is_multiplexer)
                data[selector.name] = mux
                data = {s.name: data[s.name] for s in message.signals
                        if not s.multiplexer_ids or mux in s.multiplexer_ids}
            raw = message.encode(data, scaling=True, strict=False)
            if message.name in self.bad_dlc:
                raw = raw[:-1]
            out.append(can.Message(arbitration_id=message.frame_id, is_extended_id=message.is_extended_frame,
                                   data=raw))
        return out

    def _run(self) -> None:
        start = time.monotonic()
        due = {m.name: start for m in self.sends}
        cycles = {m.name: (m.cycle_time or DEFAULT_CYCLE * 1000) / 1000.0 for m in self.sends}
        while not self._stop.is_set():
            if self._unplugged.is_set():
                self._stop.wait(0.01)
                continue
            now = time.monotonic()
            for m in self.sends:
                if now < due[m.name]:
                    continue
                due[m.name] += cycles[m.name]
                if due[m.name] < now:  # late (a busy machine): no catch-up burst
                    due[m.name] = now + cycles[m.name]
                if m.name in self.missing:
                    continue
                for frame in self._frames(m):
                    self._send(frame)
                if self.error_frames:
                    self._send(can.Message(is_error_frame=True, arbitration_id=0x20000004, data=bytes(8)))
            wait = min(due.values(), default=now + 0.01) - time.monotonic()
            msg = self.bus.recv(timeout=min(max(wait, 0.0), 0.01))
            if msg is not None:
                self._receive(msg)

    def _send(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
            self.sent += 1
        except can.CanError:
            pass  # the emulator keeps going, as a node on a bus with errors would

    def _receive(self, msg: can.Message) -> None:
        m = self._by_id.get((msg.arbitration_id, msg.is_extended_id))
        if m is None or msg.is_error_frame or msg.is_remote_frame:
            return
        try:
            decoded = m.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # noqa: BLE001 - an undecodable frame is simply not recorded
            return
        self.received[m.name] = dict(decoded)  # type: ignore[arg-type]  # a plain message decodes to a dict
        self.received_count[m.name] = self.received_count.get(m.name, 0) + 1


def _commands(emu: DbcEmulator, adapter: SlcanAdapter, lines: Iterable[str]) -> None:
    for line in lines:
        words = line.split()
        if not words:
            continue
        cmd, args = words[0], words[1:]
        try:
            if cmd == "set":
                emu.set(args[0], float(args[1]))
            elif cmd in ("missing", "present"):
                (emu.missing.add if cmd == "missing" else emu.missing.discard)(args[0])
            elif cmd in ("bad_dlc", "good_dlc"):
                (emu.bad_dlc.add if cmd == "bad_dlc" else emu.bad_dlc.discard)(args[0])
            elif cmd == "received":
                got = emu.received.get(args[0])
                shown = " ".join(f"{k}={v:g}" for k, v in got.items()) if got is not None else "none"
                print(f"ok received {args[0]} {shown}", flush=True)
                continue
            elif cmd == "unplug":
                emu.unplug()
                adapter.unplug()
            elif not adapter_command(adapter, words):
                raise ValueError(f"unknown command {cmd!r}")
            print(f"ok {line.strip()}", flush=True)
        except (IndexError, KeyError, ValueError) as exc:
            print(f"error {line.strip()}: {exc}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilsplc_can_dbc.emulator", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dbc", default=str(EXAMPLE_DBC), help="the DBC file (default: the plugin's example)")
    ap.add_argument("--node", default=None, help="the DBC node to play (default: the first message's sender)")
    ap.add_argument("--set", action="append", default=[], metavar="MSG.SIG=VALUE", help="a signal value to send")
    args = ap.parse_args(argv)
    values = {}
    for item in args.set:
        ref, _, v = item.partition("=")
        values[ref] = float(v)
    channel = f"dbc-emulator-{os.getpid()}"
    adapter = SlcanAdapter(channel)
    emu = DbcEmulator(args.dbc, channel=channel, node=args.node, values=values)
    print(adapter.port, flush=True)
    try:
        _commands(emu, adapter, sys.stdin)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
        adapter.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
