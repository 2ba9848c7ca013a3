"""Headless runs under systemd: :mod:`~hilsplc.systemd.notify` (sd_notify: READY, WATCHDOG, STATUS)
and :mod:`~hilsplc.systemd.unit` (writing a service unit for a station)."""
