"""``hilsplc calibrate``: the soil model's parameters fitted to recorded runs, by weighted least squares.

Contract. :func:`run_samples` turns a recorded run (of a rig or of the simulated testbed) into
**samples**: its scans after ``settle`` seconds, with the wheel driving forwards (``r omega > 0``,
``0 <= v <= r omega``), grouped by run and by slip in bins of ``SLIP_BIN``; a sample is a bin's mean
slip ``s``, load ``W``, drawbar pull ``F`` (the measured force) and sinkage ``z`` with their standard
errors (a bin needs ``MIN_SCANS`` scans). :func:`fit_soil` fits the chosen parameters of the
Wong-Reece model (:func:`hilsplc.sim.terramechanics.steady_state`, the simulated testbed's own) to
them: the residuals are ``(DP(s, W) - F) / sigma_F`` and ``(h(s, W) - z) / sigma_z`` of every sample,
``sigma`` its standard error, floored at ``FORCE_FLOOR`` and ``SINKAGE_FLOOR`` (a noise-free record
would otherwise weigh one sample without end), minimised by Levenberg-Marquardt on the parameters
relative to their start, within :data:`BOUNDS`.

The result (:class:`SoilFit`) has the fitted values, their standard errors and 95 % confidence
intervals (from the covariance ``(J^T J)^-1`` scaled by the reduced chi-square), the correlations,
the residuals, and **warnings** for what the runs do not determine: a parameter whose relative
standard error exceeds ``WEAK`` (10 %), slips that never exceed 30 % (``c`` and ``phi`` are set by
the traction at high slip), one load only (``n`` and ``k_phi`` then trade off), no more residuals
than parameters (an exact fit, whose intervals say nothing), a pair correlated
beyond 0.999. The fit is deterministic (no random start).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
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


def run_samples(run: Any, *, r: float, W: float | np.ndarray, omega: str = "omega", v: str | None = None,
                sinkage: str = "sinkage", force: str = "F_hat", settle: float = 5.0) -> Samples:
    """The samples of one run (:class:`~hilsplc.analysis.runs.Run`): see the module docstring.
    ``v`` None: ``v_c`` (a HILS run's measured carriage velocity) if the run has it, else ``v``.
    ``W`` a number [N] or a column of the run's length. CompareError naming the run when it has none."""
    if v is None:
        v = "v_c" if "v_c" in run.columns else "v"
    om, vel, z, F = (np.asarray(run.signal(k), dtype=float) for k in (omega, v, sinkage, force))
    load = np.broadcast_to(np.asarray(W, dtype=float), run.t.shape)
    rw = r * om
    keep = (run.t >= settle) & (rw > 1e-9) & (vel >= 0.0) & (vel <= rw) & np.isfinite(F) & np.isfinite(z)
    s = np.where(keep, (rw - vel) / np.where(rw > 0, rw, 1.0), np.nan)
    out: dict[str, list[float]] = {k: [] for k in ("s", "W", "F", "z", "se_F", "se_z", "scans")}
    bins = np.floor(s[keep] / SLIP_BIN).astype(int)
    loads = np.round(load[keep], 6)
    for b, w in sorted(set(zip(bins.tolist(), loads.tolist()))):
        sel = (bins == b) & (loads == w)
        n = int(sel.sum())
        if n < MIN_SCANS:
            continue
        for name, col in (("s", s[keep]), ("W", load[keep])):
            out[name].append(float(col[sel].mean()))
        for name, col in (("F", F[keep]), ("z", z[keep])):
            x = col[sel]
            out[name].append(float(x.mean()))
            out[f"se_{name}"].append(float(x.std(ddof=1) / math.sqrt(n)))
        out["scans"].append(n)
    if not out["s"]:
        raise CompareError(f"{run.path}: no {MIN_SCANS} scans of one slip bin with the wheel driving forwards after "
                           f"{settle:g} s (slip from {omega} and {v}): nothing to calibrate with")
    a = {k: np.asarray(v) for k, v in out.items()}
    return Samples(a["s"], a["W"], a["F"], a["z"], a["se_F"], a["se_z"], a["scans"], runs=(str(run.path),))


TARGET_COLUMNS = ("s", "W", "F", "se_F", "z", "se_z")


def read_targets(path: Path) -> Samples:
    """Samples given as numbers, not runs (``--targets``): a CSV file with the header ``s,W,F`` and optionally
    ``se_F``, ``z`` [m] and ``se_z`` (a missing or empty sinkage: no sinkage residual); ``#`` starts a comment.
    CompareError naming the file and the line for anything else."""
    import csv
    import io
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise CompareError(f"{path}: cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
    lines = [(k, line) for k, line in enumerate(text.splitlines(), 1) if line.split("#", 1)[0].strip()]
    if not lines:
        raise CompareError(f"{path}: no header and no rows")
    rows = list(csv.reader(io.StringIO("\n".join(line.split("#", 1)[0] for _, line in lines))))
    header = [h.strip() for h in rows[0]]
    bad = [h for h in header if h not in TARGET_COLUMNS]
    if bad or not {"s", "W", "F"} <= set(header):
        raise CompareError(f"{path}:{lines[0][0]}: the header must name s, W, F (and may name se_F, z, se_z), got "
                           f"{','.join(header)}")
    out: dict[str, list[float]] = {k: [] for k in TARGET_COLUMNS}
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        if len(row) != len(header):
            raise CompareError(f"{path}:{lineno}: {len(row)} values for the {len(header)} columns {','.join(header)}")
        cells = dict(zip(header, (c.strip() for c in row)))
        try:
            vals = {k: float(cells[k]) if cells.get(k) else math.nan for k in TARGET_COLUMNS}
        except ValueError:
            raise CompareError(f"{path}:{lineno}: not a number in {','.join(row)}") from None
        if not (0.0 <= vals["s"] <= 1.0 and vals["W"] > 0 and math.isfinite(vals["F"])):
            raise CompareError(f"{path}:{lineno}: needs 0 <= s <= 1, W > 0 and a finite F, got {','.join(row)}")
        vals["se_F"] = vals["se_F"] if math.isfinite(vals["se_F"]) else FORCE_FLOOR
        vals["se_z"] = vals["se_z"] if math.isfinite(vals["se_z"]) else SINKAGE_FLOOR
        for k in TARGET_COLUMNS:
            out[k].append(vals[k])
    if not out["s"]:
        raise CompareError(f"{path}: a header and no rows")
    a = {k: np.asarray(v) for k, v in out.items()}
    return Samples(a["s"], a["W"], a["F"], a["z"], a["se_F"], a["se_z"], np.ones(a["s"].size, dtype=int),
                   runs=(str(path),))


def join(parts: Sequence[Samples]) -> Samples:
    """The samples of several runs together."""
    c = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ("s", "W", "F", "z", "se_F", "se_z", "scans")}
    return Samples(c["s"], c["W"], c["F"], c["z"], c["se_F"], c["se_z"], c["scans"],
                   runs=tuple(r for p in parts for r in p.runs))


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


def soil_document(fit: SoilFit, name: str, description: str, testbed_W: float | None = None) -> dict[str, Any]:
    """A soil file's mapping (:mod:`hilsplc.sim.soil_file`) for ``fit``: the soil, the testbed load it is meant
    with (``testbed_W``, when given) and the fit's report."""
    from hilsplc.sim.soil_file import soil_mapping
    doc: dict[str, Any] = {"name": name, "description": description, "soil": soil_mapping(fit.soil)}
    if testbed_W is not None:
        doc["testbed_W"] = float(testbed_W)
    return {**doc, "fit": fit.report()}


def plot_fit(fit: SoilFit, geom: WheelGeometry, path: Path) -> None:
    """Measured against fitted force over slip, a curve per load (matplotlib)."""
    from hilsplc.analysis.figure_kit import new_figure, save
    fig, axes = new_figure(1, 1, width=6.4, height=4.2)
    ax = axes[0][0]
    smp = fit.samples
    for w in sorted({round(float(x), 6) for x in smp.W}):
        sel = np.round(smp.W, 6) == w
        grid = np.linspace(0.0, min(1.0, float(smp.s[sel].max()) + 0.05), 60)
        _, dp, _ = steady_state(geom, fit.soil, grid, np.full(grid.shape, w))
        line, = ax.plot(grid, dp, label=f"fitted, W = {w:g} N")
        ax.errorbar(smp.s[sel], smp.F[sel], yerr=1.96 * np.maximum(smp.se_F[sel], FORCE_FLOOR), fmt="o", ms=3,
                    color=line.get_color(), label=f"measured, W = {w:g} N")
    ax.set_xlabel("slip s [1]")
    ax.set_ylabel("drawbar pull DP [N]")
    ax.set_title("Soil calibration: measured and fitted drawbar pull")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    save(fig, path)
