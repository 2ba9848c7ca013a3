"""Sweeps on a Dask cluster: the same rows as a local sweep, and clear messages without one."""
from __future__ import annotations

import sys

import pytest
from conftest import ROOT
from test_sweep import table_of

from hilsplc.analysis.sweep import parse_vary, sweep
from hilsplc.errors import UsageError


@pytest.mark.slow
def test_a_sweep_on_a_cluster_gives_the_table_of_a_local_sweep(tmp_path):
    distributed = pytest.importorskip("distributed")
    station, actual = str(ROOT / "stations/sim-exp4-hils-w5.yaml"), tmp_path / "actual"
    from hilsplc.analysis.batch import run_station
    run_station(str(ROOT / "stations/sim-exp4-actual-w5.yaml"), (), 12.0, actual)
    axes = [parse_vary("blocks.dynamics.d=0.990:0.998:0.004"), parse_vary("blocks.command.omega=5,6")]
    sweep(station, axes, duration=12.0, out=tmp_path / "local", against=str(actual), jobs=2)
    seen = []
    # threads in this process: the quickest cluster to start here; the jobs go through the scheduler all the same
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        remote = sweep(station, axes, duration=12.0, out=tmp_path / "remote", against=str(actual),
                       scheduler=c.scheduler_address, on_done=lambda i, row: seen.append(i))
    assert sorted(seen) == list(range(6)) and all(r["ended"] == "duration" for r in remote)
    a, b = table_of(tmp_path / "local" / "sweep.csv"), table_of(tmp_path / "remote" / "sweep.csv")
    assert len(a) == 6 and a[0]["relative_error"]
    for ra, rb in zip(a, b):
        assert ra == rb  # every value exactly, as text
    assert all((tmp_path / "remote" / r["run"] / "scan.csv").exists() for r in b)  # the workers wrote the runs


def test_a_job_that_fails_on_the_cluster_keeps_the_others(tmp_path):
    distributed = pytest.importorskip("distributed")
    from hilsplc.analysis.sweep_dask import run_on_cluster
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as c:
        rows = run_on_cluster(_square, [1, 3, 4], c.scheduler_address)
    assert rows == [{"ended": "ok", "value": 1}, {"ended": "error", "reason": "ValueError: three is bad"},
                    {"ended": "ok", "value": 16}]


def _square(x: int) -> dict[str, object]:
    if x == 3:
        raise ValueError("three is bad")
    return {"ended": "ok", "value": x * x}


def test_without_dask_the_message_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(UsageError) as exc:
        sweep(str(ROOT / "stations/sim-exp4-hils-w5.yaml"), [parse_vary("blocks.dynamics.d=0.990")], duration=2.0,
              out=tmp_path / "s", scheduler="tcp://127.0.0.1:1")
    assert str(exc.value) == ("--scheduler: running on a Dask cluster needs dask's distributed package: "
                              "pip install 'hilsplc[dask]'")


def test_a_scheduler_that_cannot_be_reached_is_named(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from hilsplc.analysis import sweep_dask
    monkeypatch.setattr(sweep_dask, "CONNECT_TIMEOUT", 0.5)
    with pytest.raises(UsageError, match=r"--scheduler: cannot reach the Dask scheduler at tcp://127.0.0.1:9: "):
        sweep_dask.run_on_cluster(_square, [1], "tcp://127.0.0.1:9")
