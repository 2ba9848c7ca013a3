"""The paper's equations, checked against values computed by hand."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilsplc.blocks.dynamics import Dynamics
from hilsplc.blocks.sources import ConstantLoad, WheelCommand
from hilsplc.testing import standalone


def make(cls, period=0.1, **params):
    return standalone(cls, period, **params)


def test_paper_form_by_hand():
    # Table 1: F_D = 4.33 N, m = 10 kg, dt = 0.1 s, d = 0.994
    blk, img, ix = make(Dynamics, m=10, F_D=4.33, d=0.994, form="paper")
    forces = [10.0, 6.0, 2.0]
    # by hand: scan 1: F_t = 10 - 4.33 = 5.67, a = 0.567, v1 = 0 + 0.0567 - 0.994*(0-0) = 0.0567
    #          scan 2: F_t = 1.67, a = 0.167, v2 = 0.0567 + 0.0167 - 0.994*(0.0567 - 0) = 0.0170402
    #          scan 3: F_t = -2.33, a = -0.233, v3 = 0.0170402 - 0.0233 - 0.994*(0.0170402 - 0.0567)
    expected_v = [0.0567, 0.0170402, 0.0170402 - 0.0233 - 0.994 * (0.0170402 - 0.0567)]
    expected_ft = [5.67, 1.67, -2.33]
    for k, f in enumerate(forces):
        img[ix["F_hat"]] = f
        blk.update(0.1 * k)
        assert img[ix["F_t"]] == pytest.approx(expected_ft[k], abs=1e-12)
        assert img[ix["a"]] == pytest.approx(expected_ft[k] / 10, abs=1e-12)
        assert img[ix["v"]] == pytest.approx(expected_v[k], abs=1e-9)


def test_effective_mass_form_by_hand():
    blk, img, ix = make(Dynamics, m=10, F_D=4.33, d=0.994, form="effective_mass")
    img[ix["F_hat"]] = 10.0
    blk.update(0.0)
    assert img[ix["v"]] == pytest.approx((1 - 0.994) * 0.567 * 0.1, abs=1e-15)  # 3.402e-4
    blk.update(0.1)
    assert img[ix["v"]] == pytest.approx(2 * 3.402e-4, abs=1e-15)


def test_virtual_load_enters_eq6():
    blk, img, ix = make(Dynamics, m=5, F_D=1.0, d=0.5, form="effective_mass")
    img[ix["F_hat"]] = 20.0
    img[ix["F_vir"]] = 9.8
    blk.update(0.0)
    assert img[ix["F_t"]] == pytest.approx(20.0 - 1.0 - 9.8)
    assert img[ix["a"]] == pytest.approx(9.2 / 5)
    assert img[ix["v"]] == pytest.approx(0.5 * 9.2 / 5 * 0.1)


def test_without_f_vir_port():
    blk, img, ix = make(Dynamics, form="paper", loads=[])
    assert "F_vir" not in ix


def test_several_loads_and_forces():
    blk, img, ix = make(Dynamics, m=2, F_D=1.0, d=0.0, form="paper", loads=["F_vir", "F_obs"], forces=["F_dist"])
    img[ix["F_hat"]], img[ix["F_vir"]], img[ix["F_obs"]], img[ix["F_dist"]] = 10.0, 2.0, 3.0, 0.5
    blk.update(0.0)
    assert img[ix["F_t"]] == pytest.approx(10 - 1 - 2 - 3 + 0.5)


def test_loads_must_be_distinct():
    with pytest.raises(Exception, match="must not repeat"):
        make(Dynamics, form="paper", loads=["F_vir", "F_vir"])
    with pytest.raises(ValueError, match="distinct"):
        make(Dynamics, form="paper", loads=["F_x"], forces=["F_x"])


def test_period_is_dt():
    blk, img, ix = make(Dynamics, period=0.001, m=1, F_D=0, d=0.0, form="paper")
    img[ix["F_hat"]] = 1.0
    blk.update(0.0)
    assert img[ix["v"]] == pytest.approx(0.001)


@settings(max_examples=60, deadline=None)
@given(form=st.sampled_from(["paper", "effective_mass"]), d=st.floats(0, 1), m=st.floats(0.1, 100),
       f_d=st.floats(-50, 50), period=st.floats(1e-3, 1.0))
def test_rest_stays_at_rest(form, d, m, f_d, period):
    blk, img, ix = make(Dynamics, period=period, m=m, F_D=f_d, d=d, form=form)
    img[ix["F_hat"]] = f_d  # zero net force
    for k in range(50):
        blk.update(k * period)
        assert img[ix["v"]] == 0.0


def test_wheel_command_units_and_times():
    blk, img, ix = make(WheelCommand, omega="10 deg/s", start=1.0, stop=3.0)
    for t, expected in [(0.0, 0.0), (0.9, 0.0), (1.0, math.radians(10)), (2.9, math.radians(10)), (3.0, 0.0)]:
        blk.update(t)
        assert img[ix["omega_cmd"]] == pytest.approx(expected)


def test_constant_load():
    blk, img, ix = make(ConstantLoad, F_vir="9.8 N", start=2)
    blk.update(1.9)
    assert img[ix["F_vir"]] == 0.0
    blk.update(2.0)
    assert img[ix["F_vir"]] == 9.8


def test_form_must_be_chosen():
    with pytest.raises(Exception, match="missing required parameter 'form'"):
        make(Dynamics)


class _NanLoad:
    """A plugin with one block, test.nan_load: F_vir = 0 N, then NaN from scan 5 on."""

    @staticmethod
    def block():
        from hilsplc import Block

        class NanLoad(Block):
            """F_vir, NaN from scan 5."""
            TYPE = "test.nan_load"
            WRITES = {"F_vir": "N"}

            def reset(self) -> None:
                self.n = 0

            def update(self, t: float) -> None:
                self.n += 1
                self.image[self.slot["F_vir"]] = math.nan if self.n >= 5 else 0.0
        return NanLoad


def test_a_nan_written_into_f_vir_before_dynamics_is_the_writer_s_fault_not_a_divergence():
    """The first non-finite value is attributed to the block that wrote it, naming the signal; dynamics
    says 'diverged' only when its inputs were finite."""
    from hilsplc import Session, hookimpl
    from hilsplc.station.registry import load_registry

    cls = _NanLoad.block()

    class Plugin:
        HILSPLC_CONTRACT = ">=1.0,<2"

        @hookimpl
        def hilsplc_block_types(self):
            return [cls]

    from conftest import ROOT
    text = (ROOT / "stations/sim-exp1-hils.yaml").read_text().replace("type: hils.constant_load\n    F_vir: 0 N",
                                                                       "type: test.nan_load\n    #")
    assert "test.nan_load" in text
    reg = load_registry({"test": Plugin()})
    result = Session.from_text(text, registry=reg, clock="virtual").run(None, duration=2.0, record=False)
    assert result.ended == "fault", result
    fault = result.fault
    assert fault is not None and fault.get("component") == "blocks.load", fault
    msg = str(fault.get("reason") or fault)
    assert msg.startswith("signal F_vir is nan, not finite on its way into blocks.dynamics"), msg
    assert "input F_vir is nan (not finite on the way in)" in msg and "diverged" not in msg
