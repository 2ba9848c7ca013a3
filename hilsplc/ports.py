"""One owner per piece of hardware: the exclusive locks of ports, adapters and bus channels.

A second ``hilsplc run`` on a rig that is already running (an operator's slip) must not open its
hardware: opening an slcan adapter sends it ``C``/``S6``/``O``, which closes the bus under the
first run. Every device that opens a port, an adapter or a bus channel therefore takes it with
:func:`lock_port` or :func:`lock_channel` **before** it opens anything, and releases it in its
``on_close`` (:meth:`PortLock.release`). The plugins that open hardware (hilsplc-can's bus, so
every CAN device; hilsplc-leptrino; hilsplc-serial-scale; hilsplc-modbus) all use these two functions.

What a lock is:

* a **lock file** ``<lock dir>/<key>.lock``, held with ``fcntl.flock(LOCK_EX | LOCK_NB)`` on its open
  descriptor (so it dies with the process, even after a SIGKILL: no stale lock to clean up), and
  holding the owner's pid and command line. The key of a serial port is its **resolved** path
  (``os.path.realpath``: ``/dev/serial/by-id/...`` and the rig emulator's symlinks name the tty they
  point at), that of a CAN channel ``can-<interface>-<channel>``. The lock directory is
  ``$HILSPLC_LOCK_DIR`` when set, else ``/run/lock/hilsplc`` when it can be made there, else
  ``<temp dir>/hilsplc-lock``; the first one made is world-writable and sticky, so every user of the
  rig meets the same locks. Lock files are never deleted (deleting a lock file races with its next
  owner); the next owner rewrites the content;
* with ``tty=True`` (a port opened by code that does not lock it itself, such as python-can's slcan
  interface), also ``flock`` on a descriptor of the tty itself, which is what pyserial's
  ``exclusive=True`` takes: a pyserial program (or another hilsplc) that opens the port exclusively
  is refused, and so is hilsplc when such a program holds it;
* python-can's ``virtual`` channels exist inside one process only (two processes never share one),
  so their lock is the process's own table: two devices of one process on one virtual channel are
  refused, two processes never are.

A port that is already held raises :class:`PortBusyError`, a :class:`~hilsplc.errors.DeviceError`
whose one-line message names the port (and the path it resolves to) and its holder: the pid and
command line of the process (``/proc/<pid>/cmdline`` when readable, else what the lock file says),
or the device of this process that holds it. The executive refuses a run whose device raises it
at configure (``ended: "refused"``, exit status 2: nothing was started), and ``hilsplc safe``
refuses to seize a port a run holds (:func:`hilsplc.scan.lifecycle.apply_safe_outputs`).
Nothing here runs per scan: locks are taken at configure time and released at close.

:func:`holder` says who holds a port now (None: nobody), without taking it.

:func:`open_serial` opens a serial port (after :func:`lock_port`) the one way every serial plugin
does: with pyserial's ``exclusive=True`` where the URL handler takes it, and a failure as a
:class:`~hilsplc.errors.DeviceError` saying why for a lab engineer (:func:`open_error`: busy, not
there, no permission), naming the device; :func:`close_serial` closes it without ever raising.

**At check time** (``hilsplc check``, and so ``hilsplc run`` before anything is opened), each device
says what it takes for itself alone, a device's optional ``claims()`` (a list of :class:`Claim`), and
the station is refused when two devices claim one thing: two serial devices (or a serial device and
an slcan adapter) on one port, two ``can.bus`` devices on one channel, two CAN devices with one CAN
id on one bus. The :class:`~hilsplc.errors.StationError` points at the second instance and names the
first one's ``file:line`` too.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import re
import shlex
import stat
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilsplc.errors import DeviceError

__all__ = ["LOCK_DIR_ENV", "Claim", "Holder", "PortBusyError", "PortLock", "channel_key", "holder", "lock_channel",
           "lock_dir", "lock_port", "port_key", "serial_port_claims"]

LOCK_DIR_ENV = "HILSPLC_LOCK_DIR"
"""The environment variable that sets the lock directory (tests, or a site's own choice)."""
PROCESS_LOCAL_INTERFACES = frozenset({"virtual"})
"""python-can interfaces whose channels exist inside one process only: locked in the process's own table."""
UNLOCKED_URL_SCHEMES = ("loop://",)
"""pyserial URLs that are no shared device (each open is a device of its own): never locked."""
HOLDER_WAIT = 0.5
"""Seconds :func:`holder` waits for a holder that has just taken a lock to write its pid into it."""

_table_lock = threading.Lock()
_held: dict[str, str] = {}
"""Key -> the device of this process that holds it (every lock this process holds, whatever its kind)."""


@dataclass(frozen=True)
class Claim:
    """Something a device takes for itself alone (a device's optional ``claims()``), checked at build time.

    ``key`` identifies the thing (``("port", "/dev/ttyACM0")``, ``("can-id", "can0", 0x181, False)``): two
    devices whose claims have equal keys conflict, unless both claims have the same ``shared`` tag (not
    None), which makes the thing shared by design among its users (the CANopen NMT and SYNC ids among the
    CANopen drives of a bus). ``what`` says it for a lab engineer ("CAN id 0x181 (TPDO1 of CANopen node
    1) on bus can0")."""

    key: tuple[object, ...]
    what: str
    shared: str | None = None

    def conflicts(self, other: Claim) -> bool:
        return self.key == other.key and (self.shared is None or self.shared != other.shared)


@dataclass(frozen=True)
class Holder:
    """Who holds a port: a process (``pid``, ``command``) or a device of this process (``device``)."""

    pid: int | None = None
    command: str = ""
    device: str = ""

    def __str__(self) -> str:
        if self.device:
            return f"device {self.device!r} of this process (pid {os.getpid()})"
        if self.pid is None:
            return "another process (it did not say which)"
        return f"pid {self.pid} ({self.command or 'command line unknown'})"


class PortBusyError(DeviceError):
    """A port, an adapter or a bus channel is held by someone else: nothing was opened.

    ``port`` is the name the station gave, ``resolved`` what it resolves to (or ``port``),
    ``holder`` who holds it (None: a program that locks the tty without saying who it is)."""

    def __init__(self, device: str, port: str, resolved: str, holder: Holder | None, what: str = "port"):
        self.port = port
        self.resolved = resolved
        self.holder = holder
        named = port if resolved == port else f"{port} (= {resolved})"
        who = str(holder) if holder is not None else \
            f"another program (it locks the tty: see fuser -v {resolved})"
        super().__init__(device, f"{what} {named} is in use by {who}: one owner per piece of hardware; "
                                 "stop that one first")


class PortLock:
    """A held lock (:func:`lock_port`, :func:`lock_channel`): :meth:`release` gives it back (idempotent);
    the operating system gives it back when the process ends, however it ends."""

    def __init__(self, key: str, device: str, fds: tuple[int, ...]):
        self.key = key
        self.device = device
        self._fds = fds
        self.held = True

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)  # closing the descriptor releases its flock
        with _table_lock:
            if _held.get(self.key) == self.device:
                del _held[self.key]

    def __enter__(self) -> PortLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"PortLock({self.key!r}, device={self.device!r}, {'held' if self.held else 'released'})"


def lock_dir() -> Path:
    """The directory of the lock files (see the module docstring); made when missing."""
    env = os.environ.get(LOCK_DIR_ENV)
    if env:
        path = Path(env)
        path.mkdir(parents=True, exist_ok=True)
        return path
    for parent, name in ((Path("/run/lock"), "hilsplc"), (Path(tempfile.gettempdir()), "hilsplc-lock")):
        path = parent / name
        if path.is_dir() and os.access(path, os.W_OK | os.X_OK):
            return path
        if parent.is_dir() and os.access(parent, os.W_OK | os.X_OK):
            try:
                path.mkdir(exist_ok=True)
                with contextlib.suppress(OSError):  # another user's directory: keep its mode
                    path.chmod(0o1777)              # every user of the rig meets the same locks
            except OSError:
                continue
            if os.access(path, os.W_OK | os.X_OK):
                return path
    raise OSError(errno.EACCES, "no writable lock directory (/run/lock/hilsplc, the temp dir); "
                                f"set {LOCK_DIR_ENV}")


def port_key(port: str) -> str | None:
    """The identity of serial port ``port``: its resolved path (a URL: itself); None for a URL that is no
    shared device (``loop://``). ``/dev/ttyACM0@115200`` (python-can's slcan form) is ``/dev/ttyACM0``."""
    if "://" in port:
        return None if port.startswith(UNLOCKED_URL_SCHEMES) else port
    path = port.split("@", 1)[0] if "@" in port and not os.path.exists(port) else port
    return os.path.realpath(path)


def channel_key(interface: str, channel: str) -> str:
    """The identity of a CAN channel: ``can-<interface>-<channel>`` (slcan: the resolved port)."""
    if interface == "slcan":
        return port_key(channel) or f"can-slcan-{channel}"
    return f"can-{interface}-{channel}"


def _file_name(key: str) -> str:
    readable = re.sub(r"[^A-Za-z0-9._-]+", "_", key).strip("_")[:80] or "port"
    return f"{readable}-{hashlib.sha1(key.encode()).hexdigest()[:10]}.lock"


def _own_command() -> str:
    try:
        raw = Path("/proc/self/cmdline").read_bytes()
        parts = [p.decode(errors="replace") for p in raw.split(b"\0") if p]
    except OSError:
        parts = [sys.executable, *sys.argv]
    return _one_line(shlex.join(parts))


def _one_line(text: str) -> str:
    text = "".join(ch if ch.isprintable() else "?" for ch in text)
    return text if len(text) <= 200 else text[:197] + "..."


def _process_command(pid: int) -> str | None:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None
    parts = [p.decode(errors="replace") for p in raw.split(b"\0") if p]
    return _one_line(shlex.join(parts)) if parts else None


def _read_holder(path: Path) -> Holder | None:
    """The pid and command written in lock file ``path`` (waiting briefly for a holder that has just
    taken it); None when it says nothing."""
    deadline = time.monotonic() + HOLDER_WAIT
    while True:
        try:
            text = path.read_text(errors="replace")
        except OSError:
            text = ""
        first, _, rest = text.partition("\n")
        if first.strip().isdigit() and rest.endswith("\n"):
            pid = int(first)
            return Holder(pid, _process_command(pid) or _one_line(rest.strip()))
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.01)


def _open_lock_file(path: Path) -> int:
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except PermissionError:  # another user's lock file (a sticky directory): flock works on a read-only fd
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    with contextlib.suppress(OSError):
        os.fchmod(fd, 0o666)
    return fd


def _take_file(key: str, device: str, port: str, resolved: str, what: str) -> int:
    path = lock_dir() / _file_name(key)
    fd = _open_lock_file(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise PortBusyError(device, port, resolved, _read_holder(path) or Holder(), what) from None
    except OSError:
        os.close(fd)
        raise
    with contextlib.suppress(OSError):  # a read-only lock file: held, but it cannot say by whom
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n{_own_command()}\n".encode(), 0)
    return fd


def _take_tty(path: str, device: str, port: str, what: str) -> int | None:
    """flock a descriptor of the tty ``path`` (pyserial's ``exclusive``); None when it is no tty we can open
    (the real open then says why)."""
    try:
        if not stat.S_ISCHR(os.stat(path).st_mode):
            return None
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise PortBusyError(device, port, path, None, what) from None
        return None
    return fd


def _take(key: str, device: str, port: str, resolved: str, what: str, *, local: bool, tty: str | None) -> PortLock:
    with _table_lock:
        other = _held.get(key)
        if other is not None:
            raise PortBusyError(device, port, resolved, Holder(device=other), what)
        _held[key] = device  # reserved while the files are taken (another thread of this process waits here)
    fds: list[int] = []
    try:
        if not local:
            fds.append(_take_file(key, device, port, resolved, what))
            if tty is not None:
                fd = _take_tty(tty, device, port, what)
                if fd is not None:
                    fds.append(fd)
    except BaseException:
        for fd in fds:
            os.close(fd)
        with _table_lock:
            _held.pop(key, None)
        raise
    return PortLock(key, device, tuple(fds))


def lock_port(port: str, device: str, *, tty: bool = False, what: str = "port") -> PortLock | None:
    """Take serial port ``port`` for ``device`` (its instance name) until :meth:`PortLock.release`.

    Raises :class:`PortBusyError` when it is held; returns None for a URL that is no shared device
    (``loop://``). ``tty=True`` also flocks the tty itself (for code that opens it without
    pyserial's ``exclusive=True``); a device that opens with ``exclusive=True`` leaves it False (its
    own descriptor takes that flock). Call it before opening the port, never per scan."""
    key = port_key(port)
    if key is None:
        return None
    resolved = key if "://" not in key else port
    return _take(key, device, port, resolved, what, local=False, tty=key if tty and "://" not in key else None)


def open_error(port: str, exc: BaseException) -> str:
    """Why ``port`` could not be opened, for a lab engineer (busy, unplugged, no permission, else the error)."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY) or "exclusively lock" in text:
        return f"port {port} is busy (opened by another program)"
    if code == errno.ENOENT or "No such file" in text:
        return f"port {port} does not exist (unplugged? see ls /dev/serial/by-id/)"
    if code == errno.EACCES:
        return f"no permission to open port {port} (is the user in the dialout group?)"
    return f"cannot open port {port}: {text}"


def open_serial(port: str, device: str, **kwargs: Any) -> Any:
    """``serial.serial_for_url(port, exclusive=True, **kwargs)`` (without ``exclusive`` for a URL handler that
    does not take it); DeviceError naming ``device`` and why (:func:`open_error`) when it cannot be opened.
    Take the port with :func:`lock_port` first, and release that lock when this raises."""
    import serial
    try:
        try:
            return serial.serial_for_url(port, exclusive=True, **kwargs)
        except (TypeError, ValueError) as exc:  # a URL handler without exclusive=
            if "exclusive" not in str(exc):
                raise
            return serial.serial_for_url(port, **kwargs)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise DeviceError(device, open_error(port, exc)) from None


def close_serial(ser: Any) -> None:
    """Close a port :func:`open_serial` opened (None: nothing); never raises (a device's close must not)."""
    if ser is not None:
        with contextlib.suppress(Exception):
            ser.close()


def lock_channel(interface: str, channel: str, device: str) -> PortLock | None:
    """Take CAN channel ``channel`` of python-can interface ``interface`` for ``device``; see :func:`lock_port`.

    ``slcan`` locks the adapter's serial port (and its tty, python-can opens it without a lock);
    ``virtual`` only in this process (:data:`PROCESS_LOCAL_INTERFACES`); any other interface with a
    lock file keyed ``can-<interface>-<channel>``."""
    if interface == "slcan":
        return lock_port(channel, device, tty=True, what="slcan adapter")
    key = channel_key(interface, channel)
    return _take(key, device, channel, channel, f"CAN channel ({interface})", local=interface in
                 PROCESS_LOCAL_INTERFACES, tty=None)


def holder(port: str, *, interface: str | None = None) -> Holder | None:
    """Who holds serial port ``port`` (or, with ``interface``, that CAN channel) now; None when nobody does.

    Takes nothing: the lock file is tried and given back at once."""
    if interface is not None and interface != "slcan":
        key = channel_key(interface, port)
        local = interface in PROCESS_LOCAL_INTERFACES
    else:
        found = port_key(port)
        if found is None:
            return None
        key, local = found, False
    with _table_lock:
        if key in _held:
            return Holder(device=_held[key])
    if local:
        return None
    path = lock_dir() / _file_name(key)
    if not path.exists():
        return None
    fd = _open_lock_file(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_holder(path) or Holder()
    finally:
        os.close(fd)
    return None


def serial_port_claims(port: str) -> list[Claim]:
    """What a device on the serial ``port`` alone uses, for its ``claims()``: the port, resolved (two names of
    one tty are one port); none for a port that is no path (a pyserial URL)."""
    key = port_key(port)
    return [] if key is None else [Claim(("port", key), f"serial port {port}")]

