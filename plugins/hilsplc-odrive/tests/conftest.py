"""Fixtures: a can.bus and an emulated ODrive on one python-can virtual channel."""
from __future__ import annotations

import can
import pytest

from hilsplc.testing import standalone
from hilsplc_can import CanBus
from hilsplc_odrive import ODriveAxis
from hilsplc_odrive.emulator import ODriveEmulator


@pytest.fixture
def channel(request):
    return f"odrive-{request.node.nodeid}"


@pytest.fixture
def bus(channel):
    dev, _, _ = standalone(CanBus, name="can0", interface="virtual", channel=channel)
    dev.configure()
    yield dev
    dev.close()


@pytest.fixture
def make_emu(channel):
    """``make_emu(**attributes)``: an emulator of node 1, its fault modes set before it starts."""
    made = []

    def make(**attrs):
        raw = can.Bus(interface="virtual", channel=channel)
        emulator = ODriveEmulator(raw, node_id=1)
        for k, v in attrs.items():
            setattr(emulator, k, v)
        made.append((emulator.start(), raw))
        return emulator

    yield make
    for emulator, raw in made:
        emulator.stop()
        raw.shutdown()


@pytest.fixture
def emu(make_emu):
    return make_emu()


@pytest.fixture
def make_axis(bus):
    made = []

    def make(period: float = 0.01, **params):
        params.setdefault("node_id", 1)
        params.setdefault("timeout", 1.0)
        axis, image, slots = standalone(ODriveAxis, period=period, name="wheel",
                                        lookup=lambda n: bus if n == "can0" else None, **params)
        axis.link()
        made.append(axis)
        return axis, image, slots

    yield make
    for axis in made:   # safe() is tested on its own; here the emulator may already be gone
        axis.close()
