"""systemd service notification (``Type=notify``), without a dependency.

When ``$NOTIFY_SOCKET`` is set, :class:`Notifier` sends ``READY=1`` once the station is
active, ``WATCHDOG=1`` from the scan loop itself every half ``$WATCHDOG_USEC`` (so a
hung loop gets killed by systemd), ``STATUS=...`` lines, and ``STOPPING=1`` on the way
out. The protocol is one AF_UNIX datagram per message; an address starting with ``@``
is abstract (the ``@`` becomes a NUL byte). Send errors are ignored: notification must
never stop a run.
"""
from __future__ import annotations

import os
import socket


class Notifier:
    """Talks to systemd's notification socket."""

    def __init__(self, address: str, watchdog_usec: int | None = None):
        addr = "\0" + address[1:] if address.startswith("@") else address
        self._addr = addr
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.setblocking(False)
        self.watchdog_interval = watchdog_usec / 2e6 if watchdog_usec else None
        """Seconds between WATCHDOG=1 messages (half of WATCHDOG_USEC), or None."""

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> Notifier | None:
        """A Notifier when ``NOTIFY_SOCKET`` is set (and ``WATCHDOG_PID``, if set, is us), else None."""
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET")
        if not address:
            return None
        usec = None
        pid = env.get("WATCHDOG_PID")
        if env.get("WATCHDOG_USEC") and (not pid or pid == str(os.getpid())):
            try:
                usec = int(env["WATCHDOG_USEC"])
            except ValueError:
                usec = None
        return cls(address, usec)

    def send(self, message: str) -> None:
        try:
            self._sock.sendto(message.encode(), self._addr)
        except OSError:
            pass

    def ready(self, status: str = "") -> None:
        self.send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def stopping(self, status: str = "") -> None:
        self.send("STOPPING=1" + (f"\nSTATUS={status}" if status else ""))

    def close(self) -> None:
        self._sock.close()
