"""The analysis commands of ``hilsplc`` (``compare``, ``metrics``, ``stability``, ``sweep``, ``experiment``,
``plot``, ``replay``): parsers and runners.

Contract: importing this module is cheap and imports no other analysis module; each command
function imports what it needs when it runs, so ``hilsplc run`` never loads the analysis.
:func:`add_parsers` adds the commands to the ``hilsplc`` parser (:func:`hilsplc.cli.command.make_parser`
calls it); each command returns an exit status and raises :class:`~hilsplc.errors.HilsError`
for what the user must fix (:func:`hilsplc.cli.command.main` prints it and exits 2).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from hilsplc.cli.common import command_registry, load_command_station, station_args
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError, UsageError
from hilsplc.scan.executive import EXIT_OK
from hilsplc.station.assembly import build
from hilsplc.station.spec import load_station

log = logging.getLogger("hilsplc")

EXIT_LIMIT = 1
"""The exit status of ``compare``, ``metrics`` and ``experiment`` when a limit fails (``--limit``)."""

LIMIT_HELP = ("a limit on a figure, e.g. rel_error<=5%%, v_ss=1.56e-2+-10%%, diverged=no (repeatable): PASS/FAIL "
              "each, exit 1 when one fails (hilsplc.analysis.limits)")


def _window(text: str | None) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError("expected A:B in seconds, e.g. 20:60", option="--window") from None
    return a, b


FIGURE_FORMATS = ("png", "pdf", "svg")
"""``--format`` of the commands that draw (:data:`hilsplc.analysis.figure_kit.FORMATS`, not imported here)."""


def figure_args(parser: argparse.ArgumentParser, what: str = "the figures") -> None:
    """``--dpi`` and ``--format`` of a command that draws (``experiment``, ``plot``, ``sweep``)."""
    parser.add_argument("--dpi", type=_dpi, metavar="N", help=f"resolution of {what} in PNG (default 200)")
    parser.add_argument("--format", choices=FIGURE_FORMATS, dest="fmt", help=f"file format of {what} (default png)")


def _dpi(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected dots per inch, got {text!r}") from None
    if not 10 <= value <= 1200:
        raise argparse.ArgumentTypeError(f"must be 10 ... 1200, got {value}")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {text}")
    return value


def cmd_compare(args: argparse.Namespace) -> int:
    from hilsplc.analysis.compare import compare
    from hilsplc.analysis.runs import load_task_run

    if not args.tol > 0:
        raise UsageError(f"must be > 0, got {args.tol}", option="--tol")
    if not 0 < args.ref_fraction <= 1:
        raise UsageError(f"must be in (0, 1], got {args.ref_fraction}", option="--ref-fraction")
    from hilsplc.analysis.limits import check_all, check_keys, parse_limits, report, verdict
    limits = parse_limits(args.limit)
    hils, actual = load_task_run(args.hils_run, args.task), load_task_run(args.actual_run, args.task)
    result = compare(hils, actual, signal=args.signal, force=args.force, tol=args.tol,
                     ref_fraction=args.ref_fraction, window=_window(args.window))
    check_keys(limits, result.values(), "compare")
    verdicts = check_all(limits, result.values())
    for warning in result.warnings:  # not steady, zero velocity: said, and still a result (exit 0 without limits)
        log.warning("compare: %s", warning)
    if args.json:
        doc = result.as_dict()
        if limits:
            doc.update(limits=[v.as_dict() for v in verdicts], verdict=verdict(verdicts))
        print(json.dumps(doc, indent=2))
    else:
        print(result.table())
        if limits:
            print(report(verdicts))
    return EXIT_OK if verdict(verdicts) != "FAIL" else EXIT_LIMIT


def cmd_metrics(args: argparse.Namespace) -> int:
    from hilsplc.analysis.limits import check_all, check_keys, parse_limits, report, verdict
    from hilsplc.analysis.metrics import bar_metrics, metrics_table, station_bar, transient_metrics
    from hilsplc.analysis.runs import load_task_run
    limits = parse_limits(args.limit)
    rows: list[dict[str, object]] = []
    failed = False
    for path in args.run_dirs:
        run = load_task_run(path, args.task)
        row: dict[str, object] = {"run": str(path), **transient_metrics(run, args.signal, args.window)}
        if station_bar(run) is not None and "x" in run.columns:
            row.update(bar_metrics(run, args.signal))
        if limits:
            check_keys(limits, row, f"the metrics of {path}")
            verdicts = check_all(limits, row)
            row.update(limits=[v.as_dict() for v in verdicts], verdict=verdict(verdicts))
            row["_report"] = report(verdicts, f"limits of {path}")
            failed = failed or row["verdict"] == "FAIL"
        rows.append(row)
    reports = [str(r.pop("_report")) for r in rows if "_report" in r]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(metrics_table(rows))
        for text in reports:
            print(text)
    return EXIT_LIMIT if failed else EXIT_OK


def _lags_arg(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("expected TAU_SERVO,TAU_FORCE in seconds, e.g. 0.05,0.05") from None
    if a < 0 or b < 0:
        raise argparse.ArgumentTypeError("lags must be >= 0 s")
    return a, b


def cmd_stability(args: argparse.Namespace) -> int:
    from hilsplc.analysis import stability

    reg = command_registry(args.stop)
    station = load_command_station(args, reg)
    if args.no_lags:
        lags: stability.Lags | None | Literal["auto"] = None
    elif args.lags is not None:
        lags = stability.Lags(args.lags[0], args.lags[1], None)
    else:
        lags = "auto"
    rep = stability.report(station, run=args.run, dv_min=args.dv_min, window=_window(args.window),
                           lags=lags)
    if rep["cannot_estimate"] is not None:
        log.warning("stability: %s: cannot estimate c_s: %s", rep["cannot_estimate"]["source"],
                    rep["cannot_estimate"]["reason"])
    if args.json:
        print(json.dumps(rep, indent=2, default=str))
    else:
        print(stability.format_report(rep), end="")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from hilsplc.analysis.batch import Progress
    from hilsplc.analysis.sweep import axis_values, combinations, parse_vary, run_dir_name, sweep
    from hilsplc.analysis.sweep_plot import plot_sweep

    reg = command_registry(args.stop)
    axes = [parse_vary(v) for v in args.vary]
    combos = combinations(axes)
    # validate every value of every axis before anything runs (the other axes at their first value):
    # a bad value fails the whole sweep (exit 2); values that only conflict in combination (a check
    # across two keys) end as that combination's error row
    station = None
    for overrides in axis_values(axes):
        station = load_station(args.station, reg, list(args.set or ()) + list(overrides))
        build(station, VirtualClock())
    assert station is not None
    if not station.simulated:
        raise StationError("a sweep runs on the virtual clock: only stations whose devices are all simulated",
                           key="sweep")
    duration = args.duration if args.duration is not None else station.scan.duration
    if duration is None:
        raise UsageError("a sweep needs a duration (scan.duration or --duration)", option="--duration")
    if args.against:  # a damaged actual run fails the sweep before anything runs
        from hilsplc.analysis.runs import load_run
        load_run(args.against)
    if args.resume:
        if args.out and Path(args.out) != Path(args.resume):
            raise UsageError(f"--resume {args.resume} and --out {args.out} name two directories", option="--resume")
        out = Path(args.resume)
        if not (out / "sweep.json").is_file():
            raise UsageError(f"{out} is no sweep directory (it has no sweep.json)", option="--resume")
    else:
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        out = Path(args.out) if args.out else Path(station.record.dir) / f"sweep-{station.name}-{stamp}"
        if out.exists() and any(out.iterdir()):
            raise UsageError(f"sweep directory {out} exists and is not empty (--resume {out} goes on with "
                             "the sweep it holds)", option="--out")
    where = f" on the Dask cluster at {args.scheduler}" if args.scheduler else ""
    print(f"sweep {station.name!r}: {len(combos)} runs of {duration:g} s{where} -> {out}", file=sys.stderr)
    progress = Progress(len(combos), [run_dir_name(i, c) for i, c in enumerate(combos)])
    rows = sweep(args.station, axes, overrides=args.set or (), duration=duration, out=out,
                 against=args.against, signal=args.signal, jobs=args.jobs, should_stop=lambda: args.stop.requested,
                 on_done=progress, resume=bool(args.resume), scheduler=args.scheduler)
    keys = [a.key for a in axes]
    head = keys + ["ended", "steady_mean", "v_ss(last 10 s)", "diverged"] + (["relative_error"] if args.against else [])
    print("  ".join(f"{h:>16s}" for h in head))
    for row in rows:
        cells = [str(row.get(k, "")) for k in keys] + [str(row.get("ended", ""))]
        for key in ("steady_mean", "steady_velocity"):
            mean = row.get(key)
            cells.append(f"{mean:.4e}" if isinstance(mean, float) else "-")
        flag = row.get("diverged")
        cells.append("DIVERGED" if flag is True else "no" if flag is False else "-")
        if args.against:
            err = row.get("relative_error")
            cells.append(f"{err * 100:.2f} %" if isinstance(err, float) else "-")
        print("  ".join(f"{c:>16s}" for c in cells))
    print(f"table: {out / 'sweep.csv'}")
    plots = plot_sweep(out, axes, rows, against=bool(args.against), station=station, dpi=args.dpi, fmt=args.fmt)
    if isinstance(plots, str):
        print(f"hilsplc: warning: {plots}", file=sys.stderr)
    else:
        print(f"plots: {', '.join(str(p) for p in plots)}")
    return EXIT_OK


def cmd_experiment(args: argparse.Namespace) -> int:
    from hilsplc.analysis.experiments.catalog import select
    from hilsplc.analysis.experiments.runner import run_experiments
    from hilsplc.analysis.figure_kit import matplotlib_missing
    from hilsplc.analysis.limits import parse_limits
    select(args.experiment)
    limits = parse_limits(args.limit)
    overrides = list(args.set or ())
    if args.soil:
        overrides += soil_overrides(args.experiment, args.soil)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path(args.out) if args.out else Path("runs") / f"{args.experiment}-{stamp}"
    missing = None if args.no_figures else matplotlib_missing()
    if missing:  # the tables are still run, printed and written
        log.error("experiment: %s; the tables are written without them", missing)
    print(f"experiment {args.experiment} -> {out}", file=sys.stderr)
    outcome = run_experiments(args.experiment, out, overrides=overrides, workers=args.jobs,
                              should_stop=lambda: args.stop.requested, figures=not args.no_figures and not missing,
                              dpi=args.dpi, fmt=args.fmt, limits=limits, paper_limits=not args.no_paper_limits)
    for table in outcome.tables.values():
        print(table.as_text())
        print()
    judged = [r.get("verdict") for t in outcome.tables.values() for r in t.rows]
    for name, directory in outcome.dirs.items():
        figures = outcome.figures.get(name) or []
        print(f"{name}: tables {directory / outcome.tables[name].name}.txt (.json, .csv)")
        if figures:
            print(f"{name}: figures in {directory}: {', '.join(p.name for p in figures)}")
    for error in outcome.figure_errors:
        log.error("experiment: %s", error)
    if "FAIL" in judged:
        print(f"verdict: FAIL ({judged.count('FAIL')} of {judged.count('FAIL') + judged.count('PASS')} rows failed "
              "a limit)")
    elif "PASS" in judged:
        print(f"verdict: PASS ({judged.count('PASS')} rows)")
    return 1 if missing or outcome.figure_errors or "FAIL" in judged else EXIT_OK


SOIL_EXPERIMENTS = ("exp1", "exp2", "exp4")


def soil_overrides(experiment: str, ref: str) -> list[str]:
    """``experiment --soil REF``: every testbed on that soil (a path: from the working folder), and at the
    soil file's ``testbed_W`` when it has one."""
    from hilsplc.sim.soil_file import is_soil_name, read_soil_file, soil_path
    if experiment not in SOIL_EXPERIMENTS:
        raise UsageError(f"--soil applies to {', '.join(SOIL_EXPERIMENTS)} (exp3's bar model and the rover's "
                         "wheels have their own load and soil: set them with --set)", option="--soil")
    path = soil_path(ref, Path.cwd())
    doc = read_soil_file(path)
    sets = [f"devices.testbed.soil={ref if is_soil_name(ref) else path.resolve()}"]
    if doc.get("testbed_W") is not None:
        sets.append(f"devices.testbed.W={float(doc['testbed_W'])}")
    return sets


def cmd_plot(args: argparse.Namespace) -> int:
    from hilsplc.analysis.figure_kit import matplotlib_missing
    from hilsplc.analysis.plot import plot, read_runs

    signals = [s.strip() for s in args.signal.split(",") if s.strip()]
    runs = read_runs(args.run_dirs, args.task)
    out = Path(args.output) if args.output else Path(f"plot-{runs[0].path.resolve().name}.{args.fmt or 'png'}")
    if args.fmt and out.suffix.lstrip(".").lower() != args.fmt:
        raise UsageError(f"{out} is no .{args.fmt} file: give -o FILE.{args.fmt} or leave out --format",
                         option="--format")
    missing = matplotlib_missing()
    if missing:
        log.error("plot: %s", missing)
        return 1
    print(plot(args.run_dirs, signals, out, task=args.task, dpi=args.dpi))
    return EXIT_OK


TASK_HELP = "of a multi-task run, the table of this task (default: the default task's, scan.csv)"


def add_parsers(sub: Any) -> None:
    """Add the analysis commands (module docstring) to the subparsers ``sub`` of ``hilsplc``."""
    cp = sub.add_parser("compare", help="the rows of the paper's Table 2 for a HILS run and an actual run")
    cp.add_argument("hils_run")
    cp.add_argument("actual_run")
    cp.add_argument("--signal", default="v", help="velocity signal (default v)")
    cp.add_argument("--force", default="F_hat", help="force signal for the t = dt row (default F_hat)")
    cp.add_argument("--tol", type=float, default=0.1, help="steady band, relative (default 0.1)")
    cp.add_argument("--ref-fraction", type=float, default=0.2,
                    help="fraction of the run at its end that gives the steady reference (default 0.2)")
    cp.add_argument("--window", metavar="A:B", help="use this steady window [s] for both runs")
    cp.add_argument("--json", action="store_true")
    cp.add_argument("--limit", action="append", metavar="LIMIT", help=LIMIT_HELP)
    cp.add_argument("--task", metavar="NAME", help=TASK_HELP)
    cp.set_defaults(fn=cmd_compare)

    mt = sub.add_parser("metrics", help="steady velocity, overshoot, settling, sinkage, the bar's dip and surge")
    mt.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    mt.add_argument("--signal", default="v", help="velocity signal (default v)")
    mt.add_argument("--window", type=_seconds, default=10.0, metavar="S",
                    help="steady velocity and final sinkage: the mean over the last S seconds (default 10)")
    mt.add_argument("--json", action="store_true")
    mt.add_argument("--limit", action="append", metavar="LIMIT", help=LIMIT_HELP)
    mt.add_argument("--task", metavar="NAME", help=TASK_HELP)
    mt.set_defaults(fn=cmd_metrics)

    sb = sub.add_parser("stability", help="poles and stable ranges of the loop for every damping form")
    station_args(sb)
    sb.add_argument("--run", metavar="DIR", help="estimate the soil's velocity stiffness from this recorded run "
                    "(needed for a station that is not simulated)")
    sb.add_argument("--dv-min", type=float, default=0.0, metavar="M_PER_S",
                    help="with --run: use only scan pairs with |dv| above this (default 0: every dv != 0)")
    sb.add_argument("--window", metavar="A:B", help="with --run: use only the scans in this time window [s]")
    lg = sb.add_mutually_exclusive_group()
    lg.add_argument("--no-lags", action="store_true", help="omit the extension with the testbed's lags")
    lg.add_argument("--lags", type=_lags_arg, metavar="TAU_SERVO,TAU_FORCE",
                    help="servo and force lags [s] for the extension (default: the sim.testbed's)")
    sb.add_argument("--json", action="store_true")
    sb.set_defaults(fn=cmd_stability)

    sw = sub.add_parser("sweep", help="run a simulated station for every combination of varied values")
    station_args(sw)
    sw.add_argument("--vary", action="append", required=True, metavar="KEY=V1,V2,...|KEY=START:STOP:STEP",
                    help="a dotted key and its values, a list or a grid with an optional unit ('5:15:5 deg/s'); "
                    "repeatable: the runs are the cartesian product")
    sw.add_argument("--duration", type=float, metavar="SECONDS")
    sw.add_argument("--out", metavar="DIR", help="sweep directory (default RECORD_DIR/sweep-NAME-TIMESTAMP)")
    sw.add_argument("--against", metavar="ACTUAL_RUN", help="compare every run with this run (Table 2 rows)")
    sw.add_argument("--signal", default="v", help="velocity signal (default v)")
    sw.add_argument("--jobs", type=int, help="parallel runs (default: the number of CPUs)")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on the Dask cluster of this scheduler (tcp://host:8786; docs/sweeps.md)")
    sw.add_argument("--resume", metavar="DIR", help="go on with the sweep in DIR: finished points are not rerun")
    figure_args(sw, "the plots")
    sw.set_defaults(fn=cmd_sweep)

    ex = sub.add_parser("experiment", help="run one of the paper's experiments (HILS and actual) or the rover's: "
                                           "tables, figures")
    ex.add_argument("experiment", choices=("exp1", "exp2", "exp3", "exp4", "rover", "all"))
    ex.add_argument("--out", metavar="DIR", help="report directory (default runs/EXPERIMENT-TIMESTAMP)")
    ex.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a value in every station of the experiment (repeatable), e.g. scan.duration=20")
    ex.add_argument("--soil", metavar="SOIL",
                    help="every testbed on this soil (a name of hilsplc's soils, e.g. paper-fit, or a soil file), at "
                         "its testbed_W if it gives one; exp1, exp2, exp4 (docs/calibration.md)")
    ex.add_argument("--jobs", type=int, help="parallel runs (default: the number of CPUs)")
    ex.add_argument("--no-figures", action="store_true", help="tables only")
    ex.add_argument("--limit", action="append", metavar="LIMIT",
                    help="a limit on every HILS row of the tables, besides the paper's bands, e.g. rel_error<=1%%, "
                         "diverged=no (repeatable): PASS/FAIL per row, exit 1 when one fails")
    ex.add_argument("--no-paper-limits", action="store_true",
                    help="judge the rows by --limit only, not by the paper's bands (docs/experiments.md)")
    figure_args(ex)
    ex.set_defaults(fn=cmd_experiment)

    pt = sub.add_parser("plot", help="draw signals of run directories over time, runs overlaid (PNG, PDF, SVG)")
    pt.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    pt.add_argument("--signal", default="v", metavar="NAME,...", help="signals, one panel each (default v)")
    pt.add_argument("--task", metavar="NAME", help=TASK_HELP)
    pt.add_argument("-o", "--output", metavar="FILE.png",
                    help="the figure to write, its format by its suffix (default plot-RUN.png, or .FORMAT)")
    figure_args(pt, "the figure")
    pt.set_defaults(fn=cmd_plot)

    rp = sub.add_parser("replay", help="re-run the blocks of a recorded run on its recorded device inputs")
    rp.add_argument("run_dir", help="run directory (with scan.csv, summary.json, station.yaml)")
    rp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a block's value (repeatable), e.g. blocks.dynamics.d=0.992")
    rp.add_argument("--out", metavar="DIR", help="replay directory (default: RUN_DIR/replay-TIMESTAMP)")
    rp.set_defaults(fn=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from hilsplc.analysis.replay import NotReplayable, differences, replay

    if args.out is not None and Path(args.out).exists() and any(Path(args.out).iterdir()):
        raise NotReplayable(f"--out: run directory {args.out} exists and is not empty")
    code, out, s = replay(Path(args.run_dir), args.set or (), Path(args.out) if args.out else None,
                          command_registry(args.stop, lazy=False))  # the replay takes the blocks of every plugin
    changed = ", ".join(f"{k} {d['rows']} rows (max |diff| {d['max_abs']:.3g})"
                        for k, d in differences(s).items() if d["rows"]) or "none"
    print(f"{s['station']}: replay of {args.run_dir}: {s['scans']} of {s['replay']['rows_recorded']} rows; "
          f"{s['reason'] if s['fault'] else 'ran every row'}")
    print(f"  block outputs that differ from the recording: {changed}")
    print(f"  record: {out}")
    return code
