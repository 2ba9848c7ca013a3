"""The live server: a running station over the Foxglove WebSocket protocol (``foxglove-sdk``).

Contract (``docs/online.md`` says how to open it in the Foxglove app or Lichtblick):

* served by the SDK's server (subprotocol ``foxglove.sdk.v1``), bound to ``live.host`` (default
  127.0.0.1) and ``live.port`` (0: a free port); :attr:`LiveServer.url` is ``ws://HOST:PORT``, which
  ``hilsplc run`` prints on stderr and writes into ``status.json`` as ``live``. Without the optional
  extra ``hilsplc[live]`` (the ``foxglove-sdk`` package) :meth:`LiveServer.start` raises a UsageError
  that names it;
* three JSON channels whose JSON schemas carry the units:

  - ``/hilsplc/image``: ``t`` and every signal of the process image by name, one message per
    published scan, the scans decimated to ``live.rate``;
  - ``/hilsplc/status``: about once a second, each device's ``OK``/``STALE``/``FAULT`` (its state in
    the last scan) with its reason, the scan counters, overruns, forced signals;
  - ``/hilsplc/events``: each applied change (tune, force, unforce) with ``t`` and its source, and
    each new warning and the fault, with ``t``;

  a message's log time is the scan's time on the UNIX epoch (the run's start plus ``t``);
* parameters (capability ``parameters``): every tunable parameter by station path, and
  ``forced.SIGNAL`` for each signal of ``live.forceable`` (its forced value, or ``false`` when not
  forced: a number forces it, ``false`` (or null) unforces it). ``setParameters`` goes through
  :class:`hilsplc.scan.online.Online` (the same validation as the station file and as ``hilsplc
  set``), waits up to ``SET_WAIT`` s for the scan boundary that applies it, and answers with the
  value in effect; a refused value keeps the old one, and a status message of level error says why;
* **read-only** on any address but loopback unless the station says ``live.allow_changes: true``;
  every change names its source (``foxglove client ID``: the SDK gives a client's id, not its name);
* never on the scan thread, and out of the run's process: the SDK's server, its channels and every
  JSON encoding run in a process of their own (:mod:`hilsplc.online.live_process`, at nice 10). The
  scan thread's tap writes ``t`` and the image every ``decimation``-th scan into a shared snapshot
  (a memfd mapped by both processes, under a seqlock: one ``pack_into``, no lock, no thread to wake);
  the server's process reads it at ``rate``. A pump thread of the run's process, woken by the status
  snapshot (about 1 Hz) and by changes, sends the status and the events through a pipe; a request
  thread answers the clients' parameter requests. No thread of the run's process does periodic work
  at ``rate``. A slow, stalled or flapping client costs the scan nothing. The SDK keeps at most
  ``BACKLOG`` messages per client and drops the oldest for a client that does not keep up; the
  status message says how many snapshots the server's process published and how many it found
  replaced by a newer one before it read them (``published``, ``replaced``).
"""
from __future__ import annotations

import importlib.util
import ipaddress
import json
import logging
import mmap
import os
import select
import struct
import subprocess
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from hilsplc.contract.child import module_argv
from hilsplc.errors import UsageError
from hilsplc.online.live_process import BACKLOG, EVENT, FRAME, HEADER, PARAMS, REPLY, SEQ, SNAPSHOT_OFFSET, STATUS
from hilsplc.scan.online import ChangeRefused, Online

__all__ = ["BACKLOG", "LiveServer", "is_loopback"]

log = logging.getLogger("hilsplc")

SET_WAIT = 2.0
"""Seconds a setParameters waits for the scan boundary that applies it."""
START_TIMEOUT = 30.0
"""Seconds the live server's process has to start listening."""
FORCED = "forced."


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost`` counts)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _require_sdk() -> None:
    """UsageError naming the extra when foxglove-sdk is not installed."""
    try:
        found = importlib.util.find_spec("foxglove") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise UsageError("the live server needs the optional extra hilsplc[live] (the foxglove-sdk package): "
                         "pip install 'hilsplc[live]'", option="--live")


class LiveServer:
    """Serves one run live (see the module docstring). Give it the executive before the run:
    :meth:`start` starts the server's process and attaches the tap and the observer; :meth:`close` stops it."""

    def __init__(self, executive: Any, *, host: str | None = None, port: int | None = None,
                 rate: float | None = None, allow_changes: bool | None = None):
        self.executive = executive
        self.online: Online = executive.online
        live = executive.assembly.station.live
        self.host = host if host is not None else live.host
        self.port = port if port is not None else (live.port if live.port is not None else 8765)
        self.rate = rate if rate is not None else live.rate
        self.allow_changes = live.allow_changes if allow_changes is None else allow_changes
        self.read_only = not is_loopback(self.host) and not self.allow_changes
        """No parameter change and no force through this server."""
        period = executive.assembly.station.scan.period
        self.decimation = max(1, round(1.0 / (self.rate * period)))
        self.url = ""
        self._proc: subprocess.Popen[bytes] | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._events: deque[dict[str, Any]] = deque(maxlen=1000)
        self._status: Mapping[str, Any] | None = None
        self._last_counts: dict[str, int] = {}
        self._warned = 0
        self._faulted = False
        self._start_sent = False
        self._wake = threading.Event()
        self._shm: mmap.mmap | None = None
        self._shm_fd = -1

    # ---- start and stop ----------------------------------------------------------------------
    def start(self) -> str:
        """Start serving; returns the URL. UsageError without foxglove-sdk or when the port cannot be bound."""
        _require_sdk()
        image = self.executive.assembly.image
        self._shm_fd = os.memfd_create("hilsplc-live", 0)
        self._shm_size = SNAPSHOT_OFFSET + 8 * (1 + len(image.names))
        os.ftruncate(self._shm_fd, self._shm_size)
        self._shm = mmap.mmap(self._shm_fd, self._shm_size)
        self._proc = subprocess.Popen(module_argv("hilsplc.online.live_process", str(self._shm_fd)),
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      pass_fds=(self._shm_fd,))
        header = {"name": f"hilsplc {self.executive.assembly.station.name}", "host": self.host, "port": self.port,
                  "names": list(image.names), "units": list(image.units),
                  "writers": [s.writer for s in image.signals], "start_ns": None, "rate": self.rate}
        try:
            self._send(HEADER, json.dumps(header).encode())
            line = self._read_line(START_TIMEOUT)
        except OSError as exc:
            line = json.dumps({"op": "error", "message": f"the live server's process failed: {exc}"}).encode()
        reply = json.loads(line) if line else {"op": "error", "message": self._died()}
        if reply.get("op") != "ready":
            self.close()
            raise UsageError(f"cannot serve on {self.host}:{self.port}: {reply.get('message')}", option="--live")
        host = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"ws://{host}:{reply['port']}"
        self.executive.tap = self._tap()
        self.executive.observers.append(self.observe)
        self.online.listeners.append(self._change)
        for target, name in ((self._pump_loop, "hilsplc-live"), (self._request_loop, "hilsplc-live-requests")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self.url

    def _tap(self) -> Any:
        """The per-scan tap: every ``decimation``-th scan, ``t`` and the image into the shared snapshot
        (a seqlock: the sequence number odd while it is written; one ``pack_into``, no lock, no thread)."""
        mm, values, decimation = self._shm, self.executive.assembly.image.values, self.decimation
        assert mm is not None, "start() maps the snapshot first"
        seq_into = SEQ.pack_into
        row_into = struct.Struct(f"={1 + len(values)}d").pack_into
        state = [1, 0]  # scans left to the next snapshot, the sequence number

        def tap(t: float) -> None:
            state[0] -= 1
            if not state[0]:
                state[0] = decimation
                n = state[1] + 1
                seq_into(mm, 0, n)           # odd: being written
                row_into(mm, SNAPSHOT_OFFSET, t, *values)
                seq_into(mm, 0, n + 1)       # even: complete
                state[1] = n + 1

        return tap

    def _died(self) -> str:
        proc = self._proc
        if proc is None or proc.poll() is None:
            return f"the live server's process did not start listening within {START_TIMEOUT:g} s"
        err = proc.stderr.read().decode(errors="replace").strip().splitlines() if proc.stderr else []
        return f"the live server's process ended (exit status {proc.returncode}){': ' + err[-1] if err else ''}"

    def _read_line(self, timeout: float) -> bytes:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        return proc.stdout.readline() if ready else b""

    def close(self) -> None:
        """Publish what is left, stop the threads and the server's process; idempotent."""
        self._stop.set()
        self._wake.set()
        pump, requests = (self._threads + [None, None])[:2]
        if pump is not None:
            pump.join(2.0)
        proc, self._proc = self._proc, None
        if proc is None:
            self._close_shm()
            return
        try:
            self._publish_once(proc)  # the last status (ended) and events
        except (OSError, ValueError):
            pass
        try:
            if proc.stdin is not None:
                proc.stdin.close()  # the server's process ends, and with its output the request thread
        except OSError:
            pass
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if requests is not None:
            requests.join(2.0)
        self._threads = []
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()
        self._close_shm()

    def _close_shm(self) -> None:
        if self._shm is not None:
            self.executive.tap = None
            self._shm.close()
            self._shm = None
        if self._shm_fd >= 0:
            os.close(self._shm_fd)
            self._shm_fd = -1

    def _send(self, tag: bytes, payload: bytes, proc: subprocess.Popen[bytes] | None = None) -> None:
        proc = proc or self._proc
        if proc is None or proc.stdin is None:
            raise BrokenPipeError("the live server's process is gone")
        with self._send_lock:
            proc.stdin.write(FRAME.pack(tag, len(payload)) + payload)
            proc.stdin.flush()

    # ---- inputs: the scan thread's tap and listener, the executive's observer -------------------
    def _change(self, entry: Mapping[str, Any]) -> None:
        """An applied change (on the scan thread: only an append)."""
        self._events.append({"t": entry["t"], "kind": entry["op"],
                             "text": f"{entry['key']}: {entry['old']} -> {entry['new']}",
                             "source": entry["source"], "key": entry["key"], "old": entry["old"],
                             "new": entry["new"]})
        self._wake.set()

    def observe(self, snap: Mapping[str, Any]) -> None:
        """The executive's status snapshot (about once a second): kept for the pump, which it wakes."""
        self._status = snap
        self._wake.set()

    # ---- the pump thread: the run's process -> the server's ------------------------------------
    def _pump_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)  # a status snapshot or an event; else twice a second
            self._wake.clear()
            try:
                self._publish_once(self._proc)
            except (OSError, ValueError) as exc:  # the server's process is gone: the run goes on without it
                log.warning("live server: %s: %s (the run goes on without its live view)", type(exc).__name__, exc)
                return

    def _ns(self, t: float) -> int:
        """The log time of scan time ``t``: the run's first deadline on the UNIX epoch (as the record's) plus t."""
        start = self.executive.state.start_ns
        return (start if start is not None else time.time_ns()) + round(t * 1e9)

    def _publish_once(self, proc: subprocess.Popen[bytes] | None) -> None:
        if not self._start_sent and self.executive.state.start_ns is not None:
            self._send(HEADER, json.dumps({"start_ns": self.executive.state.start_ns}).encode(), proc)
            self._start_sent = True
        snap, self._status = self._status, None
        if snap is not None:
            self._send(STATUS, json.dumps(self._status_message(snap), default=str).encode(), proc)
        while self._events:
            ev = self._events.popleft()
            self._send(EVENT, json.dumps({**ev, "_log_time": self._ns(float(ev["t"]))}, default=str).encode(), proc)
            if ev["kind"] in ("set", "force", "unforce"):
                key = str(ev["key"])
                name = FORCED + key if ev["kind"] != "set" else key
                self._send(PARAMS, json.dumps(self.parameters([name])).encode(), proc)

    def _status_message(self, snap: Mapping[str, Any]) -> dict[str, Any]:
        assembly = self.executive.assembly
        t = float(snap.get("t") or 0.0)
        fault = snap.get("fault") or {}
        devices = {}
        for dev in assembly.devices:
            counts = (snap.get("devices") or {}).get(dev.name) or {}
            stale = int(counts.get("stale", 0))
            if counts.get("state") in ("OK", "STALE", "FAULT"):  # the executive's: the state in the last scan
                state, reason = str(counts["state"]), str(counts.get("reason") or "")
            elif fault.get("component") == f"devices.{dev.name}":
                state, reason = "FAULT", str(fault.get("reason") or dev.fault_reason or "")
            elif stale > self._last_counts.get(dev.name, 0):
                state, reason = "STALE", str(dev.stale_reason or "")
            else:
                state, reason = "OK", ""
            self._last_counts[dev.name] = stale
            devices[dev.name] = {"state": state, "reason": reason, "stale_scans": stale,
                                 "warnings": int(counts.get("warnings", 0))}
        warnings = list(snap.get("warnings") or [])
        for w in warnings[self._warned:]:
            self._events.append({"t": t, "kind": "warning", "text": str(w), "source": "hilsplc"})
        self._warned = len(warnings)
        if fault and not self._faulted:
            self._faulted = True
            self._events.append({"t": t, "kind": "fault", "text": f"{fault.get('component')}: {fault.get('reason')}",
                                 "source": str(fault.get("component"))})
        return {"t": t, "state": snap.get("state"), "scans": snap.get("scans"), "overruns": snap.get("overruns"),
                "skipped": snap.get("skipped"), "devices": devices, "forced": dict(self.online.forced),
                "_log_time": self._ns(t)}

    # ---- requests: the server's process -> the run's ------------------------------------------
    def _request_loop(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        for line in proc.stdout:
            try:
                msg = json.loads(line)
                if msg.get("op") == "get":
                    reply = {"id": msg["id"], "params": self.parameters(list(msg.get("names") or []))}
                elif msg.get("op") == "set":
                    outcome = self.set_parameters(int(msg.get("client", -1)), msg.get("params") or [])
                    reply = {"id": msg["id"], **outcome}
                else:
                    continue
                self._send(REPLY, json.dumps(reply, default=str).encode(), proc)
            except (OSError, ValueError, KeyError, TypeError) as exc:
                log.warning("live server: a request failed: %s: %s", type(exc).__name__, exc)
                if isinstance(exc, OSError):
                    return

    def parameters(self, names: list[str] | None = None) -> list[list[Any]]:
        """``[name, value]`` of the tunable parameters and ``forced.SIGNAL`` of ``names`` (all when empty)."""
        out: list[list[Any]] = []
        for key, value in self.online.values().items():
            if not names or key in names:
                out.append([key, value])
        for sig in self.online.forceable:
            key = FORCED + sig
            if not names or key in names:
                forced = self.online.forced.get(sig)
                out.append([key, False if forced is None else forced])
        return out

    def set_parameters(self, client_id: int, params: list[list[Any]]) -> dict[str, Any]:
        """A client's setParameters, each through :class:`Online`: the values in effect and the errors."""
        source = f"foxglove client {client_id}"
        names, errors = [], []
        for name, value in params:
            name = str(name)
            names.append(name)
            try:
                if self.read_only:
                    raise ChangeRefused(f"{name}: this live server is read-only (bound to {self.host}, not "
                                        "loopback, without live.allow_changes): change it through an SSH tunnel "
                                        "to a loopback port, or with hilsplc set on the rig")
                if name.startswith(FORCED):
                    sig = name[len(FORCED):]
                    req = (self.online.request_unforce(sig, source) if value is None or value is False
                           else self.online.request_force(sig, value, source))
                else:
                    req = self.online.request_set(name, value, source)
                outcome = req.wait(SET_WAIT)
                if outcome is None and self.online.withdraw(req):
                    raise ChangeRefused(f"{name}: not applied: no scan boundary within {SET_WAIT:g} s")
                outcome = req.wait(1.0) or {"ok": False, "error": f"{name}: no outcome"}
                if not outcome["ok"]:
                    raise ChangeRefused(str(outcome["error"]))
            except ChangeRefused as exc:
                errors.append(str(exc))
                self._events.append({"t": self.executive.state.t_last,
                                     "kind": "refused", "text": str(exc), "source": source})
        return {"params": self.parameters(names), "errors": errors}
