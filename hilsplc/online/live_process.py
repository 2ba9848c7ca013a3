"""The live server's own process: ``python -m hilsplc.online.live_process``, the Foxglove side of
:class:`hilsplc.online.live.LiveServer`.

It runs the foxglove-sdk's WebSocket server, its channels and its listener, and does every JSON
encoding, so that none of that holds the run's interpreter lock (measured: a publish in the run's
process held it in bursts that made a 1 kHz scan thread wake late). The run's process talks to it
through two pipes:

* a shared snapshot, the file descriptor given as its argument (a memfd): a sequence number, then
  ``t`` and every signal as native doubles, written by the run's scan thread under a seqlock (odd
  while written); this process reads it at the header's ``rate`` and publishes each new one;
* its stdin, frames ``TAG + uint32 length + payload``: ``H`` the header (JSON: the server's name,
  host, port, the signals and units, the rate; a later ``H`` adds the run's ``start_ns``), ``S`` a
  status message, ``E`` an event (JSON, published as they are), ``P`` parameter
  values to publish (JSON ``[[name, value], ...]``), ``R`` the answer to a request (JSON ``{"id",
  "params": [[name, value], ...], "errors": [...]}``). Its end (EOF) ends this process;
* its stdout, JSON lines: ``{"op": "ready", "port": N}`` once the server listens (or ``{"op":
  "error", "message": ...}``), then the clients' parameter requests, ``{"op": "get", "id", "names"}``
  and ``{"op": "set", "id", "client", "params": [[name, value], ...]}``, which the run's process
  answers with an ``R`` frame (each error of it is sent to the clients as a status of level error).

It runs at niceness :data:`NICE` (10): when the scan thread and the live view want the same core,
the scan gets it.
"""
from __future__ import annotations

import json
import math
import os
import signal
import struct
import sys
import threading
from typing import Any, BinaryIO

HEADER, STATUS, EVENT, PARAMS, REPLY = b"H", b"S", b"E", b"P", b"R"
FRAME = struct.Struct("<cI")
SEQ = struct.Struct("=Q")
"""The shared snapshot's sequence number, at offset 0: odd while the run writes it."""
SNAPSHOT_OFFSET = 8
"""Where ``t`` and the image's values (native doubles) start in the shared snapshot."""
REQUEST_TIMEOUT = 10.0
"""Seconds a client's parameter request waits for the run's answer."""
BACKLOG = 256
"""Messages the SDK keeps per client before it drops the oldest."""
NICE = 10
"""This process's niceness: below the run's, so that the scan thread wins a core they both want."""


def _schema(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


STATUS_PROPS = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"},
                "state": {"type": "string"}, "scans": {"type": "integer"}, "overruns": {"type": "integer"},
                "skipped": {"type": "integer"}, "devices": {"type": "object"}, "forced": {"type": "object"}}
EVENT_PROPS = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"},
               "kind": {"type": "string"}, "text": {"type": "string"}, "source": {"type": "string"}}


class _Side:
    """This process's state: the server, its channels, the requests waiting for the run's answer."""

    def __init__(self, out: BinaryIO):
        self.out = out
        self.lock = threading.Lock()
        self.next_id = 0
        self.waiting: dict[int, tuple[threading.Event, list[Any]]] = {}
        self.server: Any = None

    def ask(self, msg: dict[str, Any]) -> dict[str, Any] | None:
        """Send a request to the run's process and wait for its answer (None: none in time)."""
        with self.lock:
            self.next_id += 1
            rid = self.next_id
            done: tuple[threading.Event, list[Any]] = (threading.Event(), [])
            self.waiting[rid] = done
            self.out.write(json.dumps({**msg, "id": rid}).encode() + b"\n")
            self.out.flush()
        ok = done[0].wait(REQUEST_TIMEOUT)
        with self.lock:
            self.waiting.pop(rid, None)
        return done[1][0] if ok and done[1] else None

    def answer(self, reply: dict[str, Any]) -> None:
        with self.lock:
            done = self.waiting.get(int(reply.get("id", -1)))
        if done is not None:
            done[1].append(reply)
            done[0].set()


def _parameters(fox: Any, pairs: list[list[Any]]) -> list[Any]:
    out = []
    for name, value in pairs:
        if isinstance(value, float):
            out.append(fox.Parameter(name, value=value, type=fox.ParameterType.Float64))
        else:
            out.append(fox.Parameter(name, value=value))
    return out


def serve(inp: BinaryIO, out: BinaryIO, shm_fd: int) -> None:
    """Read the header, start the server, then publish what the run sends until its end."""
    import mmap

    import foxglove as fox
    from foxglove.websocket import Capability, ServerListener, StatusLevel

    side = _Side(out)

    def read(n: int) -> bytes:
        data = inp.read(n)
        if len(data) < n:
            raise EOFError
        return data

    tag, n = FRAME.unpack(read(FRAME.size))
    if tag != HEADER:
        raise ValueError(f"expected a header frame, got {tag!r}")
    hdr = json.loads(read(n))
    names, units, writers = hdr["names"], hdr["units"], hdr["writers"]
    ctx = fox.Context()
    props = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"}}
    for name, unit, writer in zip(names, units, writers):
        props[name] = {"type": "number", "unit": unit, "description": f"{name} [{unit}], written by {writer}"}
    image_ch = fox.Channel("/hilsplc/image", schema=_schema("hilsplc.image", props), context=ctx)
    status_ch = fox.Channel("/hilsplc/status", schema=_schema("hilsplc.status", STATUS_PROPS), context=ctx)
    events_ch = fox.Channel("/hilsplc/events", schema=_schema("hilsplc.event", EVENT_PROPS), context=ctx)
    template = "{" + ",".join(f'"{n}":%r' for n in ["t", *names]) + "}"  # names are identifiers
    row = struct.Struct(f"={1 + len(names)}d")
    shm = mmap.mmap(shm_fd, SNAPSHOT_OFFSET + row.size, prot=mmap.PROT_READ)
    counts = {"published": 0, "replaced": 0}
    done = threading.Event()

    def publish_image(values: tuple[float, ...]) -> None:
        if all(map(math.isfinite, values)):
            text = template % values
        else:
            text = json.dumps({k: v if math.isfinite(v) else None for k, v in zip(["t", *names], values)})
        start = hdr.get("start_ns")
        image_ch.log(text.encode(), log_time=int(start) + round(values[0] * 1e9) if start is not None else None)
        counts["published"] += 1

    def snapshots() -> None:
        """Every 1/rate s: the newest complete snapshot, when it is new (and someone watches)."""
        last = 0
        while not done.wait(1.0 / float(hdr["rate"])):
            for _ in range(3):  # a snapshot being written: read again
                seq = SEQ.unpack_from(shm, 0)[0]
                if seq & 1 or seq == last:
                    break
                values = row.unpack_from(shm, SNAPSHOT_OFFSET)
                if SEQ.unpack_from(shm, 0)[0] != seq:
                    continue
                if last:
                    counts["replaced"] += max(0, (seq - last) // 2 - 1)
                last = seq
                if hdr.get("start_ns") is not None and image_ch.has_sinks():
                    publish_image(values)
                break

    class Listener(ServerListener):
        def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
            reply = side.ask({"op": "get", "names": list(param_names)})
            return _parameters(fox, reply["params"]) if reply else []

        def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
            pairs = [[p.name, p.get_value()] for p in parameters]
            reply = side.ask({"op": "set", "client": int(client.id), "params": pairs})
            if reply is None:
                server.publish_status("the run gave no answer in time: nothing was changed", StatusLevel.Error)
                return []
            for error in reply.get("errors", []):
                server.publish_status(str(error), StatusLevel.Error)
            return _parameters(fox, reply["params"])

    try:
        server = fox.start_server(name=hdr["name"], host=hdr["host"], port=int(hdr["port"]),
                                  capabilities=[Capability.Parameters], server_listener=Listener(), context=ctx,
                                  message_backlog_size=BACKLOG)
    except Exception as exc:  # the SDK raises its own error for a port in use
        out.write(json.dumps({"op": "error", "message": str(exc)}).encode() + b"\n")
        out.flush()
        return
    side.server = server
    with side.lock:
        out.write(json.dumps({"op": "ready", "port": server.port}).encode() + b"\n")
        out.flush()
    reader = threading.Thread(target=snapshots, name="snapshots", daemon=True)
    reader.start()
    try:
        while True:
            try:
                tag, n = FRAME.unpack(read(FRAME.size))
                data = read(n)
            except EOFError:
                return
            if tag in (STATUS, EVENT):
                msg = json.loads(data)
                log_time = msg.pop("_log_time", None)
                if tag == STATUS:
                    msg.update(counts)
                (status_ch if tag == STATUS else events_ch).log(json.dumps(msg).encode(), log_time=log_time)
            elif tag == PARAMS:
                server.publish_parameter_values(_parameters(fox, json.loads(data)))
            elif tag == REPLY:
                side.answer(json.loads(data))
            elif tag == HEADER:  # the run's start time, once it is known
                hdr.update(json.loads(data))
            else:
                raise ValueError(f"unknown frame {tag!r}")
    finally:
        done.set()
        reader.join(2.0)
        server.stop()


if __name__ == "__main__":
    for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_sig, signal.SIG_IGN)  # the run ends this process by closing its input
    try:
        os.nice(NICE)  # the scan before the view, when the two want the same core
    except OSError:
        pass
    try:
        serve(sys.stdin.buffer, os.fdopen(os.dup(sys.stdout.fileno()), "wb"), int(sys.argv[1]))
    except Exception as _exc:
        print(f"{type(_exc).__name__}: {_exc}", file=sys.stderr)
        sys.exit(1)
