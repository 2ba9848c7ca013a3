"""hilsplc plot: any signals of any run directories over time, runs overlaid, units from the headers."""
from __future__ import annotations

import pytest
from conftest import ROOT

from hilsplc.analysis.batch import run_station
from hilsplc.analysis.plot import figure, plot, read_runs
from hilsplc.cli import main
from hilsplc.errors import UsageError


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("plot")
    for name in ("sim-exp1-hils", "sim-exp1-actual"):
        run_station(str(ROOT / "stations" / f"{name}.yaml"), (), 3.0, base / name)
    other = base / "replayed"  # a run directory in the record's format from elsewhere (no summary.json)
    other.mkdir()
    (other / "scan.csv").write_text("t[s],v[mm/s],F_hat[N]\n0.0,0.0,1.0\n0.1,5.0,2.0\n0.2,7.0,2.5\n")
    return [base / "sim-exp1-hils", base / "sim-exp1-actual", other]


@pytest.mark.slow
def test_signals_of_runs_overlaid_with_units_and_a_legend(runs, tmp_path):
    out = plot(runs[:2], ["v", "F_hat"], tmp_path / "p.png")
    import matplotlib.image
    assert matplotlib.image.imread(out).shape[0] > 300
    fig = figure(read_runs(runs), ["v", "F_hat"])
    v_ax, f_ax = fig.axes
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["sim-exp1-hils", "sim-exp1-actual", "replayed"]
    assert v_ax.get_ylabel() == "v [m/s, mm/s]"  # the replayed run records v in mm/s: both units said
    assert f_ax.get_ylabel() == "F_hat [N]" and f_ax.get_xlabel() == "time t [s]"
    assert list(f_ax.get_lines()[2].get_ydata()) == [1.0, 2.0, 2.5]


def test_two_runs_with_one_name_are_told_apart_by_their_paths(runs, tmp_path):
    twin = tmp_path / "a" / "sim-exp1-hils"
    twin.mkdir(parents=True)
    (twin / "scan.csv").write_text((runs[0] / "scan.csv").read_text())
    labels = [t.get_text() for t in figure(read_runs([runs[0], twin]), ["v"]).legends[0].get_texts()]
    assert [lb.replace("\n", "") for lb in labels] == [str(runs[0]), str(twin)]  # wrapped to the figure's width


def test_an_unknown_signal_names_the_run_and_its_signals(runs, tmp_path):
    with pytest.raises(UsageError) as exc:
        plot(runs, ["v", "sinkage"], tmp_path / "p.png")
    assert str(exc.value) == f"--signal: {runs[2]}: no signal 'sinkage' (its signals: v, F_hat)"
    assert not (tmp_path / "p.png").exists()


def test_a_directory_that_is_not_a_run_says_so(runs, tmp_path, capsys):
    assert main(["plot", str(runs[0].parent), "-o", str(tmp_path / "p.png")]) == 2
    assert f"RUN_DIR: {runs[0].parent} is not a run directory (no scan.csv)" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "m").mkdir()
    (tmp_path / "m/scan.mcap").write_bytes(b"\x89MCAP0\r\n")
    assert main(["plot", str(tmp_path / "m")]) == 2
    assert "has only scan.mcap: plot reads scan.csv" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "scan.csv").write_text("t[s],v[m/s]\n0.0,1.0\n")
    assert main(["plot", str(empty)]) == 2
    assert f"{empty / 'scan.csv'}: fewer than two scans recorded" in capsys.readouterr().err


def test_the_command_writes_the_png_and_prints_its_path(runs, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["plot", str(runs[0]), str(runs[1]), "--signal", "v,F_hat, sinkage"]) == 0
    assert capsys.readouterr().out.strip() == "plot-sim-exp1-hils.png"
    assert (tmp_path / "plot-sim-exp1-hils.png").stat().st_size > 1000


def test_sinkage_is_drawn_in_mm_as_in_the_tables(runs):
    fig = figure(read_runs(runs[:1]), ["sinkage"])
    assert fig.axes[0].get_ylabel() == "sinkage [mm]"
    recorded = read_runs(runs[:1])[0].columns["sinkage"]  # m in the record
    assert list(fig.axes[0].get_lines()[0].get_ydata()) == pytest.approx(list(recorded * 1e3))


def test_the_format_and_the_resolution_of_the_figure(runs, tmp_path, capsys, monkeypatch):
    import matplotlib.image
    monkeypatch.chdir(tmp_path)
    assert main(["plot", str(runs[0]), "--format", "svg"]) == 0
    assert capsys.readouterr().out.strip() == "plot-sim-exp1-hils.svg"
    assert (tmp_path / "plot-sim-exp1-hils.svg").read_text().lstrip().startswith("<?xml")
    assert main(["plot", str(runs[0]), "-o", "p.pdf"]) == 0 and (tmp_path / "p.pdf").read_bytes()[:5] == b"%PDF-"
    assert main(["plot", str(runs[0]), "-o", "p.png", "--format", "pdf"]) == 2
    assert "--format: p.png is no .pdf file" in capsys.readouterr().err
    assert main(["plot", str(runs[0]), "-o", "lo.png", "--dpi", "50"]) == 0
    assert main(["plot", str(runs[0]), "-o", "hi.png"]) == 0
    lo, hi = (matplotlib.image.imread(tmp_path / f"{n}.png").shape[1] for n in ("lo", "hi"))
    assert hi == 4 * lo  # the default 200 dpi against 50
