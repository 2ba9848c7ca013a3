"""What ``hilsplc stability`` computes and prints: every damping form at several periods.

Contract: :func:`report` gathers, for a loaded station, the loop (:mod:`.loop`), c_s from
the soil model (:mod:`.operating_point`) or from a record (:mod:`.estimate`), and for each
form and period the poles, radius, stable range and critical value (:mod:`.linear`), with
the lags if any (:mod:`.lags`), as plain data (the ``--json`` output);
:func:`format_report` and :func:`format_table` turn it into the command's text.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hilsplc.analysis.estimate import CannotEstimate, estimate_from_run
from hilsplc.analysis.lags import Lags, lag_poles, lag_scan
from hilsplc.analysis.linear import FORMS, TUNED, adaptive_d, critical, damper_gain, loop_gain, poles, stable_range
from hilsplc.analysis.loop import Loop, station_lags, station_loop
from hilsplc.analysis.operating_point import model_operating_point
from hilsplc.errors import StabilityError

# ---------------------------------------------------------------------------------------------
# the table: every form at the station's period and at fractions of it

DIVISORS = (1, 2, 10, 100)


def _adaptive_kwargs(loop: Loop, dt: float) -> dict[str, float]:
    a = loop.adaptive
    target = a.get("target", 0.0)
    if a.get("tau_target") is not None:
        target = math.exp(-dt / a["tau_target"])
    return {"target": target, "d_min": a.get("d_min", 0.9), "d_max": a.get("d_max", 0.999)}


def _clean(x: float) -> float:
    return 0.0 if abs(x) < 1e-12 else float(x)


def _cplx(zs: Any) -> list[list[float]]:
    """Poles as [re, im] pairs, largest magnitude first (round-off below 1e-12 set to 0)."""
    return [[_clean(np.real(z)), _clean(np.imag(z))] for z in sorted(np.asarray(zs, dtype=complex),
                                                                      key=lambda z: (-abs(z), np.real(z)))]


def form_entry(form: str, loop: Loop, c_s: float, dt: float, lags: Lags | None = None) -> dict[str, Any]:
    """Poles, spectral radius, stable range and critical value of one form at period ``dt``."""
    m, b = loop.m, loop.b
    g, beta = loop_gain(c_s, dt, m), damper_gain(b, dt, m)
    G = g + beta
    kw: dict[str, float] = {}
    if form == "adaptive":
        kw = _adaptive_kwargs(loop, dt)
        d = adaptive_d(G, kw["target"], kw["d_min"], kw["d_max"])
        setting: dict[str, float] = {"d": d, **kw}
    elif form == "viscous":
        d = 0.0
        setting = {"b": b}
    else:
        d = loop.d
        setting = {"d": d}
    zs = poles(form, g, d, beta, **kw)
    rho = float(max(abs(zs)))
    rng = stable_range(form, g, d, beta)
    crit = critical(form, g, d, beta)
    scale = m / dt if form == "viscous" else 1.0  # viscous: beta -> b [N s/m]
    param = TUNED[form]
    out: dict[str, Any] = {
        "setting": setting,
        "poles": _cplx(zs),
        "spectral_radius": _clean(rho),
        "stable": rho < 1.0,
        "stable_range": {"param": param, "interval": rng.as_list(scale),
                         "text": rng.text(".4g", scale)},
        "critical": {"param": param, "kind": crit.kind,
                     "value": None if crit.value is None else crit.value * scale,
                     "pole": crit.pole, "in_domain": crit.in_domain,
                     "best": crit.best * scale, "best_radius": crit.best_radius},
    }
    if form == "adaptive":
        # a converged estimate c_est: z = 1 - (1 - target) G / G_est: stable iff G_est > (1 - target) G / 2
        out["estimate_bound"] = {"c_est_min": (1.0 - kw["target"]) * (c_s + b) / 2.0 - b,
                                 "text": f"c_s_est > {(1.0 - kw['target']) / 2.0:.3g} (c_s + b) - b"}
    if lags is not None:
        lp = lag_poles(form, g, d, beta, dt, lags.tau_servo, lags.tau_force, lags.substep, **kw)
        lrho = float(max(abs(lp)))
        f_scan = "effective_mass" if form == "adaptive" else form
        interval, best, best_r = lag_scan(f_scan, g, d, beta, dt, lags.tau_servo, lags.tau_force, lags.substep)
        out["lags"] = {"poles": _cplx(lp), "spectral_radius": lrho, "stable": lrho < 1.0,
                       "stable_range": {"param": param, "interval": interval.as_list(scale),
                                        "text": interval.text(".4g", scale)},
                       "best": best * scale, "best_radius": best_r}
    return out


def analyse(loop: Loop, c_s: float, *, divisors: Sequence[int] = DIVISORS, lags: Lags | None = None,
            forms: Sequence[str] = FORMS) -> list[dict[str, Any]]:
    """The table for every form at ``loop.dt / k`` for each ``k`` in ``divisors``."""
    rows = []
    for k in divisors:
        dt = loop.dt / k
        rows.append({"divisor": k, "dt": dt, "g": loop_gain(c_s, dt, loop.m), "beta": damper_gain(loop.b, dt, loop.m),
                     "forms": {f: form_entry(f, loop, c_s, dt, lags) for f in forms}})
    return rows


def _fmt_poles(ps: list[list[float]], digits: int = 4, most: int = 3) -> str:
    """Poles as text, conjugate pairs as ``re±imj``, at most ``most`` of them (largest first)."""
    bits: list[str] = []
    i = 0
    while i < len(ps) and len(bits) < most:
        re, im = ps[i]
        if abs(im) < 1e-12:
            bits.append(f"{re:.{digits}g}")
            i += 1
        else:
            bits.append(f"{re:.{digits}g}±{abs(im):.{digits}g}j")
            i += 2 if i + 1 < len(ps) and abs(ps[i + 1][1] + im) < 1e-9 * max(1.0, abs(im)) else 1
    return ", ".join(bits)


def _setting_text(form: str, s: dict[str, float]) -> str:
    if form == "viscous":
        return f"b = {s['b']:.4g} N s/m"
    if form == "adaptive":
        return f"target {s['target']:.3g}: d = {s['d']:.4f}"
    return f"d = {s['d']:.4g}"


def _range_text(form: str, r: dict[str, Any], hint: bool = True) -> str:
    unit = " N s/m" if form == "viscous" else ""
    if r["interval"]:
        return f"{r['param']} in {r['text']}{unit}"
    return "none (needs g + beta < 2)" if form == "paper" and hint else "none"


def _critical_text(form: str, e: dict[str, Any]) -> str:
    c = e["critical"]
    if form == "paper":
        if c["value"] is None:
            return "none"
        where = "" if c["in_domain"] else " (outside [0, 1])"
        return (f"double pole {c['pole']:.4g} at d = {c['value']:.4g}{where}; "
                f"fastest in [0, 1]: d = {c['best']:.4g}, radius {c['best_radius']:.4g}")
    if form == "viscous":
        return f"deadbeat at b = {c['value']:.4g} N s/m"
    if c["value"] is None:
        return "none (no restoring stiffness)"
    where = "" if c["in_domain"] else f" (outside [0, 1]; fastest d = {c['best']:.4g}, radius {c['best_radius']:.3g})"
    return f"deadbeat at d = {c['value']:.4f}{where}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The text table of :func:`analyse`."""
    out = []
    head = (f"    {'form':15s} {'setting':22s} {'poles':24s} {'radius':>8s}  {'verdict':8s}  "
            f"{'stable for':27s}  critical damping")

    def line(form: str, setting: str, poles: str, radius: float, stable: bool, rng: str, crit: str) -> str:
        return (f"    {form:15s} {setting:22s} {poles:24s} {radius:8.4g}  {'stable' if stable else 'UNSTABLE':8s}  "
                f"{rng:27s}  {crit}")

    for row in rows:
        k = row["divisor"]
        label = "the station's period" if k == 1 else f"period / {k}"
        out.append(f"  dt = {row['dt']:.6g} s ({label}): g = c_s dt / m = {row['g']:.4g}, "
                   f"beta = b dt / m = {row['beta']:.4g}")
        out.append(head)
        for form, e in row["forms"].items():
            out.append(line(form, _setting_text(form, e["setting"]), _fmt_poles(e["poles"]), e["spectral_radius"],
                            e["stable"], _range_text(form, e["stable_range"]), _critical_text(form, e)))
        adaptive = row["forms"].get("adaptive")
        if adaptive is not None:
            out.append(f"    (adaptive: the d it holds with a converged estimate; stable while "
                       f"{adaptive['estimate_bound']['text']})")
        if any("lags" in e for e in row["forms"].values()):
            out.append("    with the lags:")
            for form, e in row["forms"].items():
                lg = e["lags"]
                unit = " N s/m" if form == "viscous" else ""
                out.append(line(form, _setting_text(form, e["setting"]), _fmt_poles(lg["poles"], 3),
                                lg["spectral_radius"], lg["stable"], _range_text(form, lg["stable_range"], False),
                                f"smallest radius {lg['best_radius']:.3g} at "
                                f"{lg['stable_range']['param']} = {lg['best']:.4g}{unit}"))
        out.append("")
    return "\n".join(out).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# the report of `hilsplc stability`

MODEL_NOTE = ("one scan of delay (F_hat of scan k answers the velocity commanded at scan k-1); "
              "servo and force lags neglected; soil linearised at the operating point")


def report(station: Any, *, run: str | Path | None = None, dv_min: float = 0.0,
           window: tuple[float, float] | None = None, lags: Lags | None | Literal["auto"] = "auto",
           divisors: Sequence[int] = DIVISORS) -> dict[str, Any]:
    """Everything ``hilsplc stability`` prints, as plain data.

    c_s comes from the station's ``sim.testbed`` model, or, with ``run``, from the record
    (:func:`estimate_from_run`). ``lags``: ``"auto"`` (the testbed's, if any), None (off)
    or a :class:`Lags`. Raises StabilityError when neither a model nor a record is available.
    A record that cannot carry an estimate (:class:`~.estimate.CannotEstimate`) is no error:
    ``cannot_estimate`` holds its source and reason, ``c_s`` is None and ``periods`` empty.
    """
    loop = station_loop(station)
    op = est = None
    cannot: dict[str, str] | None = None
    c_s: float | None
    if run is None:
        op = model_operating_point(loop)
        c_s, source = op.c_s, "model"
    else:
        try:
            est = estimate_from_run(run, dv_min=dv_min, window=window, v_max=loop.v_max)
            c_s, source = est.c_s, "record"
        except CannotEstimate as exc:  # said in the report, not a command-line error
            cannot, c_s, source = {"source": exc.source, "reason": exc.reason}, None, "record"
        if loop.testbed is not None and loop.omega is not None:
            try:
                op = model_operating_point(loop)
            except StabilityError:
                op = None
    if lags == "auto":
        lags = station_lags(loop)
    rows = [] if c_s is None else analyse(loop, c_s, divisors=divisors, lags=lags)
    return {
        "station": loop.name,
        "source": station.source,
        "loop": {"dt": loop.dt, "m": loop.m, "F_D": loop.F_D, "F_vir": loop.F_vir,
                 "loads": [{"block": n, "type": t, "F_vir": f} for n, t, f in loop.loads], "form": loop.form,
                 "d": loop.d, "b": loop.b, "adaptive": dict(loop.adaptive), "omega_deg_s": loop.omega},
        "model": {"delay_scans": 1, "lags_neglected": True, "note": MODEL_NOTE},
        "operating_point": None if op is None else dict(op.__dict__),
        "estimate": None if est is None else {**est.__dict__},
        "cannot_estimate": cannot,
        "c_s": c_s,
        "c_s_source": source,
        "lags": None if lags is None else dict(lags.__dict__),
        "periods": rows,
    }


def format_report(rep: dict[str, Any]) -> str:
    """The text of ``hilsplc stability``."""
    lp = rep["loop"]
    loads = ", ".join(f"{x['block']} ({x['type']}) {x['F_vir']:g} N" for x in lp["loads"])
    out = [f"station {rep['station']} ({rep['source']})",
           f"  loop: dt = {lp['dt']:g} s, m = {lp['m']:g} kg, F_D = {lp['F_D']:g} N, F_vir = {lp['F_vir']:g} N"
           f"{' (steady: ' + loads + ')' if loads else ''}; station form {lp['form']}, d = {lp['d']:g}, "
           f"b = {lp['b']:g} N s/m"]
    op = rep["operating_point"]
    if op is not None:
        b_part = " + b v" if op["b"] else ""
        out.append(f"  operating point (sim.testbed soil model, W = {op['W']:g} N, r = {op['r']:g} m, "
                   f"omega = {lp['omega_deg_s']:g} deg/s, r omega = {op['r_omega']:.4e} m/s):")
        out.append(f"    slip s = {op['slip']:.4f} where DP = F_D + F_vir{b_part} = "
                   f"{op['F_res'] + op['b'] * op['v']:.4g} N; "
                   f"v = {op['v']:.4e} m/s; dDP/ds = {op['slope']:.2f} N; "
                   f"c_s = {'(dDP/ds) / (r omega)' if op['slip'] >= 0 else '(dDP/ds) (1 + s)^2 / (r omega)'}"
                   f" = {op['c_s']:.0f} N s/m")
    est = rep["estimate"]
    if est is not None:
        excl = "; ".join(f"{n} {why}" for why, n in est["excluded"].items()) or "none"
        out.append(f"  record {est['source']} (period {est['period']:g} s): c_s = {est['c_s']:.0f} N s/m "
                   f"(standard error {est['stderr']:.2g}) by least squares of dF_hat_t on -dv_(t-1), "
                   f"{est['n_used']} of {est['n_pairs']} scan pairs used ({est['n_downweighted']} down-weighted "
                   f"by the Huber fit; left out: {excl})")
        if abs(est["period"] - lp["dt"]) > 1e-9 * lp["dt"]:
            out.append(f"  note: the record's period ({est['period']:g} s) is not the station's ({lp['dt']:g} s)")
    cannot = rep.get("cannot_estimate")
    if cannot is not None:
        out.append(f"  record {cannot['source']}: cannot estimate c_s: {cannot['reason']}")
        out.append("  c_s: cannot estimate: no poles or stable ranges computed (record a run with velocity "
                   "changes, or leave out --run for a simulated station's model)")
        return "\n".join(out) + "\n"
    out.append(f"  c_s used: {rep['c_s']:.0f} N s/m (from the {rep['c_s_source']})")
    out.append(f"  model: {rep['model']['note']}.")
    lg = rep["lags"]
    if lg is not None:
        sub = f", integrated in sub-steps of {lg['substep']:g} s as the testbed does" if lg["substep"] else ""
        out.append(f"  extension ('with the lags' rows): the servo lag {lg['tau_servo']:g} s and force lag "
                   f"{lg['tau_force']:g} s{sub}; poles listed up to three")
    out.append("")
    out.append(format_table(rep["periods"]))
    return "\n".join(out)
