"""The register map: validation naming the key, merged requests within the protocol's limits, and the
encoding of every type and order, checked against pymodbus's own conversion."""
from __future__ import annotations

import math
from typing import Any

import pytest
from pymodbus.client.mixin import ModbusClientMixin

from hilsplc import StationError
from hilsplc_modbus import regmap

DT = ModbusClientMixin.DATATYPE


def plan(**params: Any) -> regmap.Plan:
    return regmap.plan({"inputs": {}, "outputs": {}, "status": None, **params}, "devices.d")


def refused(match: str, key: str, **params: Any) -> None:
    with pytest.raises(StationError, match=match) as info:
        plan(**params)
    assert info.value.key == key, info.value.key


def test_bad_table_type_and_read_only_output_are_refused_naming_the_key():
    refused("table 'register' is not one of", "devices.d.inputs.F.table",
            inputs={"F": {"table": "register", "address": 0}})
    refused("type 'int64' is not one of", "devices.d.inputs.F.type",
            inputs={"F": {"table": "input", "address": 0, "type": "int64"}})
    refused("type bool does not fit the input table", "devices.d.inputs.F.type",
            inputs={"F": {"table": "input", "address": 0, "type": "bool"}})
    refused("type int16 does not fit the coil table", "devices.d.outputs.c.type",
            outputs={"c": {"table": "coil", "address": 0, "type": "int16"}})
    refused("output 'w' is on the read-only input table", "devices.d.outputs.w.table",
            outputs={"w": {"table": "input", "address": 0}})
    refused("output 'w' is on the read-only discrete table", "devices.d.outputs.w.table",
            outputs={"w": {"table": "discrete", "address": 0}})
    refused("unknown key", "devices.d.inputs.F", inputs={"F": {"table": "input", "address": 0, "adress": 1}})
    refused("address must be an integer 0..65535", "devices.d.inputs.F.address",
            inputs={"F": {"table": "input", "address": 70000}})
    refused("runs past 65535", "devices.d.inputs.F.address",
            inputs={"F": {"table": "input", "address": 65535, "type": "int32"}})
    refused("unit 'lbf' is not a unit hilsplc knows", "devices.d.inputs.F.unit",
            inputs={"F": {"table": "input", "address": 0, "unit": "lbf"}})
    refused("min applies to outputs only", "devices.d.inputs.F.min",
            inputs={"F": {"table": "input", "address": 0, "min": 1}})
    refused("neither inputs nor outputs", "devices.d.inputs")


def test_overlapping_registers_are_refused_naming_both():
    refused(r"inputs.b \(holding registers 1..2\) overlaps inputs.a \(holding registers 0..1\)",
            "devices.d.inputs.b.address",
            inputs={"a": {"table": "holding", "address": 0, "type": "int32"},
                    "b": {"table": "holding", "address": 1, "type": "int32"}})
    refused("outputs.w .* overlaps inputs.a", "devices.d.outputs.w.address",
            inputs={"a": {"table": "holding", "address": 5}}, outputs={"w": {"table": "holding", "address": 5}})
    refused("status .* overlaps inputs.a", "devices.d.status",
            inputs={"a": {"table": "input", "address": 10}},
            status={"table": "input", "address": 10, "fault_mask": 1})
    plan(inputs={"a": {"table": "input", "address": 0}, "b": {"table": "holding", "address": 0}})  # other tables


def test_min_max_and_safe_are_checked_in_the_port_unit():
    refused("safe 3 is outside min..max", "devices.d.outputs.w.safe",
            outputs={"w": {"table": "holding", "address": 0, "type": "int16", "min": -2, "max": 2, "safe": 3}})
    refused("within what a uint16 holds", "devices.d.outputs.w.min",
            outputs={"w": {"table": "holding", "address": 0, "type": "uint16", "min": -1}})
    p = plan(outputs={"w": {"table": "holding", "address": 0, "type": "int32", "scale": 0.001, "unit": "rad/s",
                            "min": "-120 deg/s", "max": 2, "safe": "0 rad/s"}})
    w = p.outputs[0]
    assert w.lo == pytest.approx(-120 * math.pi / 180) and w.hi == 2.0 and w.safe == 0.0
    refused("a status word needs a fault_mask or a stale_mask", "devices.d.status",
            inputs={"a": {"table": "input", "address": 0}}, status={"table": "input", "address": 1})


def test_contiguous_entries_merge_into_one_request_within_the_limits():
    p = plan(inputs={"a": {"table": "input", "address": 0, "type": "int16"},
                     "b": {"table": "input", "address": 1, "type": "float32"},
                     "c": {"table": "input", "address": 3, "type": "float64"},
                     "d": {"table": "input", "address": 10},
                     "e": {"table": "holding", "address": 7}},
             status={"table": "input", "address": 11, "fault_mask": 1})
    assert [(b.table, b.start, b.count) for b in p.reads] == [("input", 0, 7), ("input", 10, 2), ("holding", 7, 1)]
    many = {f"r{k}": {"table": "holding", "address": k} for k in range(300)}
    assert [(b.start, b.count) for b in plan(inputs=many).reads] == [(0, 125), (125, 125), (250, 50)]
    coils = {f"c{k}": {"table": "discrete", "address": k} for k in range(2100)}
    assert [(b.start, b.count) for b in plan(inputs=coils).reads] == [(0, 2000), (2000, 100)]
    outs = {f"w{k}": {"table": "holding", "address": k} for k in range(130)}
    assert [(b.start, b.count) for b in plan(outputs=outs).writes] == [(0, 123), (123, 7)]


@pytest.mark.parametrize("type_, value", [("int16", -12345), ("uint16", 54321), ("int32", -123456789),
                                          ("uint32", 3_000_000_000), ("float32", -1.5e-3), ("float64", 1.0 / 3)])
@pytest.mark.parametrize("word_order", ["big", "little"])
def test_encoding_round_trips_and_matches_pymodbus(type_, value, word_order):
    f = plan(inputs={"x": {"table": "holding", "address": 0, "type": type_, "word_order": word_order}}).inputs[0]
    regs = regmap.encode(f, value)
    assert regmap.decode(f, regs, 0) == pytest.approx(value, rel=1e-6)
    theirs = ModbusClientMixin.convert_to_registers(value, getattr(DT, type_.upper()), word_order=word_order)
    assert regs == theirs
    swapped = plan(inputs={"x": {"table": "holding", "address": 0, "type": type_, "word_order": word_order,
                                 "byte_order": "little"}}).inputs[0]
    assert regmap.encode(swapped, value) == [int.from_bytes(r.to_bytes(2, "big"), "little") for r in regs]
    assert regmap.decode(swapped, regmap.encode(swapped, value), 0) == pytest.approx(value, rel=1e-6)


def test_scale_offset_rounding_and_the_raw_range():
    f = plan(outputs={"w": {"table": "holding", "address": 0, "type": "int16", "scale": 0.01, "offset": 1.0,
                            "unit": "N"}}).outputs[0]
    assert regmap.encode(f, 2.004) == [100] and regmap.decode(f, [100], 0) == pytest.approx(2.0)
    assert regmap.encode(f, -1e9) == [0x8000]              # clipped into int16
    b = plan(outputs={"c": {"table": "coil", "address": 3}}).outputs[0]
    assert regmap.encode(b, 1.0) == [1] and regmap.encode(b, 0.2) == [0]


class FakeWire:
    """Answers every read with ``regs`` (FC 3/4), every write with its echo; records the requests."""

    timeout = 0.1

    def __init__(self, regs: list[int]):
        self.regs, self.requests = regs, []

    def transact(self, unit: int, pdu: bytes) -> bytes:
        self.requests.append(pdu)
        if pdu[0] in (3, 4):
            return bytes((pdu[0], 2 * len(self.regs))) + b"".join(r.to_bytes(2, "big") for r in self.regs)
        return pdu[:5]


def _device(**params: Any):  # type: ignore[no-untyped-def]
    from hilsplc.testing import standalone
    from hilsplc_modbus import ModbusDevice
    dev, image, slots = standalone(ModbusDevice, name="d", bus="mb", unit_id=1, **params)
    return dev, image, slots


def test_a_non_finite_float_publishes_no_sample_and_is_a_warning():
    dev, image, slots = _device(inputs={"x": {"table": "holding", "address": 0, "type": "float32"}})
    dev.poll(FakeWire([0x7FC0, 0]))                          # float32 NaN
    assert dev._sample is None and dev.events[0] == ("non_finite_input", "unit 1: x at holding registers 0..1 is nan")
    dev.poll(FakeWire([0x3FC0, 0]))                          # 1.5
    assert dev.read(0.0) == 0 and image[slots["x"]] == 1.5
    assert dev.warning_counts["non_finite_input"] == 1


def test_only_a_changed_command_is_written_unless_resend_says_so():
    out = {"w": {"table": "holding", "address": 0, "type": "int16"}}
    for resend, expected in ((None, 2), (0.0, 3)):
        dev, image, slots = _device(outputs=out, resend=resend)
        wire = FakeWire([])
        for value in (1.0, 1.0, 2.0):
            image[slots["w"]] = value
            dev.write(0.0)
            dev.flush_writes(wire)
        assert len(wire.requests) == expected, (resend, wire.requests)
