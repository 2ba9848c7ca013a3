"""The soil model's parameters fitted to samples of slip, load, force and sinkage (weighted least squares).

Contract. A :class:`Samples` is binned measurements (a bin's mean slip ``s``, load ``W``, drawbar pull
``F`` and sinkage ``z``, with their standard errors; a sinkage that is NaN has no residual).
:func:`fit_soil` fits the chosen parameters of the Wong-Reece model
(:func:`hilsplc.sim.terramechanics.steady_state`, the simulated testbed's own) to them: the residuals
are ``(DP(s, W) - F) / sigma_F`` and ``(h(s, W) - z) / sigma_z`` of every sample, ``sigma`` its standard
error, floored at ``FORCE_FLOOR`` and ``SINKAGE_FLOOR`` (a noise-free record would otherwise weigh one
sample without end), minimised by Levenberg-Marquardt on the parameters relative to their start,
within :data:`BOUNDS`. The result (:class:`SoilFit`) has the fitted values, their standard errors and
95 % confidence intervals (from the covariance ``(J^T J)^-1`` scaled by the reduced chi-square), the
correlations, the residuals, and warnings for what the samples do not determine
(:func:`excitation_warnings`). Deterministic; numpy only. ``hilsplc calibrate``
(:mod:`hilsplc.analysis.calibrate`) and ``rover.virtual_wheels``' online learning use it.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hilsplc.errors import CompareError
from hilsplc.sim.soil import SoilParams, WheelGeometry
from hilsplc.sim.terramechanics import steady_state

FITTABLE = ("c", "phi", "n", "k_c", "k_phi", "K", "rho", "a0", "a1")
"""The soil keys ``--fit`` may name (``kappa``, the exit-angle fit, is not fitted)."""
DEFAULT_FIT = ("phi", "n", "k_phi", "K")
"""What a sand's runs determine: ``c`` and ``k_c`` of a cohesionless soil are 0 and stay so unless named."""
BOUNDS: Mapping[str, tuple[float, float]] = {
    "c": (0.0, 1e5), "phi": (1.0, 60.0), "n": (0.2, 3.0), "k_c": (0.0, 1e4), "k_phi": (1.0, 1e5),
    "K": (1e-4, 0.5), "rho": (100.0, 4000.0), "a0": (0.05, 0.95), "a1": (-0.5, 0.5)}
SLIP_BIN = 0.01
MIN_SCANS = 3
FORCE_FLOOR = 0.01
"""[N] the least standard error of a sample's force."""
SINKAGE_FLOOR = 1e-5
"""[m] the least standard error of a sample's sinkage."""
WEAK = 0.10
HIGH_SLIP = 0.30


@dataclass(frozen=True)
class Samples:
    """Binned measurements: slip, load [N], force [N], sinkage [m], their standard errors, the scans in each."""

    s: np.ndarray
    W: np.ndarray
    F: np.ndarray
    z: np.ndarray
    se_F: np.ndarray
    se_z: np.ndarray
    scans: np.ndarray
    runs: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.s.size)


def _key(name: str) -> str:
    return "phi_deg" if name == "phi" else name


def _get(soil: SoilParams, name: str) -> float:
    return float(getattr(soil, _key(name)))


def _with(soil: SoilParams, values: Mapping[str, float]) -> SoilParams:
    changes: dict[str, Any] = {_key(k): float(v) for k, v in values.items()}
    return replace(soil, **changes)


@dataclass
class SoilFit:
    """What :func:`fit_soil` found (see the module docstring)."""

    soil: SoilParams
    fitted: tuple[str, ...]
    start: SoilParams
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    correlation: dict[tuple[str, str], float]
    force_rms: float
    sinkage_rms: float
    force_residuals: np.ndarray
    sinkage_residuals: np.ndarray
    samples: Samples
    iterations: int
    chi2_reduced: float
    warnings: list[str] = field(default_factory=list)

    def value(self, name: str) -> float:
        return _get(self.soil, name)

    def report(self) -> dict[str, Any]:
        """The fit as plain data (the ``fit`` of a soil file, ``--json``)."""
        return {
            "runs": list(self.samples.runs), "samples": len(self.samples), "scans": int(self.samples.scans.sum()),
            "slip_range": [float(self.samples.s.min()), float(self.samples.s.max())],
            "loads": sorted({round(float(w), 6) for w in self.samples.W}),
            "fitted": {k: {"value": self.value(k), "stderr": self.stderr[k], "ci95": list(self.ci95[k]),
                           "start": _get(self.start, k)} for k in self.fitted},
            "residuals": {"force_rms_N": self.force_rms,
                          "sinkage_rms_m": None if math.isnan(self.sinkage_rms) else self.sinkage_rms,
                          "chi2_reduced": self.chi2_reduced},
            "correlations": {f"{a},{b}": c for (a, b), c in self.correlation.items()},
            "iterations": self.iterations, "warnings": list(self.warnings)}


def model(geom: WheelGeometry, soil: SoilParams, samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """The model's drawbar pull [N] and sinkage [m] at every sample's slip and load."""
    h, dp, _ = steady_state(geom, soil, samples.s, samples.W)
    return np.asarray(dp), np.asarray(h)


def fit_soil(samples: Samples, geom: WheelGeometry, start: SoilParams, names: Sequence[str] = DEFAULT_FIT,
             *, max_iterations: int = 60) -> SoilFit:
    """Fit ``names`` of ``start`` to ``samples`` (module docstring). ValueError for an unknown name or too
    few samples; CompareError when the model cannot be evaluated at the start."""
    names = tuple(names)
    unknown = [k for k in names if k not in FITTABLE]
    if unknown or not names:
        raise ValueError(f"cannot fit {', '.join(unknown) or 'nothing'}: choose among {', '.join(FITTABLE)}")
    n_res = len(samples) + int(np.isfinite(samples.z).sum())
    if n_res < len(names):
        raise ValueError(f"{len(samples)} samples give {n_res} residuals for {len(names)} parameters: too few")
    sF = np.maximum(samples.se_F, FORCE_FLOOR)
    has_z = np.isfinite(samples.z)  # a target without a sinkage (--targets) has no sinkage residual
    sz = np.maximum(np.where(has_z, samples.se_z, 1.0), SINKAGE_FLOOR)
    x0 = np.array([_get(start, k) for k in names])
    scale = np.where(np.abs(x0) > 0, np.abs(x0), 1.0)  # the parameters relative to their start
    lo = np.array([BOUNDS[k][0] for k in names]) / scale
    hi = np.array([BOUNDS[k][1] for k in names]) / scale

    def residuals(u: np.ndarray) -> np.ndarray:
        soil = _with(start, dict(zip(names, u * scale)))
        dp, h = model(geom, soil, samples)
        return np.concatenate([(dp - samples.F) / sF, ((h - samples.z) / sz)[has_z]])

    def jacobian(u: np.ndarray, r0: np.ndarray) -> np.ndarray:
        J = np.empty((r0.size, u.size))
        for i in range(u.size):
            step = 1e-6 * max(1.0, abs(u[i]))
            du = u.copy()
            du[i] = u[i] + step if u[i] + step <= hi[i] else u[i] - step
            J[:, i] = (residuals(du) - r0) / (du[i] - u[i])
        return J

    u = np.clip(x0 / scale, lo, hi)
    try:
        r = residuals(u)
    except ValueError as exc:
        raise CompareError(f"the soil model cannot be evaluated at the start soil: {exc}") from None
    cost, lam, it = float(r @ r), 1e-3, 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        J = jacobian(u, r)
        A, g = J.T @ J, J.T @ r
        improved = False
        while lam < 1e12:
            step = np.linalg.solve(A + lam * np.diag(np.maximum(np.diag(A), 1e-12)), -g)
            u_new = np.clip(u + step, lo, hi)
            try:
                r_new = residuals(u_new)
            except ValueError:  # the model cannot carry a load there: a smaller step
                lam *= 10.0
                continue
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                done = np.max(np.abs(u_new - u)) < 1e-10 or cost - cost_new < 1e-12 * max(cost, 1.0)
                u, r, cost, lam, improved = u_new, r_new, cost_new, max(lam / 10.0, 1e-9), True
                break
            lam *= 10.0
        if not improved or done:
            break
    J = jacobian(u, r)
    dof = max(1, r.size - u.size)  # (an exactly determined fit, as many residuals as parameters: chi2 = cost)
    chi2 = cost / dof
    try:
        cov = np.linalg.inv(J.T @ J) * chi2
    except np.linalg.LinAlgError:
        cov = np.full((u.size, u.size), np.inf)
    soil = _with(start, dict(zip(names, u * scale)))
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, np.inf)) * scale
    stderr = {k: float(e) for k, e in zip(names, sd)}
    values = dict(zip(names, u * scale))
    ci95 = {k: (float(values[k] - 1.96 * stderr[k]), float(values[k] + 1.96 * stderr[k])) for k in names}
    corr: dict[tuple[str, str], float] = {}
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, np.inf))
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            corr[(names[i], names[j])] = float(cov[i, j] / (d[i] * d[j])) if np.all(np.isfinite(cov)) else math.nan
    dp, h = model(geom, soil, samples)
    fit = SoilFit(soil=soil, fitted=names, start=start, stderr=stderr, ci95=ci95, correlation=corr,
                  force_rms=float(np.sqrt(np.mean((dp - samples.F) ** 2))),
                  sinkage_rms=float(np.sqrt(np.mean((h - samples.z)[np.isfinite(samples.z)] ** 2)))
                  if np.isfinite(samples.z).any() else math.nan,
                  force_residuals=dp - samples.F, sinkage_residuals=h - samples.z, samples=samples,
                  iterations=it, chi2_reduced=chi2)
    fit.warnings = excitation_warnings(fit)
    return fit


def excitation_warnings(fit: SoilFit) -> list[str]:
    """What the runs leave undetermined (module docstring)."""
    out = []
    n_res = len(fit.samples) + int(np.isfinite(fit.samples.z).sum())
    if n_res <= len(fit.fitted):
        out.append(f"{n_res} residuals for {len(fit.fitted)} parameters: the fit is exact, and its standard errors "
                   "and intervals say nothing")
    smax = float(fit.samples.s.max())
    for k in ("c", "phi"):
        if k in fit.fitted and smax < HIGH_SLIP:
            out.append(f"{k}: no run above {HIGH_SLIP:.0%} slip (the highest is {smax:.1%}): the traction at high "
                       f"slip sets {k}, so this fit of it leans on the low slips only")
    loads = {round(float(w), 6) for w in fit.samples.W}
    if len(loads) == 1 and {"n", "k_phi"} <= set(fit.fitted) | {"k_c"} & set(fit.fitted):
        out.append(f"n and k_phi: every run has the load {next(iter(loads)):g} N; under one load only the slip's "
                   "effect on the sinkage separates them (runs at two loads or more determine them)")
    for k in fit.fitted:
        v, e = fit.value(k), fit.stderr[k]
        if not math.isfinite(e) or (abs(v) > 0 and e / abs(v) > WEAK) or (v == 0 and e > 0):
            out.append(f"{k}: not determined by these runs (standard error {e:.3g} against {v:.4g})")
    for (a, b), c in fit.correlation.items():
        if math.isfinite(c) and abs(c) > 0.999:
            out.append(f"{a} and {b}: correlated {c:+.3f} in this fit (the runs move them together; their "
                       "intervals understate how far they may be off together)")
    return out
