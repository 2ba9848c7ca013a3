"""Write docs/experiments.md and docs/experiments/*.png from fresh runs of ``hilsplc experiment all``.

    python tools/make_experiments_doc.py          # about 15 s; rewrites the doc and its figures

Every number in the doc comes from these runs: the tables are the experiment's own tables
(:mod:`hilsplc.analysis.experiments`), and the discussion is templates around the measured
numbers, whose verdicts ("smaller", "within ...") are computed here, so a rerun keeps it true.
The doc carries a digest of what it was generated from (:func:`digest`: the station files the
experiments run, the simulated testbed, the blocks, the analysis that computes the tables, this
script); ``tests/test_experiment.py`` checks it against the current files and checks Table 2
against a fresh run of Experiment 1.
"""
from __future__ import annotations

import hashlib
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hilsplc.analysis.experiments import run_experiments  # noqa: E402
from hilsplc.analysis.experiments.catalog import EXPERIMENTS, PAPER, STATIONS  # noqa: E402
from hilsplc.analysis.experiments.runner import Outcome  # noqa: E402
from hilsplc.analysis.experiments.tables import Table, cell  # noqa: E402

DOC = ROOT / "docs" / "experiments.md"
FIGURES = ROOT / "docs" / "experiments"
PHYSICS = ROOT / "docs" / "experiments-physics.md"


def sources() -> list[Path]:
    """The files the doc's numbers depend on, in a fixed order."""
    stations = sorted({STATIONS / r.station for e in EXPERIMENTS.values() for r in e.runs})
    code = sorted((ROOT / "hilsplc" / "sim").glob("*.py")) + sorted((ROOT / "hilsplc" / "blocks").glob("*.py"))
    code += sorted((ROOT / "hilsplc" / "analysis" / "experiments").glob("*.py"))
    code += [ROOT / "hilsplc" / "analysis" / f"{m}.py" for m in ("runs", "compare", "metrics")]
    code += [ROOT / "hilsplc" / "cli" / "analysis_commands.py"] + sorted((ROOT / "soils").glob("*.yaml"))
    return stations + code + [Path(__file__).resolve()]


def digest() -> str:
    """sha256 over the relative path and the bytes of every file of :func:`sources`."""
    h = hashlib.sha256()
    for path in sources():
        h.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def markdown_table(table: Table) -> list[str]:
    """The table's rows as a Markdown table, cells formatted as in the text table."""
    heads = [h or "quantity" for _, h, _ in table.columns]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    lines += ["| " + " | ".join(cell(r.get(k), f) for k, _, f in table.columns) + " |" for r in table.rows]
    return lines


def pct(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x * 100:.{digits}f} %"


def sci(x: float | None) -> str:
    return "-" if x is None else f"{x:.3e}"


def _exp1(t: Table) -> list[str]:
    v, err, f = t.rows[0], t.rows[1], t.rows[2]
    close = abs(v["hils"] - v["actual"]) / abs(v["actual"])
    return [
        f"Agrees: the HILS reaches the self-propelled run's steady velocity ({sci(v['hils'])} against "
        f"{sci(v['actual'])} m/s, {pct(close, 3)} apart; the paper {v['paper_hils']:.3g} against "
        f"{v['paper_actual']:.3g}), and the driving force at the first scan is far larger in the HILS than in the "
        f"actual run ({f['hils']:.2f} N against {f['actual']:.2f} N; the paper {f['paper_hils']:.2f} N against "
        f"{f['paper_actual']:.2f} N): the HILS starts the carriage from rest while the wheel turns, so the wheel "
        "slips fully for the first scans, and the damping (d = 0.994) makes the computed velocity catch up over "
        "seconds.",
        f"Differs: the average relative error is {pct(err['hils'])} against the paper's "
        f"{pct(err['paper_hils'])}. The simulated testbed has none of the rig's unmodelled effects (soil "
        "heterogeneity, sensor drift, the ball screw's own dynamics beyond one servo lag), so both runs settle on "
        "the same drawbar-pull balance DP = F_D. The actual run's force at dt is "
        f"{'above' if f['actual'] > f['paper_actual'] else 'below'} the paper's: the simulated free carriage "
        "reaches its steady slip within the first scans, so its first measured force is already near F_D = 4.33 N.",
    ]


def _exp2(t: Table) -> list[str]:
    done = [r for r in t.rows if r["hils_ended"] == "duration"]
    pulled = [r for r in done if isinstance(r["v_ss_actual"], float) and r["v_ss_actual"] > 0]
    others = [r for r in t.rows if r not in pulled]
    out = []
    if pulled:
        worst = max(abs(r["v_ss_difference"]) for r in pulled if r["v_ss_difference"] is not None)
        out.append(
            f"Agrees: for the loads the simulated wheel pulls ({', '.join(r['load'] for r in pulled)} N) the HILS "
            f"steady velocity is within {pct(worst, 3)} of the self-propelled run's, as the paper reports.")
        for r in pulled:
            if r["diverged_hils"]:
                out.append(
                    f"At {r['load']} N the steady velocity is small ({sci(r['v_ss_hils'])} m/s) and the HILS start "
                    f"overshoots it by {pct(r['overshoot_hils'], 0)}, which the table's `diverged` flag "
                    "(max |v| > 3 |v_ss|) counts as diverged; the run settles nonetheless (the standard deviation of "
                    f"its velocity over the last 10 s is {sci(r['sd_hils'])} m/s).")
    stalled = [r for r in others if r["v_ss_actual"] == 0.0]
    faulted = [r for r in others if r["hils_ended"].startswith("fault")]
    if stalled:
        out.append(
            f"Differs: with {', '.join(r['load'] for r in stalled)} N the simulated wheel (W = 60 N, 24.9 N of drawbar "
            "pull at full slip) cannot pull the load, and the self-propelled carriage stalls at its start "
            "(steady velocity 0 m/s).")
    if faulted:
        oscillates = all("oscillates" in (r["hils_reason"] or "") for r in faulted)
        times = [float(r["hils_ended"].split(" at ")[1].rstrip(" s")) for r in faulted]
        out.append(
            f"The HILS cannot stall: Eq. 1 subtracts a constant F_D whatever the direction of motion, so at "
            f"{', '.join(r['load'] for r in faulted)} N its computed velocity turns backwards, "
            + ("chatters around the spring's attach point, and the divergence guard ends the run for the "
               "oscillation" if oscillates else "and the run ends by a fault")
            + f" after {min(times):.1f} to {max(times):.1f} s (exit 3, safe outputs; the guard's reason is in "
            "`loads.json`). That is the simulation's form of the paper's vibration under 28.4 N and 46.1 N, and a "
            "limit of the paper's model (no static friction in Eq. 1), not of the rig.")
    both = [r for r in t.rows if r["sinkage_hils"] is not None and r["sinkage_actual"] is not None]
    if both:
        sink = [r["sinkage_hils"] - r["sinkage_actual"] for r in both]
        out.append(
            "Differs: the paper finds the HILS sinkage smaller than the actual one; here, where both runs finished, "
            f"the final sinkages agree within {max(abs(x) for x in sink):.3f} mm. The paper "
            "explains its difference by the spring's moment on the moving frame raising F_D, which the simulated "
            "testbed does not model.")
    return out


def _compared(ours: float | None, theirs: float | None) -> str:
    if ours is None or theirs is None:
        return "not comparable"
    return "smaller" if ours < theirs else "larger" if ours > theirs else "the same"


def _exp3(t: Table) -> list[str]:
    out, words = [], []
    for condition in ("surface", "half-buried"):
        h, a = (next(r for r in t.rows if r["condition"] == condition and r["role"] == role)
                for role in ("HILS", "actual"))
        dip = _compared(h["dip_relative"], a["dip_relative"])
        surge = _compared(h["surge_relative"], a["surge_relative"])
        words += [dip, surge]
        out.append(
            f"{condition}: the velocity drops on contact and rises sliding off in both runs; relative to the velocity "
            f"before the bar the HILS dip is {dip} than the actual one ({pct(h['dip_relative'], 1)} against "
            f"{pct(a['dip_relative'], 1)}) and its surge is {surge} ({pct(h['surge_relative'], 1)} against "
            f"{pct(a['surge_relative'], 1)}).")
    explanation = ("the damping of the dynamics (d = 0.994) spreads a sudden resistance over many scans, so the "
                   "computed velocity cannot follow a force that acts for less than a few sampling intervals")
    if all(w == "smaller" for w in words):
        out.append(f"Agrees: the HILS shows smaller spikes than the actual run, as in the paper: {explanation}.")
    else:
        out.append(f"Agrees in part: the HILS spikes are smaller except where said above, so the paper's 'no large "
                   f"spikes' holds for those only. The paper's reason for them: {explanation}.")
    return out


def _exp4(t: Table) -> list[str]:
    out = []
    for w in (5.0, 15.0):
        rows = [r for r in t.rows if r["omega"] == w and r["role"] == "hils"]
        spread = max(abs(r["v_ss_difference"]) for r in rows)
        first, last = rows[0], rows[-1]
        out.append(
            f"{w:g} deg/s: the steady velocity (mean over the last 10 s) is within {pct(spread, 3)} of the "
            "self-propelled run's for every d; a larger d settles later (2 % settling time "
            f"{first['settling_time']:.1f} s "
            f"at d = {first['d']:.3f} to {last['settling_time']:.1f} s at {last['d']:.3f}) with less overshoot "
            f"({pct(first['overshoot'])} to {pct(last['overshoot'])}).")
    w5 = [r for r in t.rows if r["omega"] == 5.0 and r["role"] == "hils"]
    falls = all(b["overshoot"] <= a["overshoot"] for a, b in zip(w5, w5[1:]))
    out += [
        "Agrees: at 5 deg/s the HILS equals the actual run at steady state"
        + (", and the overshoot falls as d rises, as the paper reports; but it is at most "
           f"{pct(max(r['overshoot'] for r in w5))}"
           if falls else "; the overshoot does not fall with d everywhere") + "."
        + (f" [{PHYSICS.name}]({PHYSICS.name}) shows where these come from with the shipped testbed and that a lag "
           "of about half a second in the loop gives an overshoot of the paper's kind." if PHYSICS.exists() else ""),
        "Differs: the paper's steady velocity at 15 deg/s varies with d; here it does not. In the effective-mass "
        "form the computed velocity stops changing only where F_hat = F_D, whatever d, so d sets how fast the loop "
        "settles, not where. The paper puts its variation down to d being far above critical damping; in the "
        "simulation a d far above critical only slows the settling, so the variation must come from something "
        "of the rig that the simulated testbed does not have, and which, the simulation cannot tell.",
    ]
    slower = all(r2["settling_time"] > r1["settling_time"] for r1, r2 in zip(t.rows, t.rows[1:])
                 if r1["role"] == r2["role"] == "hils" and r1["omega"] == r2["omega"])
    if slower:
        out.append("Differs: the paper adds that with a larger d the velocity 'converges quickly'; here every "
                   "larger d settles later: the damping slows the response.")
    return out


DISCUSSION = {"exp1": _exp1, "exp2": _exp2, "exp3": _exp3, "exp4": _exp4}


FITTED = ("exp1", "exp2")
"""The experiments also run on the paper-fit soil (``hilsplc experiment EXP --soil paper-fit``)."""


def _paper_fit(tables: Mapping[str, Table]) -> list[str]:
    """The section on the paper-fit soil: its tables beside the default's, and what they show."""
    import yaml
    doc = yaml.safe_load((ROOT / "soils" / "paper-fit.yaml").read_text())
    soil, W = doc["soil"], doc["testbed_W"]
    v = tables["exp1"].rows[0]
    off = abs(v["hils"] - v["paper_actual"]) / v["paper_actual"]
    rows = tables["exp2"].rows
    travel = [r for r in rows if r["hils_ended"] == "duration" and isinstance(r["v_ss_hils"], float)
              and r["v_ss_hils"] > 0 and isinstance(r["v_ss_actual"], float) and r["v_ss_actual"] > 0]
    falling = all(a["v_ss_hils"] > b["v_ss_hils"] for a, b in zip(rows, rows[1:]))
    pull, F_D = _full_slip_pull(60.0), 4.33  # F_D: the paper's Table 1
    heavy = [r["load"] for r in rows if float(r["load"]) + F_D > pull]
    lines = ["", "## The paper-fit soil beside the default", "",
             f"`soils/paper-fit.yaml` (`docs/calibration.md`): `phi` {soil['phi']:.2f} deg and `K` {soil['K']:.4f} m "
             "fitted by `hilsplc calibrate` to the paper's Exp. 1 velocity and to Exp. 2's travel under its largest "
             f"load, with the testbed at W = {W:g} N (the paper gives no load; every other parameter is Toyoura "
             "sand's). The default soil's tables above stay as they are. `hilsplc experiment exp1 --soil paper-fit`:",
             ""]
    lines += markdown_table(tables["exp1"])
    lines += ["", "`hilsplc experiment exp2 --soil paper-fit`:", ""]
    lines += markdown_table(tables["exp2"])
    lines += ["", f"Exp. 1: the HILS steady velocity is {sci(v['hils'])} m/s, {pct(off)} from the paper's "
              f"{v['paper_actual']:.3g} m/s (target: within 5 %). Exp. 2: the wheel travels under "
              f"{len(travel)} of the {len(rows)} loads (HILS and self-propelled, steady velocity above 0, run to its "
              f"duration){'' if len(travel) < len(rows) else ', every one, as in the paper'}; the steady velocity "
              f"{'falls' if falling else 'does not fall'} with the load, from {sci(rows[0]['v_ss_hils'])} to "
              f"{sci(rows[-1]['v_ss_hils'])} m/s. The default soil pulls at most {pull:.1f} N at W = 60 N (at full "
              f"slip), less than the loads {', '.join(heavy)} N with the guide's friction ({F_D} N)."]
    flagged = [r for r in travel if r["diverged_hils"]]
    if flagged:
        lines += ["", "The divergence flag marks the HILS run under " + ", ".join(f"{r['load']} N" for r in flagged)
                  + " although it runs to its duration with a steady-state standard deviation of "
                  + ", ".join(f"{r['sd_hils']:.2e} m/s" for r in flagged) + ": the flag compares the first scans' "
                  "transient with three times a steady velocity this small (its definition is the open issue "
                  "\"Results a reviewer accepts\")."]
    return lines


def _full_slip_pull(W: float) -> float:
    """The default soil's drawbar pull at full slip under ``W`` [N] (the Exp. 1 wheel, r = b = 0.10 m)."""
    from hilsplc.sim.soil import SoilParams, WheelGeometry
    from hilsplc.sim.terramechanics import steady_state
    return float(steady_state(WheelGeometry(0.10, 0.10), SoilParams(), 1.0, W)[1])


def render(outcome: Outcome, figures: Mapping[str, Sequence[str]], stamp: str,
           fitted: Mapping[str, Table] | None = None) -> str:
    """The whole doc from an outcome of ``experiment all`` (figures: per experiment, paths relative to docs/)."""
    lines = ["# The paper's experiments on the simulated testbed", "",
             "<!-- generated by tools/make_experiments_doc.py from fresh runs: do not edit by hand -->",
             f"<!-- sources digest: {stamp} -->", "",
             "Generated by `python tools/make_experiments_doc.py`, which runs `hilsplc experiment all` (every "
             "station of `stations/sim-exp*.yaml`, 60 s each on the virtual clock) and writes this page and its "
             "figures. Every number below comes from those runs; the paper's numbers and statements stand beside "
             "them. Solid lines are HILS runs, dashed lines self-propelled (actual) runs."]
    if PHYSICS.exists():
        lines += ["", "The testbed physics behind these results (Exp. 4's transients, the slack spring): "
                  f"[{PHYSICS.name}]({PHYSICS.name})."]
    for name, exp in EXPERIMENTS.items():
        table = outcome.tables[name]
        lines += ["", f"## {exp.title}", "", f"Paper: {PAPER[name]['statement']}.", ""]
        lines += markdown_table(table)
        lines += [""] + [f"![{exp.title}: {Path(p).stem}]({p})" for p in figures.get(name, ())]
        lines += [""] + "\n\n".join(DISCUSSION[name](table)).splitlines()
    if fitted:
        lines += _paper_fit(fitted)
    return "\n".join(lines) + "\n"


def generate(work: Path) -> str:
    """Run every experiment into ``work``, copy the figures to docs/experiments/, return the doc's text."""
    outcome = run_experiments("all", work / "report")
    FIGURES.mkdir(parents=True, exist_ok=True)
    for old in FIGURES.glob("*.png"):
        old.unlink()
    rel: dict[str, list[str]] = {}
    for name, paths in outcome.figures.items():
        for p in paths:
            target = FIGURES / f"{name}-{p.name}"
            shutil.copyfile(p, target)
            rel.setdefault(name, []).append(target.relative_to(DOC.parent).as_posix())
    broken = [f"{e} {k}: {r.get('reason')}" for e, rows in outcome.rows.items() for k, r in rows.items()
              if r.get("ended") in ("error", "not run")]
    if broken or any(len(rows) != len(EXPERIMENTS[e].runs) for e, rows in outcome.rows.items()):
        raise SystemExit(f"not every run has a record: {broken}; the doc is not written")
    from hilsplc.cli.analysis_commands import soil_overrides
    fitted = {e: run_experiments(e, work / f"paper-fit-{e}", overrides=soil_overrides(e, "paper-fit"),
                                 figures=False).tables[e] for e in FITTED}
    return render(outcome, rel, digest(), fitted)


def main(argv: Sequence[str] | None = None) -> int:
    with tempfile.TemporaryDirectory(prefix="hilsplc-experiments-") as tmp:
        text = generate(Path(tmp))
    DOC.write_text(text)
    print(f"wrote {DOC.relative_to(ROOT)} and {len(list(FIGURES.glob('*.png')))} figures in "
          f"{FIGURES.relative_to(ROOT)}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())

