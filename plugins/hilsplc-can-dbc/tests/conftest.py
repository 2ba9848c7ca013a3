"""Fixtures: a can.bus on a virtual channel of its own, the DBC emulator on it, and dbc.device builders."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from hilsplc.testing import standalone
from hilsplc_can import CanBus
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.emulator import EXAMPLE_DBC, DbcEmulator

SENSOR = {"F_hat": "ForceSensor.Fx", "Fz": "ForceSensor.Fz", "T": "ForceSensor.Temperature"}
COMMAND = {"omega": "WheelCommand.omega_cmd"}


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    return f"dbc-{request.node.name}"


@pytest.fixture
def bus(channel: str) -> Iterator[CanBus]:
    dev, _, _ = standalone(CanBus, name="can0", interface="virtual", channel=channel)
    dev.configure()
    yield dev
    dev.close()


@pytest.fixture
def emu(channel: str) -> Iterator[DbcEmulator]:
    with DbcEmulator(EXAMPLE_DBC, channel=channel,
                     values={"ForceSensor.Fx": 4.33, "ForceSensor.Fz": 60.0, "ForceSensor.Temperature": 25.0}) as e:
        yield e


@pytest.fixture
def make(bus: CanBus) -> Iterator[Callable[..., tuple[DbcDevice, list[float], dict[str, int]]]]:
    """Build, link (to ``bus``) and bind a dbc.device; closed at the end of the test."""
    made: list[DbcDevice] = []

    def build(period: float = 0.01, **params: Any) -> tuple[DbcDevice, list[float], dict[str, int]]:
        params.setdefault("dbc", str(EXAMPLE_DBC))
        dev, image, slots = standalone(DbcDevice, period=period, name="dbc", lookup=lambda n: bus, **params)
        dev.link()
        made.append(dev)
        return dev, image, slots

    yield build
    for d in made:
        d.close()
