"""Figures fit for a paper: every figure the commands make keeps its texts inside the canvas and no smaller
than 8 pt; one style (actual runs black dashed, a faulted run marked where it ended); units as in the
tables; sweep axes named by the parameter; ``--format`` and ``--dpi`` of experiment, plot and sweep."""
from __future__ import annotations

import json

import pytest
from conftest import ROOT

from hilsplc.analysis import figure_kit
from hilsplc.analysis.experiments import figures
from hilsplc.analysis.experiments.catalog import lookup
from hilsplc.analysis.experiments.runner import run_experiments
from hilsplc.analysis.plot import figure as plot_figure
from hilsplc.analysis.plot import read_runs
from hilsplc.analysis.sweep import parse_vary
from hilsplc.analysis.sweep_plot import parameter_label, sweep_figures
from hilsplc.cli import main

SMALLEST = 8.0  # pt: tick labels and legends at a paper's column width
PAPER = [("exp1", k) for k in lookup("exp1").figures] + [("exp2", k) for k in lookup("exp2").figures] \
    + [("exp3", k) for k in lookup("exp3").figures] + [("exp4", k) for k in lookup("exp4").figures]
ROVER = [("rover", k) for k in lookup("rover").figures]


def _hidden_ticklabels(fig) -> set[int]:
    """The tick labels of ticks outside their axis' view: matplotlib keeps but does not draw them."""
    hidden = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            slack = 1e-9 * ((hi - lo) or 1.0)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - slack <= tick.get_loc() <= hi + slack:
                    hidden.update({id(tick.label1), id(tick.label2)})
    return hidden


def layout_problems(fig) -> list[str]:
    """Every visible text (titles, axis and tick labels, legends) drawn outside the canvas or under 8 pt."""
    from matplotlib.text import Text
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    hidden = _hidden_ticklabels(fig)
    box, bad = fig.bbox, []
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip() or id(t) in hidden:
            continue
        if t.axes is not None and not t.axes.get_visible():
            continue
        ext = t.get_window_extent(renderer)
        if ext.x0 < box.x0 - 1 or ext.y0 < box.y0 - 1 or ext.x1 > box.x1 + 1 or ext.y1 > box.y1 + 1:
            bad.append(f"{t.get_text()!r} at {[round(v) for v in ext.extents]} outside the canvas "
                       f"{box.width:.0f} x {box.height:.0f} px")
        if t.get_fontsize() < SMALLEST:
            bad.append(f"{t.get_text()!r} at {t.get_fontsize()} pt")
    for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]:
        if not leg.get_texts():
            bad.append("an empty legend")
    return bad


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """Short runs of the paper's four experiments (exp2's heavy loads still fault) and of the rover's."""
    base = tmp_path_factory.mktemp("layout")
    paper = run_experiments("all", base / "all", overrides=("scan.duration=6",), workers=2, figures=False)
    rover = run_experiments("rover", base / "rover", overrides=("scan.duration=12",), workers=2, figures=False)
    return {**{n: (paper.dirs[n], paper.rows[n]) for n in paper.dirs}, "rover": (rover.dirs["rover"],
                                                                                rover.rows["rover"])}


def _figure(reports, name, kind):
    exp = lookup(name)
    out, rows = reports[name]
    series = figures.series_of(exp, out, rows)
    return figure_kit.finish(figures.KINDS[kind](series, f"{exp.title}: {figures.TITLES[kind]}")), series


@pytest.mark.slow
@pytest.mark.parametrize("name, kind", PAPER + ROVER, ids=[f"{n}-{k}" for n, k in PAPER + ROVER])
def test_every_experiment_figure_keeps_its_texts_inside_the_canvas(reports, name, kind):
    fig, _ = _figure(reports, name, kind)
    assert layout_problems(fig) == []
    assert fig.get_figwidth() <= 10.0  # a page's width (the Exp. 4 grid of 5 speeds by d: at most 10 in)


@pytest.mark.slow
def test_the_exp1_force_title_is_whole(reports):
    fig, _ = _figure(reports, "exp1", "force")
    assert fig.get_suptitle().replace("\n", " ") == "Experiment 1: normal travel at 10 deg/s: traction force"
    assert fig.get_figwidth() == figure_kit.COLUMN  # one panel: a column wide


@pytest.mark.slow
def test_actual_runs_black_dashed_and_a_faulted_run_marked_where_it_ended(reports):
    fig, series = _figure(reports, "exp2", "slip_sinkage")
    faulted = [s for s in series if s.ended == "fault"]
    assert faulted, "exp2's heavy loads fault (the marker is drawn for them)"
    labels = [t.get_text().replace("\n", " ") for t in fig.legends[0].get_texts()]
    for s in faulted:
        assert f"{s.label} (fault at {s.run.t[-1]:.1f} s)" in labels
    for ax in fig.axes:
        lines = ax.get_lines()
        dashed = [line for line in lines if line.get_linestyle() == "--"]
        assert len(dashed) == sum(s.role == "actual" for s in series)
        assert all(line.get_color() == "k" for line in dashed)
        marks = [line for line in lines if line.get_marker() == "x"]
        assert len(marks) == len(faulted)
        for s, mark in zip(faulted, marks):
            assert list(mark.get_xdata()) == [s.run.t[-1]]
    sink = fig.axes[1]
    assert sink.get_ylabel() == "sinkage [mm]"
    assert 10 < max(max(line.get_ydata()) for line in sink.get_lines()) < 100  # mm, as the tables give it


@pytest.mark.slow
def test_the_velocity_figures_draw_actual_runs_black_dashed_everywhere(reports):
    for name in ("exp1", "exp3", "rover"):
        fig, series = _figure(reports, name, "velocity" if name != "exp3" else "bar")
        for line in (ln for ax in fig.axes for ln in ax.get_lines() if ln.get_linestyle() == "--"):
            assert line.get_color() == "k", name


@pytest.mark.slow
def test_the_plot_figure_fits_with_long_labels(reports, tmp_path):
    out, _ = reports["exp1"]
    twin = tmp_path / "a-rather-long-directory-name-for-a-run" / "hils"
    twin.mkdir(parents=True)
    (twin / "scan.csv").write_text((out / "hils" / "scan.csv").read_text())
    fig = plot_figure(read_runs([out / "hils", out / "actual", twin]), ["v", "F_hat", "sinkage"])
    assert layout_problems(fig) == []
    assert fig.get_figwidth() == figure_kit.COLUMN


def _sweep_rows():
    axes = [parse_vary("blocks.dynamics.d=0.990,0.994,0.998"), parse_vary("blocks.command.omega=5,15")]
    rows = [{"blocks.dynamics.d": d, "blocks.command.omega": w, "steady_velocity": 0.01 * k, "overshoot": 0.1 * k,
             "settling_time": 2.0 + k, "max_abs_v": 0.02 * k, "relative_error": 0.05 * k, "diverged": k == 5}
            for k, (d, w) in enumerate((d, w) for w in ("5", "15") for d in ("0.990", "0.994", "0.998"))]
    return axes, rows


def test_sweep_axes_are_named_by_the_parameter_and_its_unit(registry):
    from hilsplc.station.spec import load_station
    station = load_station(ROOT / "stations/sim-exp4-hils-w5.yaml", registry, [])
    assert parameter_label("blocks.dynamics.d", station) == "damping coefficient d [-]"
    assert parameter_label("blocks.dynamics.m", station) == "mass of the moving frame m [kg]"
    assert parameter_label("blocks.dynamics.d") == "d"  # without the station: the key's last segment
    assert parameter_label("scan.duration", station) == "duration"
    assert parameter_label("blocks.dynamics.form", station) == "form"  # a choice: its name


def test_sweep_figures_fit_and_say_what_they_plot(registry):
    from hilsplc.station.spec import load_station
    station = load_station(ROOT / "stations/sim-exp4-hils-w5.yaml", registry, [])
    axes, rows = _sweep_rows()
    drawn = dict(sweep_figures(axes, rows, against=True, station=station))
    assert list(drawn) == ["steady_velocity", "relative_error", "overshoot", "settling_time", "max_abs_v"]
    for metric, fig in drawn.items():
        assert layout_problems(fig) == [], metric
        assert fig.axes[0].get_xlabel() == "damping coefficient d [-]"
    v = drawn["steady_velocity"]
    assert v.get_suptitle() == "Steady velocity v_ss against d, a line per omega"
    assert v.axes[0].get_ylabel() == "steady velocity v_ss [m/s]"
    err = drawn["relative_error"].axes[0]
    assert err.get_ylabel().endswith("[%]")
    assert list(err.get_lines()[0].get_ydata()) == pytest.approx([0.0, 5.0, 10.0])  # in %
    assert drawn["overshoot"].axes[0].get_ylabel() == "overshoot [%]"


@pytest.mark.slow
def test_experiment_and_sweep_write_the_format_and_resolution_asked_for(tmp_path, capsys):
    import matplotlib.image
    out = tmp_path / "svg"
    assert main(["experiment", "exp1", "--set", "scan.duration=12", "--out", str(out), "--jobs", "2",
                 "--format", "svg"]) in (0, 1)  # 1: a verdict of the short run's table, not the figures
    assert "not drawn" not in capsys.readouterr().err
    assert sorted(p.name for p in out.glob("*.svg")) == ["force.svg", "slip_sinkage.svg", "velocity.svg"]
    assert not list(out.glob("*.png"))
    lo = tmp_path / "lo"
    main(["experiment", "exp1", "--set", "scan.duration=12", "--out", str(lo), "--jobs", "2", "--dpi", "50"])
    capsys.readouterr()
    width = matplotlib.image.imread(lo / "force.png").shape[1]
    assert width == round(figure_kit.COLUMN * 50)
    sw = tmp_path / "sw"
    assert main(["sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"), "--vary", "blocks.dynamics.d=0.990,0.998",
                 "--duration", "12", "--jobs", "2", "--out", str(sw), "--format", "pdf"]) == 0
    assert "plots: " in capsys.readouterr().out
    assert (sw / "sweep-steady_velocity.pdf").read_bytes()[:5] == b"%PDF-" and not list(sw.glob("*.png"))
    with pytest.raises(SystemExit):
        main(["plot", str(sw), "--format", "jpg"])
    assert "invalid choice: 'jpg'" in capsys.readouterr().err


def test_the_formats_of_the_commands_are_the_kits():
    from hilsplc.cli.analysis_commands import FIGURE_FORMATS
    assert FIGURE_FORMATS == figure_kit.FORMATS


def test_wrap_breaks_a_long_title_and_a_long_path_to_a_width():
    title = "Experiment 1: normal travel at 10 deg/s: traction force"
    lines = figure_kit.wrap(title, 2.5, 9).split("\n")
    assert len(lines) == 2 and " ".join(lines) == title
    assert all(figure_kit.text_width(line, 9) <= 2.5 for line in lines)
    path = "/tmp/" + "x" * 120 + "/hils"
    assert figure_kit.wrap(path, 2.0).replace("\n", "") == path
    assert figure_kit.wrap("short", 3.0) == "short"


def test_summary_rows_carry_how_a_run_ended(tmp_path):
    exp = lookup("exp1")
    for r in exp.runs:
        (tmp_path / r.key).mkdir()
        (tmp_path / r.key / "scan.csv").write_text("t[s],v[m/s],F_hat[N]\n0.0,0.0,1.0\n0.1,0.01,2.0\n")
        (tmp_path / r.key / "summary.json").write_text(json.dumps({"ended": "duration"}))
    rows = {"hils": {"ended": "fault", "reason": "guard"}, "actual": {"ended": "duration"}}
    series = figures.series_of(exp, tmp_path, rows)
    assert [figure_kit.run_label(s) for s in series] == ["HILS (fault at 0.1 s)", "actual"]
