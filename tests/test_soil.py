"""Tests of hilsplc.sim.terramechanics and hilsplc.sim.soil.

A Wong-Reece / Bekker wheel on Toyoura sand, and its slip curve.

Reference numbers: shared/notes/physics.md section 3 (r = b = 0.10 m, Toyoura sand).
Independent checks: closed-form resultants for n = 1 with no shear / fully saturated shear.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hilsplc.sim.soil import SlipCurve, default_slips, slip_curve
from hilsplc.sim.terramechanics import SoilParams, WheelGeometry, slip_ratio, steady_state, wheel_forces

GEOM = WheelGeometry(r=0.10, b=0.10)
SAND = SoilParams()
LOADS = np.arange(5.0, 155.0, 5.0)  # 5, 10, ..., 150 N


class Grid:
    """Steady (h, DP, T) over the default slips x LOADS, solved at once by steady_state."""

    def __init__(self) -> None:
        self.slips = default_slips()
        self.loads = tuple(float(w) for w in LOADS)
        self.h, self.dp, self.t = steady_state(GEOM, SAND, np.array(self.slips)[:, None], LOADS[None, :])


@pytest.fixture(scope="module")
def grid() -> Grid:
    return Grid()


# --- slip_ratio -----------------------------------------------------------------------------

@pytest.mark.parametrize("v, r_omega, expected", [
    (1.0, 1.0, 0.0),        # pure rolling
    (0.9, 1.0, 0.1),        # driving
    (0.0, 1.0, 1.0),        # spinning in place
    (1.0, 0.5, -0.5),       # braking: (0.5 - 1)/1
    (1.0, 0.0, -1.0),       # locked wheel, skidding
    (0.0, 0.0, 0.0),        # at rest
    (1e-12, -1e-12, 0.0),   # both below eps
    (-0.9, -1.0, 0.1),      # reversing: same slip as forwards
    (-1.0, -0.5, -0.5),     # reversing, braking
    (-0.5, 1.0, 1.0),       # spinning forwards while pushed backwards: clamped
    (-1.0, 0.5, -1.0),      # turning against a backward travel: clamped
    (2.0, -1.0, -1.0),      # turning backwards while moving forwards: clamped
])
def test_slip_ratio_cases(v: float, r_omega: float, expected: float) -> None:
    assert slip_ratio(v, r_omega) == pytest.approx(expected, abs=1e-12)


def test_slip_ratio_range_and_symmetry() -> None:
    rng = np.random.default_rng(0)
    for v, rw in rng.uniform(-2.0, 2.0, size=(500, 2)):
        s = slip_ratio(float(v), float(rw))
        assert -1.0 <= s <= 1.0
        assert slip_ratio(float(-v), float(-rw)) == s


def test_slip_ratio_matches_lambda_convention() -> None:
    # wheel_forces uses lambda = v/(r omega) = 1 - s (driving) and 1/(1 + s) (braking).
    assert 1.0 - slip_ratio(0.7, 1.0) == pytest.approx(0.7)
    assert 1.0 / (1.0 + slip_ratio(1.0, 0.7)) == pytest.approx(1.0 / 0.7)


# --- wheel_forces against closed forms ----------------------------------------------------
# n = 1, kappa = 0 (theta_r = 0), a0 = a1 = 0 (theta_m = 0): sigma = k (cos t - cos t_f) on
# [0, t_f], k = rho g b k'_phi (r/b). With A = Int sigma/k cos, B = Int sigma/k sin, C = Int sigma/k:
#   A = t_f/2 - sin(2 t_f)/4, B = (1 - cos t_f)^2 / 2, C = sin t_f - t_f cos t_f.

LINEAR = SoilParams(n=1.0, kappa=(0.0, 0.0, 0.0), a0=0.0, a1=0.0)


def _closed_form_terms(h: float) -> tuple[float, float, float, float]:
    r, b = GEOM.r, GEOM.b
    tf = math.acos(1.0 - h / r)
    k = LINEAR.rho * LINEAR.g * b * LINEAR.k_phi * (r / b)
    A = tf / 2 - math.sin(2 * tf) / 4
    B = (1 - math.cos(tf)) ** 2 / 2
    C = math.sin(tf) - tf * math.cos(tf)
    return k, A, B, C


@pytest.mark.parametrize("h", [0.005, 0.02, 0.05])
def test_wheel_forces_closed_form_without_shear(h: float) -> None:
    soil = replace(LINEAR, phi_deg=0.0)          # tau = 0: pure compaction resistance
    k, A, B, _ = _closed_form_terms(h)
    W, DP, T = wheel_forces(GEOM, soil, 0.3, h)
    r, b = GEOM.r, GEOM.b
    assert W == pytest.approx(r * b * k * A, rel=1e-9)
    assert DP == pytest.approx(-r * b * k * B, rel=1e-9)
    assert DP == pytest.approx(-b * k * h * h / (2 * r), rel=1e-9)   # Bekker's compaction form
    assert T == 0.0


@pytest.mark.parametrize("h", [0.005, 0.02, 0.05])
def test_wheel_forces_closed_form_saturated_shear(h: float) -> None:
    # K -> 0 saturates the shear: tau = +sigma tan(phi) spinning (s = 1, j > 0 everywhere),
    # tau = -sigma tan(phi) locked (s = -1, j < 0 everywhere).
    soil = replace(LINEAR, K=1e-12)
    k, A, B, C = _closed_form_terms(h)
    mu = math.tan(math.radians(soil.phi_deg))
    r, b = GEOM.r, GEOM.b
    W, DP, T = wheel_forces(GEOM, soil, 1.0, h)
    assert W == pytest.approx(r * b * k * (A + mu * B), rel=1e-9)
    assert DP == pytest.approx(r * b * k * (mu * A - B), rel=1e-9)
    assert T == pytest.approx(r * r * b * k * mu * C, rel=1e-9)
    W, DP, T = wheel_forces(GEOM, soil, -1.0, h)
    assert W == pytest.approx(r * b * k * (A - mu * B), rel=1e-9)
    assert DP == pytest.approx(-r * b * k * (mu * A + B), rel=1e-9)
    assert T == pytest.approx(-r * r * b * k * mu * C, rel=1e-9)


def test_wheel_forces_zero_sinkage_and_bad_arguments() -> None:
    assert wheel_forces(GEOM, SAND, 0.2, 0.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="slip"):
        wheel_forces(GEOM, SAND, 1.5, 0.01)
    with pytest.raises(ValueError, match="sinkage"):
        wheel_forces(GEOM, SAND, 0.1, -0.01)


def test_gauss_legendre_8_nodes_match_64() -> None:
    for s, h in [(0.0, 0.021), (0.1, 0.024), (0.5, 0.03), (1.0, 0.02), (-0.3, 0.03), (-1.0, 0.03)]:
        coarse = wheel_forces(GEOM, SAND, s, h, nodes=8)
        fine = wheel_forces(GEOM, SAND, s, h, nodes=64)
        for x, y in zip(coarse, fine):
            assert x == pytest.approx(y, rel=1e-4, abs=1e-3)
    h8, dp8, _ = steady_state(GEOM, SAND, 0.1, 60.0, nodes=8)
    h64, dp64, _ = steady_state(GEOM, SAND, 0.1, 60.0, nodes=64)
    assert h8 == pytest.approx(h64, rel=1e-4)
    assert dp8 == pytest.approx(dp64, rel=1e-4)


def _reference_forces(soil: SoilParams, s: float, h: float, m: int = 2000) -> tuple[float, float, float]:
    """Independent scalar transcription of physics.md section 3: composite Simpson with m
    panels per segment, lambda = v/(r omega) spelled out, |s| in kappa and theta_m."""
    r, b = GEOM.r, GEOM.b
    lam = 1.0 - s if s >= 0 else 1.0 / (1.0 + s)        # v/(r omega) from the slip definitions
    theta_f = math.acos(1 - h / r)
    k2, k1, k0 = soil.kappa
    kappa = k2 * s * s + k1 * abs(s) + k0
    theta_r = -math.acos(1 - kappa * h / r)
    theta_m = (soil.a0 + soil.a1 * abs(s)) * theta_f
    k_eq = (soil.c * soil.k_c + soil.rho * soil.g * b * soil.k_phi) * (r / b) ** soil.n
    tan_phi = math.tan(math.radians(soil.phi_deg))

    def sigma(t: float) -> float:
        if t >= theta_m:
            base = math.cos(t) - math.cos(theta_f)
        else:
            base = math.cos(theta_f - (t - theta_r) * (theta_f - theta_m) / (theta_m - theta_r)) - math.cos(theta_f)
        return k_eq * max(base, 0.0) ** soil.n

    def tau(t: float) -> float:
        j = r * ((theta_f - t) - lam * (math.sin(theta_f) - math.sin(t)))
        return (soil.c + sigma(t) * tan_phi) * (1 - math.exp(-abs(j) / soil.K)) * math.copysign(1.0, j)

    def simpson(f, a: float, c: float) -> float:
        dx = (c - a) / (2 * m)
        total = f(a) + f(c) + sum((4 if i % 2 else 2) * f(a + i * dx) for i in range(1, 2 * m))
        return total * dx / 3

    def integral(f) -> float:
        return simpson(f, theta_r, theta_m) + simpson(f, theta_m, theta_f)

    W = r * b * integral(lambda t: sigma(t) * math.cos(t) + tau(t) * math.sin(t))
    DP = r * b * integral(lambda t: tau(t) * math.cos(t) - sigma(t) * math.sin(t))
    T = r * r * b * integral(tau)
    return W, DP, T


@pytest.mark.parametrize("s, h", [(0.0, 0.021), (0.15, 0.025), (0.7, 0.03), (-0.05, 0.022),
                                  (-0.4, 0.03), (-0.85, 0.04)])
def test_wheel_forces_match_reference_transcription(s: float, h: float) -> None:
    # 8-node Gauss-Legendre vs 2000-panel Simpson: the tolerance is the 8-node quadrature error.
    for x, y in zip(wheel_forces(GEOM, SAND, s, h), _reference_forces(SAND, s, h)):
        assert x == pytest.approx(y, rel=2e-4, abs=2e-3)


# --- sinkage solve --------------------------------------------------------------------------

@pytest.mark.parametrize("s, W", [(0.0, 50.0), (0.3, 65.0), (-0.5, 100.0), (1.0, 5.0)])
def test_steady_sinkage_carries_the_load(s: float, W: float) -> None:
    h = steady_state(GEOM, SAND, s, W)[0]
    assert 0.0 < h < 0.9 * GEOM.r
    assert wheel_forces(GEOM, SAND, s, h)[0] == pytest.approx(W, rel=1e-8)


def test_steady_state_limits() -> None:
    with pytest.raises(ValueError, match="cannot carry"):
        steady_state(GEOM, SAND, 0.1, 1e6)
    for W in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="load"):
            steady_state(GEOM, SAND, 0.1, W)
    with pytest.raises(ValueError, match="slip"):
        steady_state(GEOM, SAND, 1.5, 60.0)
    h, dp, t = steady_state(GEOM, SAND, np.array([0.0, 0.1]), 60.0)   # arrays in, arrays out
    assert h.shape == dp.shape == t.shape == (2,)
    assert dp[1] == steady_state(GEOM, SAND, 0.1, 60.0)[1]


# --- physics.md reference table (r = b = 0.10 m) ---------------------------------------------
# The notes round h to 1 mm and DP to 0.1 N; the tolerances allow that rounding plus a margin.

NOTES = {  # W: (h at s=0 [mm], DP at s = 0, 0.1, 0.3, 0.5, 0.8 [N], s where DP = 4.33 N, dDP/ds [N])
    50.0: (21, (-0.8, 3.0, 7.6, 10.8, 16.6), 0.148, 26),
    65.0: (24, (-0.3, 4.6, 10.3, 14.2, 21.5), 0.094, 41),
    100.0: (29, (2.1, 9.3, 16.9, 22.1, 32.5), 0.027, 79),
}
NOTE_SLIPS = (0.0, 0.1, 0.3, 0.5, 0.8)
F_D = 4.33  # guide friction [N], paper Table 1


@pytest.mark.parametrize("W", sorted(NOTES))
def test_notes_sinkage_at_zero_slip(W: float) -> None:
    h_mm = NOTES[W][0]
    assert steady_state(GEOM, SAND, 0.0, W)[0] * 1e3 == pytest.approx(h_mm, abs=0.5)


@pytest.mark.parametrize("W", sorted(NOTES))
def test_notes_drawbar_pull(W: float) -> None:
    for s, dp in zip(NOTE_SLIPS, NOTES[W][1]):
        assert steady_state(GEOM, SAND, s, W)[1] == pytest.approx(dp, abs=0.15), f"W={W} N, s={s}"


@pytest.mark.parametrize("W", sorted(NOTES))
def test_notes_self_propelled_slip_and_slope(W: float) -> None:
    _, _, s_star, slope = NOTES[W]
    curve = slip_curve(GEOM, SAND, W)
    s = curve.slip_at(F_D)
    assert s == pytest.approx(s_star, abs=0.003)
    assert steady_state(GEOM, SAND, s, W)[1] == pytest.approx(F_D, abs=0.01)
    assert curve.slope(s) == pytest.approx(slope, rel=0.05)


def test_paper_velocity_at_60_N() -> None:
    s = slip_curve(GEOM, SAND, 60.0).slip_at(F_D)
    assert s == pytest.approx(0.11, abs=0.005)
    r_omega = GEOM.r * math.radians(10.0)
    v = r_omega * (1.0 - s)
    assert v == pytest.approx(1.56e-2, abs=0.01e-2)
    assert slip_ratio(v, r_omega) == pytest.approx(s)


def test_classic_exit_angle_cannot_move_at_10_percent_slip() -> None:
    # physics.md: "with kappa = 0 the same wheel cannot move at s = 0.1"
    classic = replace(SAND, kappa=(0.0, 0.0, 0.0))
    assert steady_state(GEOM, classic, 0.1, 60.0)[1] < 0.0
    assert steady_state(GEOM, SAND, 0.1, 60.0)[1] > 0.0


# --- monotonicity -----------------------------------------------------------------------------

def test_drawbar_pull_increases_with_slip_when_driving(grid: Grid) -> None:
    i0 = grid.slips.index(0.0)
    assert np.all(np.diff(grid.dp[i0:], axis=0) > 0.0)
    for W in (25.0, 60.0, 120.0):   # off the load nodes, solved directly
        dp = [steady_state(GEOM, SAND, s, W)[1] for s in np.linspace(0.0, 1.0, 21)]
        assert np.all(np.diff(dp) > 0.0), W


def test_drawbar_pull_negative_when_braking(grid: Grid) -> None:
    slips = np.array(grid.slips)
    i0 = grid.slips.index(0.0)
    # Braking always pulls less than free rolling ...
    assert np.all(grid.dp[:i0] < grid.dp[i0])
    # ... and is a resistance once the braking slip is not tiny, at every load.
    assert np.all(grid.dp[slips <= -0.1] < 0.0)
    # At loads where the free-rolling wheel already resists (DP(0) < 0), at every braking slip.
    light = [k for k, W in enumerate(grid.loads) if W <= 65.0]
    assert np.all(grid.dp[:i0][:, light] < 0.0)
    # With the exit angle, a heavy free-rolling wheel pulls (DP(0) > 0 at 100 N, see NOTES):
    # the sign of DP only flips at a small braking slip.
    assert steady_state(GEOM, SAND, -0.005, 100.0)[1] > 0.0 > steady_state(GEOM, SAND, -0.05, 100.0)[1]


def test_sinkage_increases_with_load(grid: Grid) -> None:
    assert np.all(np.diff(grid.h, axis=1) > 0.0)
    assert np.all(grid.h > 0.0)


# --- the slip curve the scan reads ------------------------------------------------------------

def test_default_slips() -> None:
    slips = default_slips()
    assert slips[0] == -1.0 and slips[-1] == 1.0 and 0.0 in slips
    assert all(b > a for a, b in zip(slips, slips[1:]))
    assert 100 <= len(slips) <= 160
    assert max(b - a for a, b in zip(slips, slips[1:]) if abs(a) < 0.2 and abs(b) <= 0.2) <= 0.01 + 1e-12
    curve = slip_curve(GEOM, SAND, 60.0)
    assert curve.slips == slips and curve.load == 60.0
    assert curve.dp.shape == curve.h.shape == curve.t.shape == (len(slips),)
    assert slip_curve(GEOM, SAND, 60.0) is curve   # built once per geometry, soil and load


@pytest.mark.parametrize("s", [-0.66, -0.0125, 0.0025, 0.0725, 0.1234, 0.55, 0.91])
def test_slip_curve_matches_direct_solve(s: float) -> None:
    W = 62.5
    curve = slip_curve(GEOM, SAND, W)
    h, dp, t = steady_state(GEOM, SAND, s, W)
    # Only the slip interpolation remains: measured <= 0.03 N over [-1, 1] at 60 N.
    assert curve.drawbar_pull(s) == pytest.approx(dp, abs=0.03)
    assert curve.sinkage(s) == pytest.approx(h, rel=0.002)
    assert curve.torque(s) == pytest.approx(t, abs=0.005)


def test_curve_nodes_are_exact_and_lookups_clamp() -> None:
    curve = slip_curve(GEOM, SAND, 60.0)
    i = curve.slips.index(0.1)
    h, dp, t = steady_state(GEOM, SAND, 0.1, 60.0)
    assert curve.drawbar_pull(0.1) == curve.dp[i] == pytest.approx(dp, abs=1e-12)
    assert curve.sinkage(0.1) == pytest.approx(h, abs=1e-15) and curve.torque(0.1) == pytest.approx(t, abs=1e-12)
    assert curve.drawbar_pull(2.0) == curve.dp[-1] and curve.drawbar_pull(-2.0) == curve.dp[0]
    assert curve.sinkage(-3.0) == curve.h[0]
    assert math.isnan(curve.drawbar_pull(math.nan)) and math.isnan(curve.slope(math.nan))


def test_slope_is_the_cell_difference() -> None:
    s, W = 0.1234, 60.0
    curve = slip_curve(GEOM, SAND, W)
    i = max(j for j, x in enumerate(curve.slips) if x <= s)
    s0, s1 = curve.slips[i], curve.slips[i + 1]
    expected = (curve.drawbar_pull(s1) - curve.drawbar_pull(s0)) / (s1 - s0)
    assert curve.slope(s) == pytest.approx(expected, rel=1e-12)
    # and it is the physical derivative to within the cell's curvature
    ds = 1e-3
    central = (steady_state(GEOM, SAND, s + ds, W)[1] - steady_state(GEOM, SAND, s - ds, W)[1]) / (2 * ds)
    assert curve.slope(s) == pytest.approx(central, rel=0.03)


def test_build_rejects_bad_grids_and_loads() -> None:
    with pytest.raises(ValueError, match="cannot carry"):
        SlipCurve.build(GEOM, SAND, 1e6, slips=(0.0, 0.5))
    with pytest.raises(ValueError, match="increasing"):
        SlipCurve.build(GEOM, SAND, 10.0, slips=(0.5, 0.0))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        SlipCurve.build(GEOM, SAND, 10.0, slips=(0.0, 1.5))
    with pytest.raises(ValueError, match="> 0"):
        SlipCurve.build(GEOM, SAND, 0.0)


def test_slip_at_outside_range() -> None:
    curve = slip_curve(GEOM, SAND, 60.0)
    with pytest.raises(ValueError):
        curve.slip_at(1e3)
    with pytest.raises(ValueError):
        curve.slip_at(-1e4)


def test_kappa_fit_is_even_in_slip() -> None:
    assert SAND.kappa_at(0.0) == pytest.approx(0.8151)
    assert SAND.kappa_at(0.5) == SAND.kappa_at(-0.5) == pytest.approx(2.1033 * 0.25 - 1.9494 * 0.5 + 0.8151)


# --- the soil's force for both directions of travel and rotation (soil.make_soil_at) -------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from hilsplc.sim.soil import make_soil_at, soil_force  # noqa: E402

EXP1 = slip_curve(GEOM, SAND, 60.0)  # the Exp. 1 wheel (r = b = 0.1 m, W = 60 N)
SOIL_AT = make_soil_at(EXP1)
# Lipschitz bound of DP over the direction phi of (v, r omega) = R (sin phi, cos phi): |ds/dphi| <= 2
# on the driving and braking branches and |dw/dphi| <= 1 on the blend, so |dDP/dphi| <= 2 L with
L_PHI = 2.0 * max(float(np.max(np.abs(np.diff(EXP1.dp) / np.diff(EXP1.slips)))),
                  abs(EXP1.drawbar_pull(1.0)) + abs(EXP1.drawbar_pull(-1.0)))
H_PHI = 2.0 * max(float(np.max(np.abs(np.diff(EXP1.h) / np.diff(EXP1.slips)))),
                  abs(EXP1.sinkage(1.0) - EXP1.sinkage(-1.0)))


def _at_angle(phi: float, radius: float) -> tuple[float, float, float]:
    return SOIL_AT(radius * math.sin(phi), radius * math.cos(phi))


@settings(max_examples=40, deadline=None)
@given(offset=st.floats(0.0, 1.0), radius=st.floats(1e-4, 1.0), n=st.integers(2000, 20000))
def test_soil_force_is_continuous_in_the_direction_of_motion(offset: float, radius: float, n: int) -> None:
    # around the whole circle of directions (both signs of v and omega), from a drawn grid offset:
    # no jump larger than L_PHI * step between neighbouring grid points
    step = 2.0 * math.pi / n
    prev = _at_angle(-math.pi + offset * step, radius)
    for k in range(1, n + 1):
        phi = -math.pi + (offset + k) * step
        cur = _at_angle(phi, radius)
        assert abs(cur[1] - prev[1]) <= L_PHI * step + 1e-9, (phi, step, prev[1], cur[1])
        assert abs(cur[2] - prev[2]) <= H_PHI * step + 1e-12
        prev = cur


def test_soil_force_is_continuous_on_a_grid_of_both_signs() -> None:
    # the former mirroring on the sign of v + r omega jumped from +24.9 N to +68.7 N at v = -r omega
    rw = 0.1 * math.radians(10.0)
    vs = np.linspace(-3 * rw, 3 * rw, 6001)
    step = float(vs[1] - vs[0])
    for sign in (1.0, -1.0):
        dps = [SOIL_AT(float(v), sign * rw)[1] for v in vs]
        # |dDP/dv| = |dDP/dphi| |dphi/dv| <= L_PHI / |(v, r omega)|, and |(v, r omega)| >= r omega
        assert max(abs(b - a) for a, b in zip(dps, dps[1:])) <= L_PHI * step / rw
    assert SOIL_AT(-rw, rw)[1] == pytest.approx(0.5 * (EXP1.drawbar_pull(1.0) - EXP1.drawbar_pull(-1.0)))


@settings(max_examples=300, deadline=None)
@given(v=st.floats(-1.0, 1.0), r_omega=st.floats(-1.0, 1.0))
def test_soil_force_is_odd_under_mirroring_v_and_omega(v: float, r_omega: float) -> None:
    if abs(v) < 1e-9 and abs(r_omega) < 1e-9:
        return  # at rest the model has no direction (the testbed gives DP = 0 there)
    s, dp, h = SOIL_AT(v, r_omega)
    s_m, dp_m, h_m = SOIL_AT(-v, -r_omega)
    assert dp_m == pytest.approx(-dp, abs=1e-12)
    assert h_m == pytest.approx(h, abs=1e-15)
    assert s_m == s == slip_ratio(v, r_omega) or abs(abs(v) - abs(r_omega)) < 1e-12


@pytest.mark.parametrize("v, r_omega, expected", [
    (0.0156, 0.0174533, "driving"),      # Exp. 1 steady driving
    (0.0, 0.0174533, "spinning"),        # spinning in place: DP(1) = 24.9 N
    (0.02, 0.01, "braking"),
    (0.01, 0.0, "locked"),               # DP(-1) = -68.7 N
    (-0.0156, -0.0174533, "driving"),    # the same, reversed
])
def test_soil_force_keeps_the_wong_reece_values_where_the_wheel_turns_with_its_travel(
        v: float, r_omega: float, expected: str) -> None:
    s, dp, h = soil_force(EXP1, v, r_omega)
    sign = 1.0 if v + r_omega > 0 else -1.0
    assert s == slip_ratio(v, r_omega)
    assert dp == sign * EXP1.drawbar_pull(s)
    assert h == EXP1.sinkage(s)
    assert dp == {"spinning": EXP1.drawbar_pull(1.0), "locked": EXP1.drawbar_pull(-1.0)}.get(expected, dp)


def test_soil_force_against_the_rotation_lies_between_spinning_and_dragged_locked() -> None:
    # wheel turning forwards while the carriage moves backwards: from DP(1) at v = 0 up to -DP(-1) at omega = 0
    rw = 0.0174533
    spin, lock = EXP1.drawbar_pull(1.0), -EXP1.drawbar_pull(-1.0)
    assert (spin, lock) == (pytest.approx(24.9, abs=0.05), pytest.approx(68.7, abs=0.05))
    prev = spin
    for v in (-1e-6, -0.3 * rw, -rw, -3 * rw, -1e6 * rw):
        dp = SOIL_AT(v, rw)[1]
        assert spin < dp < lock and dp > prev
        prev = dp
    assert SOIL_AT(-1e9 * rw, rw)[1] == pytest.approx(lock, rel=1e-6)
