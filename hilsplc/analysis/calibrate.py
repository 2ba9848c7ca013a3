"""``hilsplc calibrate``: the soil model's parameters fitted to recorded runs, by weighted least squares.

Contract. :func:`run_samples` turns a recorded run (of a rig or of the simulated testbed) into
**samples**: its scans after ``settle`` seconds, with the wheel driving forwards (``r omega > 0``,
``0 <= v <= r omega``), grouped by run and by slip in bins of ``SLIP_BIN``; a sample is a bin's mean
slip ``s``, load ``W``, drawbar pull ``F`` (the measured force) and sinkage ``z`` with their standard
errors (a bin needs ``MIN_SCANS`` scans); :func:`read_targets` reads samples given as numbers.
The fit is :func:`hilsplc.sim.soil_fit.fit_soil` (its module docstring: the residuals, the weights,
the bounds, the intervals and the warnings), whose names this module re-exports.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilsplc.errors import CompareError
from hilsplc.sim.soil import WheelGeometry
from hilsplc.sim.soil_fit import (  # noqa: F401 (the fit's names, re-exported for the command and the tests)
    BOUNDS,
    DEFAULT_FIT,
    FITTABLE,
    FORCE_FLOOR,
    HIGH_SLIP,
    MIN_SCANS,
    SINKAGE_FLOOR,
    SLIP_BIN,
    WEAK,
    Samples,
    SoilFit,
    excitation_warnings,
    fit_soil,
    model,
)
from hilsplc.sim.terramechanics import steady_state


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
