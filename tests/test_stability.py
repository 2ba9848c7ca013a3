"""The loop's stability analysis (hilsplc.analysis, `hilsplc stability`) and runs that bear it out."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from hilsplc.analysis.estimate import estimate_from_record
from hilsplc.analysis.lags import lag_poles
from hilsplc.analysis.linear import FORMS, critical, poles, spectral_radius, stable_range
from hilsplc.analysis.loop import station_loop
from hilsplc.analysis.operating_point import model_operating_point
from hilsplc.analysis.runs import load_run
from hilsplc.analysis.stability import report
from hilsplc.cli import main
from hilsplc.errors import StabilityError
from hilsplc.station.spec import load_station

HILS = ROOT / "stations/sim-exp1-hils.yaml"
NO_LAGS = ["devices.testbed.tau_servo=0", "devices.testbed.force_lag=0"]
G = 20.787  # sim-exp1-hils at 0.1 s


# --- the formulas -------------------------------------------------------------------------------


def test_poles_by_hand():
    zp = sorted(poles("paper", G, 0.994).real)
    # z^2 - (1 - d - g) z - d: sum of the roots 1 - d - g, product -d
    assert sum(zp) == pytest.approx(1 - 0.994 - G) and zp[0] * zp[1] == pytest.approx(-0.994)
    assert zp[0] == pytest.approx(-20.83, abs=0.01) and zp[1] == pytest.approx(0.0477, abs=1e-3)
    assert poles("effective_mass", G, 0.994)[0] == pytest.approx(1 - 0.006 * G)
    assert poles("viscous", G, beta=-19.0)[0] == pytest.approx(1 - G + 19.0)
    # the damper adds to the loop gain in every form: G = g + beta
    assert poles("effective_mass", 2.0, 0.5, beta=1.0)[0] == pytest.approx(1 - 0.5 * 3.0)
    # adaptive: the effective-mass form at the d it holds; converged and deadbeat: pole 0
    assert abs(poles("adaptive", G, target=0.0, d_min=0.0)[0]) < 1e-12
    assert poles("adaptive", G, target=0.3, d_min=0.0)[0] == pytest.approx(0.3)
    # an estimate at 60 % of c_s: z = 1 - c_s / c_est
    assert poles("adaptive", G, g_est=0.6 * G, d_min=0.0)[0] == pytest.approx(1 - 1 / 0.6)


def test_stable_ranges_and_critical_values_by_hand():
    r = stable_range("effective_mass", G)
    assert r.lo == pytest.approx(1 - 2 / G) and r.hi == 1.0  # d > 0.9038
    assert critical("effective_mass", G).value == pytest.approx(1 - 1 / G)  # 0.9519
    assert stable_range("paper", G).empty  # needs g < 2 (1 - d)
    r = stable_range("paper", 0.2)
    assert (r.lo, r.hi) == (0.0, pytest.approx(0.9))
    c = critical("paper", G)
    assert c.value == pytest.approx(-(1 - math.sqrt(G)) ** 2) and c.pole == pytest.approx(1 - math.sqrt(G))
    assert not c.in_domain and c.best == 0.0 and c.best_radius == pytest.approx(G - 1)
    assert critical("paper", 1.0).value == 0.0 and critical("paper", 1.0).in_domain  # deadbeat Newton
    r = stable_range("viscous", G)
    assert (r.lo, r.hi) == (pytest.approx(-G), pytest.approx(2 - G))  # b in (-c_s, 2 m/dt - c_s)
    assert critical("viscous", G).value == pytest.approx(1 - G)  # b = m/dt - c_s


@settings(max_examples=300, deadline=None)
@given(form=st.sampled_from(["paper", "effective_mass", "viscous"]), g=st.floats(0.01, 60),
       d=st.floats(0, 1), beta=st.floats(-5, 5))
def test_stable_range_is_where_the_radius_is_below_one(form, g, d, beta):
    rng = stable_range(form, g, d, beta)
    x = beta if form == "viscous" else d
    rho = spectral_radius(form, g, d, beta)
    if rng.empty:
        assert rho >= 1 - 1e-9
        return
    if form == "viscous":
        dist = min(abs(x - rng.lo), abs(x - rng.hi))
    else:
        dist = min(abs(x - rng.lo) if not rng.lo_closed else math.inf, abs(x - rng.hi))
    if dist < 1e-6:
        return  # on the boundary
    assert (x in rng) == (rho < 1), (rng, x, rho)


@settings(max_examples=200, deadline=None)
@given(g=st.floats(0.01, 3.99), beta=st.floats(-1, 1))
def test_paper_critical_is_a_double_pole(g, beta):
    c = critical("paper", g, beta=beta)
    if g + beta < 0:
        return
    z = poles("paper", g, c.value, beta)
    assert z[0] == pytest.approx(z[1], abs=1e-5) and z[0].real == pytest.approx(c.pole, abs=1e-5)


@settings(max_examples=100, deadline=None)
@given(g=st.floats(0.01, 50), beta=st.floats(-1, 1))
def test_paper_radius_grows_with_d(g, beta):
    if g + beta <= 0:
        return  # no restoring stiffness: unstable for every d
    rs = [spectral_radius("paper", g, d, beta) for d in np.linspace(0, 1, 21)]
    assert all(b >= a - 1e-9 for a, b in zip(rs, rs[1:]))


@pytest.mark.parametrize("form,d,beta", [("paper", 0.994, 0.0), ("paper", 0.3, 0.1), ("effective_mass", 0.95, 0.0),
                                         ("effective_mass", 0.5, -0.5), ("viscous", 0.0, -19.5)])
def test_lag_model_without_lags_is_the_simple_model(form, d, beta):
    simple = sorted(poles(form, G, d, beta), key=lambda z: (z.real, z.imag))
    lag = lag_poles(form, G, d, beta, 0.1, 0.0, 0.0)
    lag = sorted(lag[np.abs(lag) > 1e-9], key=lambda z: (z.real, z.imag))
    assert np.allclose(simple, lag, atol=1e-9)


def test_sub_stepped_lags_approach_the_continuous_ones():
    a = lag_poles("effective_mass", G, 0.97, 0.0, 0.1, 0.05, 0.05, substep=1e-4)
    b = lag_poles("effective_mass", G, 0.97, 0.0, 0.1, 0.05, 0.05, substep=None)
    key = lambda z: (round(z.real, 3), z.imag)  # noqa: E731  a one-line local shorthand
    assert np.allclose(sorted(a, key=key), sorted(b, key=key), atol=2e-3)
    # equal time constants: the limit form of the exact solution
    c = lag_poles("effective_mass", G, 0.97, 0.0, 0.1, 0.05, 0.05 * (1 + 1e-12), substep=None)
    assert np.allclose(sorted(b, key=key), sorted(c, key=key), atol=1e-9)


# --- the station ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rep():
    from hilsplc.station.registry import load_registry
    return report(load_station(HILS, load_registry()))


def test_station_numbers_match_the_docs(rep):
    op = rep["operating_point"]
    assert op["slip"] == pytest.approx(0.1086, abs=1e-4)
    assert op["v"] == pytest.approx(1.5558e-2, rel=1e-4)
    assert op["slope"] == pytest.approx(36.28, abs=0.01)
    assert rep["c_s"] == pytest.approx(2079, abs=1)
    assert [r["dt"] for r in rep["periods"]] == [0.1, 0.05, 0.01, 0.001]
    for r in rep["periods"]:
        assert r["g"] == pytest.approx(rep["c_s"] * r["dt"] / 10.0)
    row = rep["periods"][0]["forms"]
    assert not row["paper"]["stable"] and row["paper"]["spectral_radius"] == pytest.approx(20.83, abs=0.01)
    em = row["effective_mass"]
    assert em["stable"] and em["poles"][0][0] == pytest.approx(0.8753, abs=1e-4)
    assert em["stable_range"]["interval"] == [pytest.approx(0.9038, abs=1e-4), 1.0]
    assert em["critical"]["value"] == pytest.approx(0.9519, abs=1e-4)
    vi = row["viscous"]
    assert vi["stable_range"]["interval"] == [pytest.approx(-2079, abs=1), pytest.approx(-1879, abs=1)]
    assert vi["critical"]["value"] == pytest.approx(-1979, abs=1)
    assert row["adaptive"]["setting"]["d"] == pytest.approx(0.9519, abs=1e-4)
    # with the testbed's lags (the extension)
    assert rep["lags"] == {"tau_servo": 0.05, "tau_force": 0.05, "substep": 0.005}
    assert em["lags"]["stable_range"]["interval"][0] == pytest.approx(0.767, abs=0.002)
    # faster scans: g falls with dt; the simple model calls pure Newton (viscous, b = 0) stable at 1 ms,
    # the lags do not
    fast = rep["periods"][3]["forms"]["viscous"]
    assert fast["stable"] and not fast["lags"]["stable"]


def test_cli_text_and_exit_status(capsys):
    assert main(["stability", str(HILS)]) == 0
    out = capsys.readouterr().out
    for text in ("c_s = (dDP/ds) / (r omega) = 2079 N s/m", "g = c_s dt / m = 20.79", "deadbeat at d = 0.9519",
                 "d in (0.9038, 1)", "b in (-2079, -1879) N s/m", "one scan of delay", "servo and force lags neglected",
                 "dt = 0.05 s (period / 2)", "dt = 0.01 s (period / 10)", "dt = 0.001 s (period / 100)",
                 "with the lags"):
        assert text in out, text
    assert main(["stability", str(HILS), "--no-lags"]) == 0
    assert "with the lags" not in capsys.readouterr().out


def test_cli_json(capsys):
    assert main(["stability", str(HILS), "--json", "--set", "blocks.dynamics.d=0.99"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["loop"]["d"] == 0.99 and data["c_s_source"] == "model"
    em = data["periods"][0]["forms"]["effective_mass"]
    assert em["setting"] == {"d": 0.99} and em["poles"][0][0] == pytest.approx(1 - 0.01 * 20.787, abs=1e-3)
    assert set(data["periods"][0]["forms"]) == set(FORMS)


def test_hardware_station_without_run_is_exit_2(tmp_path):
    st = tmp_path / "rig.yaml"
    st.write_text("station: {name: rig}\nscan: {period: 0.1}\nblocks:\n"
                  "  command: {type: hils.wheel_command, omega: 10}\n"
                  "  dynamics: {type: hils.dynamics, form: effective_mass, loads: []}\n")
    r = subprocess.run([sys.executable, "-m", "hilsplc", "stability", str(st)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "no sim.testbed" in r.stderr and "--run DIR" in r.stderr and "Traceback" not in r.stderr


def test_no_operating_point_is_a_clear_error(capsys):
    # a virtual load the wheel cannot pull at 60 N: it stalls
    assert main(["stability", str(HILS), "--set", "blocks.load.F_vir=46.1"]) == 2
    assert "no operating point" in capsys.readouterr().err


def test_estimate_from_a_record_is_robust():
    rng = np.random.default_rng(3)
    n = 400
    t = np.arange(n) * 0.1
    v = np.cumsum(rng.normal(0, 1e-3, n))
    F = np.empty(n)
    F[0] = 5.0
    F[1:] = 5.0 - 1500.0 * v[:-1] + rng.normal(0, 0.02, n - 1)
    F[100] += 30.0  # an obstacle: one force step the velocity did not cause
    w = np.where(t < 20, 0.17, 0.0)  # the wheel stops at 20 s
    est = estimate_from_record(t, F, v, omega_cmd=w)
    assert est.c_s == pytest.approx(1500, rel=0.02)
    assert est.n_downweighted >= 2 and est.excluded["wheel command changed"] == 2
    assert est.n_used == n - 2 - 2 - est.excluded.get("|dv| <= dv_min (no excitation)", 0)
    with pytest.raises(StabilityError, match="usable"):
        estimate_from_record(t, F, np.zeros(n))


@pytest.mark.slow
def test_cli_with_a_recorded_run(registry, run_station, capsys):
    st = load_station(HILS, registry)
    result, _, out = run_station(st, duration=20.0)
    assert result.exit_code == 0
    assert main(["stability", str(HILS), "--run", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    est = data["estimate"]
    assert data["c_s_source"] == "record" and est["n_used"] > 50
    # the record's transient spans the soil curve from stall to the operating point: a secant
    # stiffness below the local 2079 N s/m
    assert 1000 < data["c_s"] < 2200
    assert data["operating_point"]["c_s"] == pytest.approx(2079, abs=1)
    assert main(["stability", str(HILS), "--run", str(out), "--window", "0:3"]) == 0
    text = capsys.readouterr().out
    assert "scan pairs used" in text and "from the record" in text


# --- the predictions against virtual-clock runs of the same station -------------------------------


def predicted(registry, overrides, form):
    e = report(load_station(HILS, registry, overrides))["periods"][0]["forms"][form]
    return e["stable"], e["lags"]["stable"] if "lags" in e else e["stable"]


def behaviour(registry, run_station, overrides, duration=30.0):
    """'settles' or 'diverges', from the record of a virtual-clock run (and the expected v)."""
    st = load_station(HILS, registry, overrides)
    result, _, out = run_station(st, duration=duration)
    v_star = model_operating_point(station_loop(st)).v
    if result.exit_code == 3:
        assert "not finite" in result.reason
        return "diverges"
    run = load_run(out)
    t, v = run.t, run.signal("v")
    late = v[t > duration - 5]
    early = v[(t > 0.5) & (t < 3)]
    if np.ptp(late) < 0.05 * abs(v_star) and abs(np.mean(late) - v_star) < 0.02 * abs(v_star):
        return "settles"
    # growing oscillation: the late swing is large and not smaller than the early one
    assert np.ptp(late) > 0.5 * abs(v_star) and np.ptp(late) >= 0.5 * np.ptp(early)
    return "diverges"


@pytest.mark.parametrize("overrides,simple,lagged", [
    # effective mass at 0.1 s: stable for d > 0.904 (simple), d > 0.767 (with the lags)
    (["blocks.dynamics.d=0.99"], True, True),
    (["blocks.dynamics.d=0.70"], False, False),
    # Eq. 3 verbatim: unstable whatever the model
    (["blocks.dynamics.form=paper"], False, False),
    (["blocks.dynamics.form=paper", "blocks.dynamics.d=0.5"], False, False),
    # Eq. 3 at 20 Hz: the simple model calls every d unstable (g = 10.4 > 2); the lags make
    # 0.43 < d < 0.54 stable (locally: test_paper_form_at_20_hz_is_stable_only_locally)
    (["blocks.dynamics.form=paper", "scan.period=0.05", "blocks.dynamics.d=0.3"], False, False),
])
def test_runs_agree_with_both_models(registry, run_station, overrides, simple, lagged):
    form = "paper" if "blocks.dynamics.form=paper" in overrides else "effective_mass"
    assert predicted(registry, overrides, form) == (simple, lagged)
    assert behaviour(registry, run_station, overrides) == ("settles" if lagged else "diverges")


@pytest.mark.parametrize("d", ["0.44", "0.5", "0.54"])
def test_paper_form_at_20_hz_is_stable_only_locally(registry, run_station, d):
    # the lag model: stable in 0.43 < d < 0.54 at the operating point. From rest, the first scan
    # commands -F_D dt / m = -0.022 m/s, faster backwards than the rim turns forwards, and the run
    # is caught in a bounded limit cycle (period 3 scans, v within about +-0.09 m/s) instead of
    # settling: the continuous reverse-travel soil has no jump at v = -r omega to push it back
    # (the former model's 43.8 N step did; docs/experiments-physics.md)
    over = ["blocks.dynamics.form=paper", "scan.period=0.05", f"blocks.dynamics.d={d}", "devices.force.noise=0"]
    assert predicted(registry, over, "paper") == (False, True)
    result, _, out = run_station(load_station(HILS, registry, over), duration=30.0)
    assert result.exit_code == 0
    run = load_run(out)
    late = run.signal("v")[run.t > 25.0]
    assert 0.1 < np.ptp(late) < 0.3 and np.allclose(late[3:], late[:-3], atol=1e-6)  # a limit cycle


def test_effective_mass_d_085_the_lags_decide(registry, run_station):
    # the simple model says unstable (d < 0.904); the testbed's lags spread the force's answer over
    # two scans and the lag model says stable (d > 0.767): the run follows the lag model, and,
    # with the lags removed from the testbed, the simple one
    over = ["blocks.dynamics.d=0.85"]
    assert predicted(registry, over, "effective_mass") == (False, True)
    assert behaviour(registry, run_station, over) == "settles"
    assert predicted(registry, over + NO_LAGS, "effective_mass") == (False, False)
    assert behaviour(registry, run_station, over + NO_LAGS) == "diverges"
    assert behaviour(registry, run_station, ["blocks.dynamics.d=0.92"] + NO_LAGS) == "settles"


@pytest.mark.parametrize("b,lags,expected", [
    (1000.0, True, "settles"), (5000.0, True, "diverges"),  # both models agree
    (0.0, False, "settles"), (0.0, True, "diverges"),  # Newton at 5 ms: stable without lags only
    (3500.0, False, "diverges"),
])
def test_viscous_damper_on_each_side_of_its_bound(registry, run_station, b, lags, expected):
    # at 5 ms (g = 1.04): stable for -c_s < b < 2 m/dt - c_s at the operating point, which b moves
    # (DP = F_D + b v): with b = 1000 N s/m, s = 0.50 and c_s = 1103 N s/m
    over = ["scan.period=0.005", "blocks.dynamics.form=viscous", f"blocks.dynamics.b={b}"] + ([] if lags else NO_LAGS)
    simple, lagged = predicted(registry, over, "viscous")
    assert (lagged if lags else simple) == (expected == "settles")
    assert behaviour(registry, run_station, over, duration=10.0) == expected


@pytest.mark.parametrize("overrides,key", [
    (["blocks.dynamics.d=0.99"], "lags"),
    (["blocks.dynamics.d=0.99"] + NO_LAGS, None),
    (["blocks.dynamics.d=0.994"], "lags"),
])
def test_decay_per_scan_is_the_spectral_radius(registry, run_station, overrides, key):
    over = overrides + ["devices.force.noise=0"]
    st = load_station(HILS, registry, over)
    e = report(st)["periods"][0]["forms"]["effective_mass"]
    rho = e["lags"]["spectral_radius"] if key else e["spectral_radius"]
    result, _, out = run_station(st, duration=12.0)
    run = load_run(out)
    t, v = run.t, run.signal("v")
    dev = np.abs(v - v[-1])
    sel = (t >= 4) & (t < 6) & (dev > 1e-13)
    k = np.flatnonzero(sel)
    ratio = math.exp(np.polyfit(k, np.log(dev[sel]), 1)[0])
    assert ratio == pytest.approx(rho, abs=0.01)


def test_a_record_whose_force_never_varies_cannot_carry_an_estimate(tmp_path, capsys):
    n = 200
    t = np.arange(n) * 0.1
    v = 0.0156 * (1 - np.exp(-t / 2.0))  # the velocity changes, the force does not answer
    with pytest.raises(StabilityError, match="the force never varies"):
        estimate_from_record(t, np.full(n, 4.33), v)
    run = tmp_path / "flat"
    run.mkdir()
    (run / "scan.csv").write_text("t[s],F_hat[N],v[m/s]\n" + "".join(
        f"{float(a)!r},4.33,{float(b)!r}\n" for a, b in zip(t, v)))
    assert main(["stability", str(HILS), "--run", str(run), "--json"]) == 0
    cap = capsys.readouterr()
    data = json.loads(cap.out)
    assert data["c_s"] is None and data["periods"] == [] and data["estimate"] is None
    assert data["cannot_estimate"]["source"] == str(run) and "never varies" in data["cannot_estimate"]["reason"]
    assert "cannot estimate" in cap.err
    assert main(["stability", str(HILS), "--run", str(run)]) == 0
    text = capsys.readouterr().out
    assert "cannot estimate c_s: the force never varies" in text and "standard error" not in text
    assert "c_s used" not in text


@pytest.mark.parametrize("tau_servo, overshoots", [(0.5, True), (0.05, False)])
def test_lag_model_predicts_the_exp4_overshoot_falling_with_d(registry, tau_servo, overshoots):
    # the stability tool's lags are the testbed's: a slow servo gives the overshoot that falls as d rises
    from hilsplc.analysis.lags import lag_matrix, overshoot_from_rest
    from hilsplc.analysis.linear import loop_gain
    from hilsplc.analysis.loop import station_lags
    found = []
    for d in (0.990, 0.994, 0.998):
        st_ = load_station(ROOT / "stations/sim-exp4-hils-w5.yaml", registry,
                           [f"blocks.dynamics.d={d}", f"devices.testbed.tau_servo={tau_servo}"])
        loop = station_loop(st_)
        lags = station_lags(loop)
        assert lags is not None and lags.tau_servo == tau_servo
        g = loop_gain(model_operating_point(loop).c_s, loop.dt, loop.m)
        M = lag_matrix("effective_mass", g, d, 0.0, loop.dt, lags.tau_servo, lags.tau_force, lags.substep)
        found.append(overshoot_from_rest(M, 600))
    if overshoots:
        assert found[0] > 0.5 and found[0] > found[1] > found[2]
    else:
        assert max(found) < 0.02
