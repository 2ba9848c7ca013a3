"""The control socket: ``RUN_DIR/control.sock``, through which ``hilsplc set``, ``force`` and ``unforce``
change a running station.

Contract:

* a Unix stream socket in the run directory, created owner-only (mode 0600, under a umask that
  never lets it be otherwise for a moment), served by one thread of the run's process; it is
  removed when the run ends. Only the run's user (and root) can connect;
* one request per connection: a line of JSON, ``{"op": "set", "key": "blocks.dynamics.d", "value": "0.99"}``,
  ``{"op": "force", "key": "F_vir", "value": "12 N"}``, ``{"op": "unforce", "key": "F_vir"}`` or
  ``{"op": "get"}``; one line of JSON back: ``{"ok": true, "t": ..., "scan": ..., "old": ..., "new": ...}``
  once the scan thread applied it, ``{"ok": false, "error": "..."}`` when it was refused (the same
  validation and refusals as Foxglove's, :class:`hilsplc.scan.online.Online`), or, when the scan
  thread did not reach a boundary within the wait, ``{"ok": false, "error": ...}`` after the request
  was withdrawn (a change is never reported unapplied and then applied);
* the change's source is the connecting process's user, from the kernel (``SO_PEERCRED``):
  ``"control socket: user NAME (uid U, pid P)"``;
* a client that sends nothing, or too much (more than 64 KiB), is dropped after ``CLIENT_TIMEOUT``;
  nothing a client does reaches the scan thread but a queued request.

A run directory's path may be longer than a socket address allows (108 bytes): the socket is then
bound and reached through ``/proc/self/fd/N/``, N a descriptor of the run directory.
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import pwd
import socket
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hilsplc.errors import UsageError
from hilsplc.scan.online import ChangeRefused, Online

__all__ = ["CONTROL_SOCKET", "ControlServer", "request"]

log = logging.getLogger("hilsplc")

CONTROL_SOCKET = "control.sock"
CLIENT_TIMEOUT = 2.0
"""Seconds a client has to send its request line."""
MAX_REQUEST = 64 * 1024
MAX_REPLY = 16 * 1024 * 1024
"""The longest answer a client reads (a get of a station with thousands of parameters)."""
_MAX_ADDRESS = 100


@contextlib.contextmanager
def _address(run_dir: Path) -> Iterator[str]:
    """The socket's address: its path, or ``/proc/self/fd/N/control.sock`` when the path is too long."""
    path = str(run_dir / CONTROL_SOCKET)
    if len(os.fsencode(path)) <= _MAX_ADDRESS:
        yield path
        return
    fd = os.open(run_dir, os.O_PATH | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        yield f"/proc/self/fd/{fd}/{CONTROL_SOCKET}"
    finally:
        os.close(fd)


class ControlServer:
    """Serves ``run_dir/control.sock`` for ``online`` (see the module docstring). :meth:`start` binds it
    (OSError when it cannot), :meth:`close` stops the thread and removes the socket."""

    def __init__(self, run_dir: Path, online: Online, *, wait: float = 5.0):
        self.dir = Path(run_dir)
        self.path = self.dir / CONTROL_SOCKET
        self.online = online
        self.wait = wait
        """Seconds a request may wait for the scan boundary that applies it."""
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        old = os.umask(0o177)  # srw------- from the start: never a moment with wider permissions
        try:
            with _address(self.dir) as address:
                sock.bind(address)
        except OSError:
            sock.close()
            raise
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        sock.listen(8)
        sock.settimeout(0.25)
        self._sock = sock
        self._thread = threading.Thread(target=self._serve, name="hilsplc-control", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        with contextlib.suppress(OSError):
            self.path.unlink()

    def _serve(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with conn:
                try:
                    self._handle(conn)
                except (OSError, ValueError) as exc:
                    log.info("control socket: a client was dropped: %s", exc)

    def _handle(self, conn: socket.socket) -> None:
        conn.settimeout(CLIENT_TIMEOUT)
        source = _peer(conn)
        data = _read_line(conn)
        try:
            msg = json.loads(data.partition(b"\n")[0] or b"null")
            if not isinstance(msg, dict):
                raise ValueError("a request is a JSON object")
            reply = self._answer(msg, source)
        except ValueError as exc:
            reply = {"ok": False, "error": f"malformed request: {exc}"}
        conn.sendall(json.dumps(reply, default=str).encode() + b"\n")

    def _answer(self, msg: dict[str, Any], source: str) -> dict[str, Any]:
        online, op, key = self.online, msg.get("op"), msg.get("key")
        if op == "get":
            return {"ok": True, "phase": online.phase, "parameters": online.values(), "forced": dict(online.forced),
                    "forceable": list(online.forceable)}
        if not isinstance(key, str):
            return {"ok": False, "error": "malformed request: key must be a string"}
        try:
            if op == "set":
                req = online.request_set(key, msg.get("value"), source)
            elif op == "force":
                req = online.request_force(key, msg.get("value"), source)
            elif op == "unforce":
                req = online.request_unforce(key, source)
            else:
                return {"ok": False, "error": f"malformed request: unknown op {op!r} (set, force, unforce, get)"}
        except ChangeRefused as exc:
            return {"ok": False, "error": str(exc)}
        outcome = req.wait(self.wait)
        if outcome is None and online.withdraw(req):
            return {"ok": False, "error": f"{key}: not applied: the run reached no scan boundary within "
                                          f"{self.wait:g} s (withdrawn)"}
        return req.wait(1.0) or {"ok": False, "error": f"{key}: no outcome"}


def _read_line(sock: socket.socket, limit: int = MAX_REQUEST) -> bytes:
    """Bytes from ``sock`` up to its first line end (or its end); ValueError past ``limit`` bytes."""
    data = b""
    while b"\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
        if len(data) > limit:
            raise ValueError(f"a line longer than {limit} bytes")
    return data


def _peer(conn: socket.socket) -> str:
    """The connecting process's user, from the kernel."""
    try:
        pid, uid, _gid = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                              struct.calcsize("3i")))
    except OSError:
        return "control socket: unknown user"
    try:
        name = pwd.getpwuid(uid).pw_name
    except KeyError:
        name = str(uid)
    return f"control socket: user {name} (uid {uid}, pid {pid})"


def request(run_dir: str | Path, msg: dict[str, Any], *, timeout: float = 10.0) -> dict[str, Any]:
    """Send one request to the control socket of the run in ``run_dir``; its reply. UsageError when the
    run has no control socket (it ended, or it serves none) or cannot be reached."""
    run_dir = Path(run_dir)
    path = run_dir / CONTROL_SOCKET
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir} is not a run directory", option="RUN_DIR")
    if not path.exists():
        raise UsageError(f"{path} does not exist: the run has ended, has not started, or serves no control "
                         "socket (live.control: false)", option="RUN_DIR")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
    sock.settimeout(timeout)
    try:
        with _address(run_dir) as address:
            sock.connect(address)
        sock.sendall(json.dumps(msg).encode() + b"\n")
        data = _read_line(sock, MAX_REPLY)
    except ValueError:
        raise UsageError(f"{path}: the run's answer is longer than {MAX_REPLY} bytes", option="RUN_DIR") from None
    except (ConnectionRefusedError, FileNotFoundError):
        raise UsageError(f"{path}: no run is listening (it has ended)", option="RUN_DIR") from None
    except PermissionError:
        raise UsageError(f"{path}: permission denied (only the run's user may change it)", option="RUN_DIR") from None
    except TimeoutError:
        raise UsageError(f"{path}: no answer within {timeout:g} s", option="RUN_DIR") from None
    finally:
        sock.close()
    try:
        reply = json.loads(data.partition(b"\n")[0])
    except ValueError:
        raise UsageError(f"{path}: the run gave no valid answer", option="RUN_DIR") from None
    if not isinstance(reply, dict):
        raise UsageError(f"{path}: the run gave no valid answer", option="RUN_DIR")
    return reply
