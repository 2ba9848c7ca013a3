"""A drive on python-can's virtual bus against the emulator, scanned by hand (read, write, SYNC)."""
from __future__ import annotations

import itertools
from collections.abc import Iterator
from typing import Any

import pytest

from hilsplc import DeviceError
from hilsplc.testing import standalone, wait_until
from hilsplc_can import CanBus
from hilsplc_cia402 import Cia402Drive
from hilsplc_cia402.emulator import DriveEmulator

_channels = itertools.count()


class Rig:
    """A can.bus, an emulated drive per node and the drives; ``scan()`` is one scan of the executive."""

    def __init__(self, faults: tuple[str, ...] = (), nodes: tuple[int, ...] = (2,), **params: Any):
        self.channel = f"cia402-test-{next(_channels)}"
        self.emus = {n: DriveEmulator(self.channel, n, faults=faults) for n in nodes}
        self.bus, _, _ = standalone(CanBus, name="can0", interface="virtual", channel=self.channel)
        self.drives = []
        self.images = []
        for n in nodes:
            drv, img, slots = standalone(Cia402Drive, name=f"drive{n}", lookup=lambda name: self.bus,
                                         node_id=n, **params)
            drv.link()
            self.drives.append(drv)
            self.images.append((img, slots))
        self.drive, self.emu = self.drives[0], self.emus[nodes[0]]
        self.image, self.slots = self.images[0]
        self.t = 0.0
        self.bus.configure()

    def configure(self) -> None:
        for d in self.drives:
            d.configure()

    def start(self) -> None:
        self.configure()
        for d in self.drives:
            d.activate()

    def scan(self, tpdo: bool = True) -> list[int]:
        """read, write, end of scan (SYNC); then wait for each emulator to see the SYNC and, if ``tpdo``, its TPDO."""
        statuses = [d.read(self.t) for d in self.drives]
        for d in self.drives:
            d.write(self.t)
        before = {n: e.syncs for n, e in self.emus.items()}
        counts = [d.decoder.tpdo1_count for d in self.drives]
        self.bus.end_of_scan(self.t)
        self.t += 0.01
        wait_until(lambda: all(e.syncs > before[n] for n, e in self.emus.items()), 2.0, what="the SYNC")
        if tpdo:
            wait_until(lambda: all(d.decoder.tpdo1_count > k for d, k in zip(self.drives, counts)), 2.0,
                       what="the TPDOs")
        return statuses

    def scan_until(self, status: int, timeout: float = 3.0) -> int:
        """Scan until the first drive's read returns ``status``; the number of scans it took."""
        n = 0

        def hit() -> bool:
            nonlocal n
            n += 1
            return self.scan(tpdo=False)[0] == status
        wait_until(hit, timeout, interval=0.001, what=lambda: f"status {status} ({self.drive.fault_reason!r})")
        return n

    def close(self) -> None:
        for d in self.drives:
            for step in (d.safe, d.deactivate, d.close):
                try:
                    step()
                except DeviceError:      # a test's drive that never answered
                    pass
        self.bus.close()
        for e in self.emus.values():
            e.close()


@pytest.fixture
def rig_factory() -> Iterator[Any]:
    rigs: list[Rig] = []

    def make(*faults: str, **params: Any) -> Rig:
        rig = Rig(faults, **params)
        rigs.append(rig)
        return rig
    yield make
    for r in rigs:
        r.close()
