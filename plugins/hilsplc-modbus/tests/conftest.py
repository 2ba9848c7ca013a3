"""Fixtures: the emulator (RTU on a pty, or TCP), a modbus.client on it, and builders of the example's devices."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from hilsplc.testing import standalone
from hilsplc_modbus import ModbusClient, ModbusDevice
from hilsplc_modbus.emulator import ModbusEmulator

LOADCELL: dict[str, Any] = {
    "unit_id": 1,
    "inputs": {"F_hat": {"table": "input", "address": 0, "type": "int16", "scale": 0.01, "unit": "N"},
               "T_hat": {"table": "holding", "address": 2, "type": "float32", "word_order": "big", "unit": "N"}},
    "status": {"table": "input", "address": 10, "type": "uint16", "fault_mask": 1, "stale_mask": 2},
    "max_age": 0.5,
}
DRIVE: dict[str, Any] = {
    "unit_id": 2,
    "outputs": {"omega_cmd": {"table": "holding", "address": 100, "type": "int32", "word_order": "big",
                              "scale": 0.001, "unit": "rad/s", "min": -2, "max": 2, "safe": 0}},
    "inputs": {"omega": {"table": "input", "address": 200, "type": "int32", "scale": 0.001, "unit": "rad/s"}},
    "max_age": 0.5,
}


@pytest.fixture(params=["rtu", "tcp"])
def transport(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def emu(transport: str) -> Iterator[ModbusEmulator]:
    with ModbusEmulator(tcp=transport == "tcp", force=4.33, physics=False) as e:
        yield e


def client(emu: ModbusEmulator, **params: Any) -> ModbusClient:
    """A modbus.client on the emulator (generous timeout: a loaded machine)."""
    params.setdefault("timeout", 0.2)
    if emu.tcp:
        dev, _, _ = standalone(ModbusClient, name="mb", transport="tcp", tcp_port=emu.tcp_port, **params)
    else:
        dev, _, _ = standalone(ModbusClient, name="mb", port=emu.port, baudrate=115200, **params)
    return dev


@pytest.fixture
def mb(emu: ModbusEmulator) -> Iterator[ModbusClient]:
    dev = client(emu)
    yield dev
    dev.close()


@pytest.fixture
def make(mb: ModbusClient) -> Iterator[Callable[..., tuple[ModbusDevice, list[float], dict[str, int]]]]:
    """Build, link and bind a modbus.device on ``mb``; closed (before the link) at the end of the test."""
    made: list[ModbusDevice] = []

    def build(name: str = "dev", **params: Any) -> tuple[ModbusDevice, list[float], dict[str, int]]:
        dev, image, slots = standalone(ModbusDevice, name=name, lookup=lambda n: mb, bus="mb", **params)
        dev.link()
        made.append(dev)
        return dev, image, slots

    yield build
    for d in reversed(made):
        d.close()
