"""``hilsplc calibrate RUN_DIR...``: fit the soil model to recorded runs and write a soil file.

Contract: the runs' wheel radius, width and vertical load come from the ``sim.testbed`` of each run's
resolved station (in its ``summary.json``, with the run's overrides), or from ``--radius``, ``--width`` and ``--load``
(a rig's runs: required there); the slip from the signals ``omega`` and ``v_c`` (else ``v``), the
force from ``F_hat``, the sinkage from ``sinkage`` (``--signals`` renames them). The fit is
:func:`hilsplc.analysis.calibrate.fit_soil`; the result is printed (each fitted value with its start,
standard error and 95 % interval, the residuals, the warnings), written with ``-o`` as a soil file
(:mod:`hilsplc.sim.soil_file`: ``soil`` and, for the reader, ``fit``), drawn with ``--plot``. Exit 0
with a fit (warnings are printed, not errors); a HilsError (exit 2) for runs that cannot be read or
give nothing to fit.
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from hilsplc.errors import UsageError
from hilsplc.scan.executive import EXIT_OK

log = logging.getLogger("hilsplc")
SIGNALS = ("omega", "v", "sinkage", "force")
FITTABLE = "c,phi,n,k_c,k_phi,K,rho,a0,a1"
DEFAULT_FIT = "phi,n,k_phi,K"
"""hilsplc.analysis.calibrate's FITTABLE and DEFAULT_FIT, written out: building the parser imports no
analysis (``hilsplc run`` never loads it; a test holds them equal)."""


def add_parsers(sub: Any) -> None:
    """Add ``calibrate`` to the subparsers ``sub`` of ``hilsplc``."""
    sp = sub.add_parser("calibrate", help="fit the soil model to recorded runs (slip, sinkage, load, force) and "
                                          "write a soil file")
    sp.add_argument("run_dirs", nargs="*", help="recorded runs (of a rig or of the simulated testbed)")
    sp.add_argument("--targets", help="samples given as numbers: a CSV file with the columns s,W,F (and se_F, z, "
                                      "se_z), beside or instead of runs (docs/calibration.md)")
    sp.add_argument("--soil", default="toyoura",
                    help="the soil to start from and to keep for what is not fitted: a name of hilsplc's soils or "
                         "a soil file (default toyoura)")
    sp.add_argument("--fit", default=DEFAULT_FIT,
                    help=f"the parameters to fit, comma-separated, among {FITTABLE} (default {DEFAULT_FIT})")
    sp.add_argument("-o", "--out", help="write the fitted soil file here (YAML)")
    sp.add_argument("--name", help="the soil file's name (default: the output file's stem)")
    sp.add_argument("--testbed-W", type=float, metavar="N",
                    help="write testbed_W: N in the soil file, the testbed's vertical load it is meant with "
                         "(hilsplc experiment --soil applies it)")
    sp.add_argument("--plot", help="draw measured against fitted force over slip to this file (png, pdf, svg)")
    sp.add_argument("--settle", type=float, default=5.0, help="seconds of each run left out at its start (default 5)")
    sp.add_argument("--radius", type=float, help="wheel radius [m] (default: the run's sim.testbed r)")
    sp.add_argument("--width", type=float, help="wheel width [m] (default: the run's sim.testbed b)")
    sp.add_argument("--load", help="vertical load: a number [N], or a signal of the runs (default: the run's "
                                   "sim.testbed W)")
    sp.add_argument("--signals", default="",
                    help="the runs' signal names, e.g. omega=omega,v=v_c,sinkage=z,force=F_hat")
    sp.add_argument("--json", action="store_true", help="print the fit as JSON")
    sp.set_defaults(fn=cmd_calibrate)


def _signals(text: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in SIGNALS or not value:
            raise UsageError(f"expected NAME=SIGNAL with NAME among {', '.join(SIGNALS)}, got {item!r}",
                             option="--signals")
        out[key] = value
    return out


def _testbed(run: Any) -> dict[str, Any] | None:
    """The ``sim.testbed`` parameters of a run (its summary's resolved station, with the run's overrides), or
    None (a rig)."""
    devices = (run.summary.get("resolved_station") or {}).get("devices") or {}
    beds = [d for d in devices.values() if isinstance(d, dict) and d.get("type") == "sim.testbed"]
    return beds[0] if beds else None


def _geometry(args: argparse.Namespace, run_dir: Path, bed: dict[str, Any] | None) -> tuple[float, float]:
    r = args.radius if args.radius is not None else (bed or {}).get("r")
    b = args.width if args.width is not None else (bed or {}).get("b")
    if r is None or b is None:
        raise UsageError(f"{run_dir}: its station has no sim.testbed: give the wheel's --radius and --width",
                         option="--radius" if r is None else "--width")
    return float(r), float(b)


def cmd_calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from hilsplc.analysis.calibrate import fit_soil, join, plot_fit, read_targets, run_samples, soil_document
    from hilsplc.analysis.figure_kit import matplotlib_missing
    from hilsplc.analysis.runs import load_run
    from hilsplc.sim.soil import WheelGeometry
    from hilsplc.sim.soil_file import load_soil

    names = tuple(filter(None, (x.strip() for x in args.fit.split(","))))
    if args.plot and (why := matplotlib_missing()):
        raise UsageError(why, option="--plot")
    sig = _signals(args.signals)
    start = load_soil(args.soil, Path.cwd())
    if not args.run_dirs and not args.targets:
        raise UsageError("give recorded runs, or --targets FILE, or both")
    parts, geoms = [], set()
    if args.targets:
        parts.append(read_targets(Path(args.targets)))
        if args.radius is None or args.width is None:
            if not args.run_dirs:
                raise UsageError("--targets without runs: give the wheel's --radius and --width",
                                 option="--radius" if args.radius is None else "--width")
        else:
            geoms.add((float(args.radius), float(args.width)))
    for path in args.run_dirs:
        run_dir = Path(path)
        run = load_run(run_dir)
        bed = _testbed(run)
        r, b = _geometry(args, run_dir, bed)
        geoms.add((r, b))
        if args.load is None:
            if bed is None:
                raise UsageError(f"{run_dir}: its station has no sim.testbed: give the vertical --load (N or a signal)",
                                 option="--load")
            load: Any = float(bed["W"])
        else:
            try:
                load = float(args.load)
            except ValueError:
                load = np.asarray(run.signal(args.load), dtype=float)
        parts.append(run_samples(run, r=r, W=load, omega=sig.get("omega", "omega"), v=sig.get("v"),
                                 sinkage=sig.get("sinkage", "sinkage"), force=sig.get("force", "F_hat"),
                                 settle=args.settle))
    if len(geoms) > 1:
        raise UsageError(f"the runs have different wheels (r, b): {sorted(geoms)}: calibrate one wheel at a time")
    (r, b), = geoms
    geom = WheelGeometry(r, b)
    try:
        fit = fit_soil(join(parts), geom, start, names)
    except ValueError as exc:
        raise UsageError(str(exc), option="--fit") from None
    name = args.name or (Path(args.out).stem if args.out else "fitted")
    what = " and ".join(x for x in (f"{len(args.run_dirs)} runs" if args.run_dirs else "",
                                    f"the targets of {args.targets}" if args.targets else "") if x)
    doc = soil_document(fit, name, f"fitted by hilsplc calibrate to {what}, from soil {args.soil}", args.testbed_W)
    if args.out:
        import yaml
        Path(args.out).write_text("# written by hilsplc calibrate (docs/calibration.md)\n"
                                  + yaml.safe_dump(doc, sort_keys=False, width=100))
    if args.plot:
        plot_fit(fit, geom, Path(args.plot))
    if args.json:
        print(json.dumps({"name": name, "soil": doc["soil"], **doc["fit"]}, indent=2))
    else:
        print(table(fit, args))
    for warning in fit.warnings:
        log.warning("calibrate: %s", warning)
    return EXIT_OK


def table(fit: Any, args: argparse.Namespace) -> str:
    smp = fit.samples
    loads = ", ".join(f"{w:g}" for w in sorted({round(float(x), 6) for x in smp.W}))
    lines = [f"calibrate: {len(smp.runs)} inputs, {len(smp)} samples ({int(smp.scans.sum())} scans), slip "
             f"{smp.s.min():.3f}..{smp.s.max():.3f}, loads {loads} N; {fit.iterations} iterations",
             f"{'parameter':>10s} {'start':>12s} {'fitted':>12s} {'std. error':>12s} {'95 % interval':>27s}"]
    for k in fit.fitted:
        lo, hi = fit.ci95[k]
        lines.append(f"{k:>10s} {_start(fit, k):12.5g} {fit.value(k):12.5g} {fit.stderr[k]:12.3g} "
                     f"{f'[{lo:.5g}, {hi:.5g}]':>27s}")
    sink = "no sinkage given" if fit.sinkage_rms != fit.sinkage_rms else f"sinkage rms {fit.sinkage_rms * 1e3:.4g} mm"
    lines.append(f"residuals: force rms {fit.force_rms:.4g} N, {sink}, reduced chi-square {fit.chi2_reduced:.3g}")
    if args.out:
        lines.append(f"soil file: {args.out}")
    if args.plot:
        lines.append(f"figure: {args.plot}")
    return "\n".join(lines)


def _start(fit: Any, k: str) -> float:
    return float(getattr(fit.start, "phi_deg" if k == "phi" else k))
