"""The soil's velocity stiffness c_s estimated from a recorded run.

Contract: :func:`estimate_from_record` fits ``dF_hat_k = -c_s dv_{k-1}`` on arrays of a
record (robust: pairs without excitation or with other causes are left out, then a Huber
fit); :func:`estimate_from_run` does it on a run directory. Raises :class:`CannotEstimate`
(a StabilityError) when the record cannot carry an estimate: too few scan pairs with a
velocity change, or a force that never changes over them (its variance is zero: the fit would
say ``c_s = 0`` with a standard error of 0); ``reason`` says which, with the numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hilsplc.analysis.runs import load_run
from hilsplc.errors import CompareError, StabilityError


class CannotEstimate(StabilityError):
    """The record cannot carry an estimate of c_s; ``reason`` says why (without the record's name)."""

    def __init__(self, source: str, reason: str):
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: cannot estimate c_s: {reason}")


@dataclass(frozen=True)
class Estimate:
    """c_s estimated from a record: ``dF_t = -c_s dv_{t-1}`` by a Huber-weighted least squares."""

    c_s: float
    stderr: float
    n_used: int
    n_pairs: int
    n_downweighted: int
    residual_scale: float
    excluded: dict[str, int] = field(default_factory=dict)
    period: float = float("nan")
    source: str = ""


def estimate_from_record(t: np.ndarray, F_hat: np.ndarray, v: np.ndarray, *, omega_cmd: np.ndarray | None = None,
                         dv_min: float = 0.0, window: tuple[float, float] | None = None,
                         v_max: float | None = None, min_samples: int = 5, source: str = "") -> Estimate:
    """Least squares of ``F_hat_k - F_hat_{k-1}`` against ``-(v_{k-1} - v_{k-2})`` through the origin.

    Robust: pairs with a non-finite value, with ``|dv| <= dv_min`` (and ``dv = 0``), where the
    wheel command changed within the three scans (a force step the velocity did not cause),
    outside ``window`` (scan times [s]) or where ``|v|`` reached the carriage clamp ``v_max``
    are left out; the fit is then iteratively reweighted (Huber, k = 1.345, scale from the
    median absolute deviation), so that a few force steps of other causes (an obstacle, a
    disturbance) do not carry it. Raises CannotEstimate with fewer than ``min_samples`` pairs,
    or when the force does not vary over them.
    """
    t, F, v = (np.asarray(a, dtype=float) for a in (t, F_hat, v))
    n = len(F)
    if n < 3:
        raise CannotEstimate(source, "fewer than three scans recorded: nothing to estimate from")
    dF = F[2:] - F[1:-1]
    dv = v[1:-1] - v[:-2]
    tk = t[2:]
    mask = np.isfinite(dF) & np.isfinite(dv)
    excluded: dict[str, int] = {"not finite": int(np.count_nonzero(~mask))}
    small = mask & ~(np.abs(dv) > dv_min)
    excluded["|dv| <= dv_min (no excitation)"] = int(np.count_nonzero(small))
    mask &= ~small
    if omega_cmd is not None:
        w = np.asarray(omega_cmd, dtype=float)
        steady = (w[2:] == w[1:-1]) & (w[1:-1] == w[:-2])
        excluded["wheel command changed"] = int(np.count_nonzero(mask & ~steady))
        mask &= steady
    if window is not None:
        inside = (tk >= window[0]) & (tk <= window[1])
        excluded["outside --window"] = int(np.count_nonzero(mask & ~inside))
        mask &= inside
    if v_max is not None:
        ok = (np.abs(v[1:-1]) < v_max) & (np.abs(v[:-2]) < v_max)
        excluded["velocity at the carriage clamp"] = int(np.count_nonzero(mask & ~ok))
        mask &= ok
    x, y = -dv[mask], dF[mask]
    if len(x) < min_samples:
        raise CannotEstimate(source, f"only {len(x)} usable scan pairs (need {min_samples}): the record has no "
                             "velocity changes to estimate the soil's stiffness from")
    if not np.any(y):
        raise CannotEstimate(source, f"the force never varies over the {len(x)} usable scan pairs (every dF_hat is "
                             f"0: the force's variance is 0 N^2, the dv's {float(np.var(x)):.3g} (m/s)^2): it does not "
                             "answer the velocity, so the record says nothing of the soil's stiffness")
    sxx = float(np.dot(x, x))
    c = float(np.dot(x, y)) / sxx
    wts = np.ones_like(x)
    scale = 0.0
    for _ in range(100):
        r = y - c * x
        scale = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        if scale <= 0.0:
            scale = float(np.sqrt(np.mean(r * r)))
        if scale <= 0.0:
            break
        u = np.abs(r) / (1.345 * scale)
        wts = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-300))
        c_new = float(np.dot(wts * x, y)) / float(np.dot(wts * x, x))
        if abs(c_new - c) <= 1e-12 * max(1.0, abs(c)):
            c = c_new
            break
        c = c_new
    swxx = float(np.dot(wts * x, x))
    stderr = scale / math.sqrt(swxx) if swxx > 0 and scale > 0 else 0.0
    period = float(np.median(np.diff(t))) if n > 1 else float("nan")
    return Estimate(c_s=c, stderr=stderr, n_used=int(len(x)), n_pairs=int(len(dF)),
                    n_downweighted=int(np.count_nonzero(wts < 1.0)), residual_scale=scale,
                    excluded={k: n for k, n in excluded.items() if n}, period=period, source=source)


def estimate_from_run(path: str | Path, *, dv_min: float = 0.0, window: tuple[float, float] | None = None,
                      v_max: float | None = None, force: str = "F_hat", velocity: str = "v") -> Estimate:
    """:func:`estimate_from_record` on a run directory.

    It reads the run's ``scan.csv`` (see :func:`hilsplc.analysis.compare.load_run`)."""
    try:
        run = load_run(path)
        F, v = run.signal(force), run.signal(velocity)
    except CompareError as exc:
        raise StabilityError(str(exc)) from None
    est = estimate_from_record(run.t, F, v, omega_cmd=run.columns.get("omega_cmd"), dv_min=dv_min,
                               window=window, v_max=v_max, source=str(path))
    return Estimate(**{**est.__dict__, "period": run.period})

