"""hilsplc.analysis.divergence: divergence by what it is, tested on converged runs with a large first-scan
transient and on truly unstable ones (synthetic records, and real runs of the simulated testbed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hilsplc.analysis.divergence import GROWTH, divergence, envelope_growth, rim_speed
from hilsplc.analysis.metrics import transient_metrics
from hilsplc.analysis.runs import Run, load_run

ROOT = Path(__file__).resolve().parent.parent
DT = 0.1
OMEGA = np.deg2rad(10.0)  # rad/s: rim speed 0.1 m x OMEGA = 1.745e-2 m/s
TESTBED = {"devices": {"testbed": {"type": "sim.testbed", "r": 0.1}}}


def run_of(v: np.ndarray, summary: dict | None = None, omega: bool = True) -> Run:
    t = np.arange(len(v)) * DT
    cols = {"t": t, "v": np.asarray(v, dtype=float)}
    if omega:
        cols["omega"] = np.full(len(v), OMEGA)
    return Run(Path("synthetic"), t, cols, DT, "synthetic",
               summary={"resolved_station": TESTBED, "ended": "duration", **(summary or {})})


def transient(n: int = 600, v_ss: float = 6.7e-4, first: float = 3.9e-3) -> np.ndarray:
    """A converged run whose first scans overshoot a small steady velocity sixfold, then decay."""
    t = np.arange(n) * DT
    return v_ss + (first - v_ss) * np.exp(-t / 0.8) * np.cos(2.0 * t)


def test_a_large_first_scan_transient_is_not_divergence():
    d = divergence(run_of(transient()))
    assert d.diverged is False, d.why
    # the old definition (max |v| > 3 |v_ss|) flagged it: the transient is 5.8 x the steady velocity
    assert np.max(np.abs(transient())) > 3 * 6.7e-4


def test_not_finite_guard_fault_bound_and_growing_envelope_each_diverge():
    v = transient()
    v[300] = np.nan
    assert divergence(run_of(v)).why.startswith("v is not finite at t = 30.0 s")
    fault = {"ended": "fault", "reason": "v oscillates: 6 reversals within 5 s",
             "fault": {"component": "blocks.guard"},
             "resolved_station": {**TESTBED, "blocks": {"guard": {"type": "hils.divergence_guard"}}}}
    d = divergence(run_of(transient(), fault))
    assert d.diverged is True and "blocks.guard fault" in d.why
    other = {**fault, "fault": {"component": "devices.force"}, "reason": "force: silent for 3 scans"}
    assert divergence(run_of(transient(), other)).diverged is False  # a sensor's fault is not divergence
    cycle = 0.017 + 0.12 * np.sign(np.sin(np.arange(600) * 2.5))  # a saturated limit cycle, as at d = 0.6
    d = divergence(run_of(cycle))
    assert d.diverged is True and "beyond 3 x the rim speed" in d.why
    t = np.arange(600) * DT
    growing = 0.015 + 1e-4 * np.exp(t / 12.0) * np.sin(3.0 * t)  # grows e-fold in 12 s, still below the bound
    assert np.max(np.abs(growing)) < 3 * 0.1 * OMEGA
    d = divergence(run_of(growing))
    assert d.diverged is True and "envelope" in d.why
    assert envelope_growth(t, growing)[1] > GROWTH * envelope_growth(t, growing)[0]


def test_noise_at_rest_is_not_an_envelope_and_a_short_run_cannot_say():
    rng = np.random.default_rng(1)
    noise = np.concatenate([np.zeros(500), rng.normal(0, 2e-6, 100)])  # grows from nothing, but is noise
    assert divergence(run_of(noise)).diverged is False
    assert divergence(run_of(np.full(12, 0.01), omega=False)).diverged is None
    assert divergence(run_of(np.full(12, 0.01))).diverged is False  # within the rim bound
    assert rim_speed(run_of(np.zeros(3))) == pytest.approx(0.1 * OMEGA)


@pytest.mark.slow
def test_real_runs_converged_and_unstable(tmp_path):
    """Exp. 2's 19.6 N HILS run at d = 0.990 (flagged diverged before) converges; d = 0.6 and the paper's
    form of Eq. 3 (both unstable, `hilsplc stability`) diverge."""
    from hilsplc.analysis.batch import run_station
    cases = {"converged": ("sim-exp2-hils-19.6.yaml", "blocks.dynamics.d=0.990"),
             "d=0.6": ("sim-exp1-hils.yaml", "blocks.dynamics.d=0.6"),
             "paper": ("sim-exp1-hils.yaml", "blocks.dynamics.form=paper")}
    verdicts = {}
    for name, (station, override) in cases.items():
        out = tmp_path / name.replace("=", "")
        row = run_station(str(ROOT / "stations" / station), (override, "scan.duration=30"), None, str(out))
        assert row["ended"] == "duration", row
        run = load_run(out)
        m = transient_metrics(run)
        verdicts[name] = m["diverged"]
        if name == "converged":
            assert m["overshoot"] > 3.0  # a first-scan transient of more than 3 x the steady velocity
    assert verdicts == {"converged": False, "d=0.6": True, "paper": True}
