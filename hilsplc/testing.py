"""Helpers for testing blocks and devices outside a station (for plugin authors too).

``standalone(cls, period=0.1, **params)`` validates ``params`` against the type's schema
(exactly as a station file would be), builds the instance with a virtual clock, binds it
to a fresh process image holding just its own ports, calls ``reset()`` for a block, and
returns ``(instance, image, slots)``: write inputs with ``image[slots["F_hat"]] = ...``,
call ``update(t)`` (or ``read``/``write``), read outputs the same way.

``wait_until(condition, timeout)`` polls a condition until a deadline, for tests that wait for
something another thread or process does (an emulator's reply, a run's first rows): never a
fixed sleep, and a clear failure when the deadline passes.

``EmulatorThread`` is the base of the plugins' emulators (one background thread, ``start``/``stop``,
a context manager); ``open_raw_pty()`` and ``close_fds()`` give an emulated serial device its port.

``EmulatorProcess(module, *args)`` runs an emulator's command line (``python -m MODULE ARGS``) in a child
process, for tests across processes: its first stdout line is the port it serves (``port``; with
``ready=True`` a line ``ready`` must follow), ``command(line)`` writes a line to its stdin and returns
its one-line answer, ``close()`` (also ``with``) closes its stdin and waits for it to end (SIGTERM at
once for one that serves on after its stdin closes, ``ends_at_eof=False``), then SIGTERM, then SIGKILL.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any, Self

from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.component import Block, Component, Context, Device


def standalone(cls: type[Component], period: float = 0.1, *, name: str = "b", seed: int = 0,
               clock: Any = None, lookup: Callable[[str], Device] | None = None,
               **params: Any) -> tuple[Any, list[float], dict[str, int]]:
    """Build one block or device on its own; see the module docstring."""
    kind = "devices" if issubclass(cls, Device) else "blocks"
    p = cls.schema().validate(params, prefix=f"{kind}.{name}")
    ctx = Context(name=name, period=period, clock=clock or VirtualClock(), seed=seed, station_dir=Path("."),
                  lookup=lookup or (lambda n: None))  # alone: no device to find
    comp = cls(name, p, ctx)
    ports = comp.ports()
    names = list(dict.fromkeys(list(ports.reads) + list(ports.writes)))
    slots = {n: i for i, n in enumerate(names)}
    image = [0.0] * len(names)
    comp.bind(image, slots)
    if isinstance(comp, Block):
        comp.reset()
    return comp, image, slots


def wait_until(condition: Callable[[], Any], timeout: float = 5.0, *, interval: float = 0.005,
               what: str | Callable[[], str] = "") -> Any:
    """Call ``condition()`` every ``interval`` seconds until it returns a true value; return that value.

    Raises ``AssertionError`` (a test failure) when ``timeout`` seconds of wall time pass first,
    saying ``what`` was awaited (a string, or a callable giving one at failure time, e.g. the
    state seen last). The condition is always called once more at the deadline.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            value = condition()
            if value:
                return value
            text = what() if callable(what) else what
            raise AssertionError(f"not reached within {timeout:g} s: {text or condition!r}")
        time.sleep(interval)


def open_raw_pty() -> tuple[int, int, str]:
    """A pseudo-terminal for an emulated serial device: ``(master, slave, port)``.

    The slave is raw (no echo, no CR/LF translation) and the master non-blocking; an emulator keeps
    the slave open, so that its master never sees EIO when the client closes the port; ``port`` is
    the path a client opens."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def close_fds(*fds: int) -> None:
    """Close each descriptor >= 0, ignoring one already closed."""
    for fd in fds:
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)


class EmulatorThread:
    """The one background thread of an emulator, and its context manager.

    ``start()`` (once: idempotent while running) calls ``_open()``, then runs ``_run()`` in a daemon
    thread until ``stop()``; ``_run`` loops until ``self._stop`` is set. ``stop()`` (idempotent) sets
    it, joins the thread for at most :attr:`JOIN` seconds, then calls ``_close()``. ``with emu:``
    starts and stops it. Subclasses call ``super().__init__()`` and define ``_run``, and
    ``_open``/``_close``/``_thread_name`` as they need."""

    JOIN = 2.0

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _open(self) -> None:
        """Acquire what the thread serves (a pty, a bus); called by ``start()`` before the thread."""

    def _close(self) -> None:
        """Release what ``_open`` acquired; called by ``stop()`` after the thread ended."""

    def _thread_name(self) -> str:
        return type(self).__name__

    def _run(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        if self._thread is None:
            self._open()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=self._thread_name(), daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(self.JOIN)
        self._close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class EmulatorProcess:
    """An emulator's command line in a child process, driven through its stdin (module docstring)."""

    WAIT = 10.0

    def __init__(self, module: str, *args: str, ready: bool = False, cwd: str | Path | None = None,
                 ends_at_eof: bool = True):
        self.ends_at_eof = ends_at_eof
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, cwd=cwd)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        if not self.port:
            self.close()
            raise RuntimeError(f"python -m {module} printed no port (exit status {self.proc.returncode})")
        if ready:
            line = self.proc.stdout.readline().strip()
            if line != "ready":
                self.close()
                raise RuntimeError(f"python -m {module}: expected 'ready', got {line!r}")

    def command(self, line: str) -> str:
        """Write ``line`` to the emulator's stdin; its one-line answer."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def close(self) -> None:
        """Close its stdin and wait WAIT s for the end; then SIGTERM, then SIGKILL (module docstring)."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        for stop in (None if self.ends_at_eof else self.proc.terminate, self.proc.terminate, self.proc.kill):
            if self.proc.poll() is not None:
                break
            if stop is not None:
                stop()
            try:
                self.proc.wait(self.WAIT)
            except subprocess.TimeoutExpired:
                continue
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
