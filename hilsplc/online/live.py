"""The live server: a running station over the Foxglove WebSocket protocol (``foxglove-sdk``).

Contract (``docs/online.md`` says how to open it in the Foxglove app or Lichtblick):

* served by the SDK's server (subprotocol ``foxglove.sdk.v1``), bound to ``live.host`` (default
  127.0.0.1) and ``live.port`` (0: a free port); :attr:`LiveServer.url` is ``ws://HOST:PORT``, which
  ``hilsplc run`` prints on stderr and writes into ``status.json`` as ``live``. Without the optional
  extra ``hilsplc[live]`` (the ``foxglove-sdk`` package) :meth:`LiveServer.start` raises a UsageError
  that names it;
* three JSON channels whose JSON schemas carry the units:

  - ``/hilsplc/image``: ``t`` and every signal of the process image by name, one message per
    published scan, the scans decimated to ``live.rate`` (the tap copies the image on the scan
    thread every ``decimation``-th scan; this thread formats and sends it);
  - ``/hilsplc/status``: about once a second, each device's ``OK``/``STALE``/``FAULT`` (STALE: it
    returned STALE since the last status) with its reason, the scan counters, overruns, forced
    signals;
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
* never on the scan thread: a slow, stalled or flapping client costs the scan nothing. The SDK keeps
  at most ``BACKLOG`` messages per client and drops the oldest for a client that does not keep up;
  :attr:`LiveServer.replaced` counts the snapshots the publisher itself never sent because a newer
  one replaced them.
"""
from __future__ import annotations

import ipaddress
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from hilsplc.errors import UsageError
from hilsplc.scan.online import ChangeRefused, Online

__all__ = ["BACKLOG", "LiveServer", "is_loopback"]

log = logging.getLogger("hilsplc")

SET_WAIT = 2.0
"""Seconds a setParameters waits for the scan boundary that applies it."""
BACKLOG = 256
"""Messages the SDK keeps per client before it drops the oldest."""
FORCED = "forced."


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost`` counts)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError:
        raise UsageError("the live server needs the optional extra hilsplc[live] (the foxglove-sdk package): "
                         "pip install 'hilsplc[live]'", option="--live") from None
    return foxglove


def _schema(title: str, props: Mapping[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict(props)}


class LiveServer:
    """Serves one run live (see the module docstring). Give it the executive before the run:
    :meth:`start` binds the server and attaches the tap and the observer; :meth:`close` stops it."""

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
        self.published = 0
        """Image messages sent to the SDK."""
        self.replaced = 0
        """Image snapshots replaced by a newer one before the publisher sent them."""
        self._server: Any = None
        self._fox: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._events: deque[dict[str, Any]] = deque(maxlen=1000)
        self._status: Mapping[str, Any] | None = None
        self._last_counts: dict[str, int] = {}
        self._warned = 0
        self._faulted = False
        self._epoch0 = 0.0

    # ---- start and stop ----------------------------------------------------------------------
    def start(self) -> str:
        """Start serving; returns the URL. UsageError without foxglove-sdk or when the port cannot be bound."""
        fox = self._fox = _foxglove()
        from foxglove.websocket import Capability

        ctx = self._ctx = fox.Context()  # kept: a context dropped closes its channels
        image = self.executive.assembly.image
        props = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"}}
        for sig in image.signals:
            props[sig.name] = {"type": "number", "unit": sig.unit,
                               "description": f"{sig.name} [{sig.unit}], written by {sig.writer}"}
        self._image_ch = fox.Channel("/hilsplc/image", schema=_schema("hilsplc.image", props), context=ctx)
        self._status_ch = fox.Channel("/hilsplc/status", schema=_schema("hilsplc.status", {
            "t": {"type": "number", "unit": "s"}, "scans": {"type": "integer"},
            "overruns": {"type": "integer"}, "devices": {"type": "object"}, "forced": {"type": "object"},
            "state": {"type": "string"}}), context=ctx)
        self._events_ch = fox.Channel("/hilsplc/events", schema=_schema("hilsplc.event", {
            "t": {"type": "number", "unit": "s"}, "kind": {"type": "string"}, "text": {"type": "string"},
            "source": {"type": "string"}}), context=ctx)
        names = ["t", *image.names]
        self._template = ("{" + ",".join(f'"{n}":%r' for n in names) + "}")
        try:
            self._server = fox.start_server(name=f"hilsplc {self.executive.assembly.station.name}", host=self.host,
                                            port=self.port, capabilities=[Capability.Parameters],
                                            server_listener=_listener(self), context=ctx,
                                            message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK raises its own error for a port in use
            raise UsageError(f"cannot serve on {self.host}:{self.port}: {exc}", option="--live") from None
        host = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"ws://{host}:{self._server.port}"
        self._epoch0 = time.time()
        self.executive.tap = self.online.tapper(self.decimation)
        self.executive.observers.append(self.observe)
        self.online.listeners.append(self._change)
        self._thread = threading.Thread(target=self._publish_loop, name="hilsplc-live", daemon=True)
        self._thread.start()
        return self.url

    def close(self) -> None:
        """Publish what is left, stop the thread and the server; idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._server is not None:
            try:
                self._publish_once()
            except Exception:
                pass
            self._server.stop()
            self._server = None

    # ---- inputs: the scan thread's tap and listener, the executive's observer -------------------
    def _change(self, entry: Mapping[str, Any]) -> None:
        """An applied change (on the scan thread: only an append)."""
        self._events.append({"t": entry["t"], "kind": entry["op"],
                             "text": f"{entry['key']}: {entry['old']} -> {entry['new']}",
                             "source": entry["source"], "key": entry["key"], "old": entry["old"],
                             "new": entry["new"]})

    def observe(self, snap: Mapping[str, Any]) -> None:
        """The executive's status snapshot (about once a second): kept for the publisher."""
        self._status = snap

    # ---- the publisher thread --------------------------------------------------------------------
    def _publish_loop(self) -> None:
        interval = 1.0 / self.rate
        while not self._stop.wait(interval):
            try:
                self._publish_once()
            except Exception as exc:  # never let the live view stop: log and go on
                log.warning("live server: %s: %s", type(exc).__name__, exc)

    def _ns(self, t: float) -> int:
        """The log time of scan time ``t``: the run's first deadline on the UNIX epoch (as the record's) plus t."""
        start = self.executive.state.start_ns
        return (start if start is not None else int(self._epoch0 * 1e9)) + round(t * 1e9)

    def _publish_once(self) -> None:
        online = self.online
        latest, seen = online.latest, online.snapshots
        if latest is not None and seen != getattr(self, "_seen", 0):
            self.replaced += seen - getattr(self, "_seen", 0) - 1
            self._seen = seen
            t, values = latest
            if self._image_ch.has_sinks():
                row = (t, *values)
                text = self._template % row if all(map(math.isfinite, values)) else json.dumps(
                    dict(zip(["t", *self.executive.assembly.image.names], [v if math.isfinite(v) else None
                                                                           for v in row])))
                self._image_ch.log(text.encode(), log_time=self._ns(t))
                self.published += 1
        snap, self._status = self._status, None
        if snap is not None:
            self._status_message(snap)
        while self._events:
            ev = self._events.popleft()
            self._events_ch.log(json.dumps(ev, default=str).encode(), log_time=self._ns(float(ev["t"])))
            if ev["kind"] in ("set", "force", "unforce"):
                self._publish_parameter(str(ev["key"]), ev["kind"])

    def _status_message(self, snap: Mapping[str, Any]) -> None:
        assembly = self.executive.assembly
        t = float(snap.get("t") or 0.0)
        fault = snap.get("fault") or {}
        devices = {}
        for dev in assembly.devices:
            counts = (snap.get("devices") or {}).get(dev.name) or {}
            stale = int(counts.get("stale", 0))
            if fault.get("component") == f"devices.{dev.name}":
                state, reason = "FAULT", str(fault.get("reason") or dev.fault_reason or "")
            elif stale > self._last_counts.get(dev.name, 0):
                state, reason = "STALE", str(dev.stale_reason or "")
            else:
                state, reason = "OK", ""
            self._last_counts[dev.name] = stale
            devices[dev.name] = {"state": state, "reason": reason, "stale_scans": stale,
                                 "warnings": int(counts.get("warnings", 0))}
        msg = {"t": t, "state": snap.get("state"), "scans": snap.get("scans"), "overruns": snap.get("overruns"),
               "skipped": snap.get("skipped"), "devices": devices, "forced": dict(self.online.forced),
               "published": self.published, "replaced": self.replaced}
        self._status_ch.log(json.dumps(msg, default=str).encode(), log_time=self._ns(t))
        warnings = list(snap.get("warnings") or [])
        for w in warnings[self._warned:]:
            self._events.append({"t": t, "kind": "warning", "text": str(w), "source": "hilsplc"})
        self._warned = len(warnings)
        if fault and not self._faulted:
            self._faulted = True
            self._events.append({"t": t, "kind": "fault", "text": f"{fault.get('component')}: {fault.get('reason')}",
                                 "source": str(fault.get("component"))})

    # ---- parameters --------------------------------------------------------------------------------
    def parameters(self, names: list[str] | None = None) -> list[Any]:
        """The tunable parameters and ``forced.SIGNAL`` of ``names`` (all when empty), as the SDK's."""
        out = []
        values = self.online.values()
        for key, value in values.items():
            if not names or key in names:
                out.append(self._param(key, value))
        for sig in self.online.forceable:
            key = FORCED + sig
            if not names or key in names:
                forced = self.online.forced.get(sig)
                out.append(self._param(key, False if forced is None else forced))
        return out

    def _param(self, key: str, value: Any) -> Any:
        fox = self._fox
        if isinstance(value, float):
            return fox.Parameter(key, value=value, type=fox.ParameterType.Float64)
        return fox.Parameter(key, value=value)

    def _publish_parameter(self, key: str, kind: str) -> None:
        if self._server is None:
            return
        if kind in ("force", "unforce"):
            params = self.parameters([FORCED + key])
        else:
            params = self.parameters([key])
        self._server.publish_parameter_values(params)

    def set_parameters(self, client_id: int, params: list[Any]) -> list[Any]:
        """The listener's setParameters: each through :class:`Online`; the values in effect."""
        fox = self._fox
        source = f"foxglove client {client_id}"
        names = []
        for p in params:
            names.append(p.name)
            try:
                if self.read_only:
                    raise ChangeRefused(f"{p.name}: this live server is read-only (bound to {self.host}, not "
                                        "loopback, without live.allow_changes): change it through an SSH tunnel "
                                        "to a loopback port, or with hilsplc set on the rig")
                value = p.get_value()
                if p.name.startswith(FORCED):
                    sig = p.name[len(FORCED):]
                    req = (self.online.request_unforce(sig, source) if value is None or value is False
                           else self.online.request_force(sig, value, source))
                else:
                    req = self.online.request_set(p.name, value, source)
                outcome = req.wait(SET_WAIT)
                if outcome is None and self.online.withdraw(req):
                    raise ChangeRefused(f"{p.name}: not applied: no scan boundary within {SET_WAIT:g} s")
                outcome = req.wait(1.0) or {"ok": False, "error": f"{p.name}: no outcome"}
                if not outcome["ok"]:
                    raise ChangeRefused(str(outcome["error"]))
            except ChangeRefused as exc:
                self._server.publish_status(str(exc), fox.StatusLevel.Error)
                latest = self.online.latest
                self._events.append({"t": latest[0] if latest is not None else 0.0,
                                     "kind": "refused", "text": str(exc), "source": source})
        return self.parameters(names)


def _listener(live: LiveServer) -> Any:
    """The SDK's server listener (its protocol's defaults for everything else): parameter requests,
    answered by the live server."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
            return live.parameters(list(param_names))

        def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
            return live.set_parameters(int(client.id), list(parameters))

    return Listener()
