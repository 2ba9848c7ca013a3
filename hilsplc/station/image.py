"""The process image, and the check of the station's signal wiring.

The process image is one flat ``list`` of floats with a name and a unit per slot.
Devices write their inputs into it in the read phase, blocks read and write it in
station order, and devices send their outputs from it in the write phase.

:func:`wire` is run before the first scan. It maps each component's ports to signal
names (a port keeps its own name unless the instance's ``signals:`` renames it) and
rejects, as a :class:`~hilsplc.errors.WiringError`: a port the ``signals:`` mapping
names but the component does not have; a signal read but never written; a signal
written by two components; a signal declared with two different units.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from hilsplc.contract.component import Component
from hilsplc.contract.params import did_you_mean
from hilsplc.errors import Location, WiringError

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Wired:
    """A component with its location and port -> signal mapping, as wiring sees it."""

    label: str  # "devices.force" / "blocks.dynamics"
    component: Component
    signals: Mapping[str, str]
    location: Location


@dataclass(frozen=True)
class SignalInfo:
    name: str
    unit: str
    writer: str
    readers: tuple[str, ...]


STATUS_PREFIX = "status__"


def status_signal(device: str) -> str:
    """The name of ``device``'s status signal in the image and the record: ``status__DEVICE``."""
    return STATUS_PREFIX + device


class ProcessImage:
    """Named signals with units over one list of floats (``values``)."""

    def __init__(self, signals: Sequence[SignalInfo]):
        self.signals = tuple(signals)
        self.names = tuple(s.name for s in signals)
        self.units = tuple(s.unit for s in signals)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.values: list[float] = [0.0] * len(self.names)

    def __getitem__(self, name: str) -> float:
        return self.values[self.index[name]]

    def __setitem__(self, name: str, value: float) -> None:
        self.values[self.index[name]] = float(value)

    def with_status(self, devices: Sequence[str]) -> ProcessImage:
        """This image with a status signal per device appended (:func:`status_signal`: 0 OK, 1 STALE, 2 FAULT
        in the scan, written by the executive, ``writer`` ``"scan"``): the record shows a stale reading as
        stale. The slots of the signals already there do not move. WiringError when a station signal has
        the name of one."""
        names = set(self.names)
        extra = []
        for dev in devices:
            name = status_signal(dev)
            if name in names:
                raise WiringError(f"signal {name!r} has the name of device {dev}'s status column "
                                  "(the record's status__DEVICE): rename it")
            extra.append(SignalInfo(name, "1", "scan", ()))
        return ProcessImage([*self.signals, *extra])

    def header(self) -> list[str]:
        """Column names with units, e.g. ``v[m/s]``."""
        return [f"{n}[{u}]" for n, u in zip(self.names, self.units)]


def wire(items: Sequence[Wired]) -> tuple[ProcessImage, list[dict[str, int]]]:
    """Check the wiring of ``items`` (devices first, then blocks, in station order).

    Returns the process image and, per item, its port -> slot mapping.
    """
    writers: dict[str, tuple[str, str, Location]] = {}  # signal -> (label, unit, location)
    readers: dict[str, list[tuple[str, str, Location]]] = {}
    order: list[str] = []
    port_maps: list[tuple[dict[str, str], dict[str, str]]] = []
    for it in items:
        for port, sig in it.signals.items():
            if not _NAME.fullmatch(sig) or sig == "t":
                raise WiringError(f"invalid signal name {sig!r}: a letter or _ then letters, digits or _ "
                                  "('t' is the scan time)", location=it.location, key=f"{it.label}.signals.{port}")
        ports = it.component.ports()
        all_ports = set(ports.reads) | set(ports.writes)
        for port in it.signals:
            if port not in all_ports:
                raise WiringError(f"no port {port!r}{did_you_mean(port, all_ports)} "
                                  f"(ports: {', '.join(sorted(all_ports)) or 'none'})",
                                  location=it.location, key=f"{it.label}.signals.{port}")
        reads = {p: it.signals.get(p, p) for p in ports.reads}
        writes = {p: it.signals.get(p, p) for p in ports.writes}
        port_maps.append((reads, writes))
        for port, sig in writes.items():
            unit = ports.writes[port]
            if sig in writers:
                other = writers[sig][0]
                raise WiringError(f"signal {sig!r} is written by both {other} and {it.label}",
                                  location=it.location, key=f"{it.label}.signals.{port}")
            writers[sig] = (it.label, unit, it.location)
            order.append(sig)  # new: a signal written twice was refused above
        for port, sig in reads.items():
            readers.setdefault(sig, []).append((it.label, ports.reads[port], it.location))
    for sig, rs in readers.items():
        if sig not in writers:
            label, _, loc = rs[0]
            raise WiringError(f"signal {sig!r} is read by {', '.join(r[0] for r in rs)} but written by no device "
                              f"or block{did_you_mean(sig, writers)}", location=loc, key=label)
        w_label, w_unit, _ = writers[sig]
        for label, unit, loc in rs:
            if unit != w_unit:
                raise WiringError(f"signal {sig!r} is written by {w_label} in [{w_unit}] but read by {label} "
                                  f"in [{unit}]", location=loc, key=label)
    signals = [SignalInfo(s, writers[s][1], writers[s][0], tuple(r[0] for r in readers.get(s, ())))
               for s in order]
    image = ProcessImage(signals)
    slots = []
    for reads, writes in port_maps:
        m = {p: image.index[s] for p, s in reads.items()}
        m.update({p: image.index[s] for p, s in writes.items()})
        slots.append(m)
    return image, slots
