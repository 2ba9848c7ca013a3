"""The MCAP record (record.format: mcap | both): read back with mcap's own reader, against scan.csv."""
from __future__ import annotations

import json
import os
import struct
import sys
import time

import pytest
from conftest import ROOT
from mcap.exceptions import McapError
from mcap.reader import make_reader

from hilsplc.cli import main
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError
from hilsplc.record.recorder import Recorder
from hilsplc.record.ring import WRITTEN
from hilsplc.scan.stop import StopRequest
from hilsplc.station.assembly import build
from hilsplc.testing import wait_until

EXP1 = str(ROOT / "stations" / "sim-exp1-hils.yaml")


def run(tmp_path, fmt: str, duration: float = 10.0):
    out = tmp_path / fmt
    assert main(["run", EXP1, "--duration", str(duration), "--out", str(out), "-q", "--set",
                 f"record.format={fmt}"], stop=StopRequest()) == 0
    return out


def read_mcap(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages())
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return messages, attachments, metadata


def test_format_both_writes_every_csv_row_as_one_mcap_message(tmp_path):
    out = run(tmp_path, "both")
    lines = (out / "scan.csv").read_text().splitlines()
    header = [h.split("[") for h in lines[0].split(",")]
    names, units = [n for n, _ in header], [u.rstrip("]") for _, u in header]
    rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
    messages, attachments, metadata = read_mcap(out / "scan.mcap")
    assert len(messages) == len(rows) == 100
    schema, channel, _ = messages[0]
    assert channel.topic == "scan" and channel.message_encoding == "json"
    assert schema.encoding == "jsonschema" and schema.name == "hilsplc.scan"
    props = json.loads(schema.data)["properties"]
    assert list(props) == names and [p["unit"] for p in props.values()] == units  # every column, with its unit
    assert props["F_hat"]["unit"] == "N" and props["v"]["unit"] == "m/s"
    summary = json.loads((out / "summary.json").read_text())
    start = summary["start_ns"]  # the first deadline on the UNIX epoch: absolute log times
    assert abs(start / 1e9 - time.time()) < 3600 and metadata["hilsplc.run"]["start_ns"] == str(start)
    for k, ((_, ch, msg), row) in enumerate(zip(messages, rows)):
        data = json.loads(msg.data)
        assert list(data) == names and list(data.values()) == row  # the same values, exactly
        assert msg.log_time == msg.publish_time == start + round(row[0] * 1e9) and msg.sequence == k
        assert ch.id == channel.id
    assert messages[0][2].log_time == start
    assert json.loads(attachments["summary.json"].data)["scans"] == summary["scans"] == 100
    assert attachments["summary.json"].media_type == "application/json"
    assert metadata["hilsplc.run"]["ended"] == "duration" and metadata["hilsplc.run"]["station"] == "sim-exp1-hils"


def test_format_mcap_writes_no_csv(tmp_path):
    out = run(tmp_path, "mcap", duration=3.0)
    assert not (out / "scan.csv").exists()
    messages, _, metadata = read_mcap(out / "scan.mcap")
    start = int(metadata["hilsplc.run"]["start_ns"])
    assert [m.log_time - start for _, _, m in messages] == [k * 100_000_000 for k in range(30)]


def recorder(registry, tmp_path, fmt="mcap", fsync_interval=0.02):
    from hilsplc.station.spec import load_station
    assembly = build(load_station(EXP1, registry), VirtualClock())
    rec = Recorder(tmp_path / "run", assembly.image, station_text="x: 1\n", fsync_interval=fsync_interval, format=fmt)
    rec.open({"station": "t", "ended": None})
    return rec, assembly.image


def test_rows_go_to_the_writer_process_while_the_run_goes_on(registry, tmp_path):
    rec, image = recorder(registry, tmp_path)
    sink = rec.mcap
    assert sink is not None and sink.proc is not None and sink.proc.pid != os.getpid()
    rec.start(time.time_ns())  # the writer process holds the rows until it knows their log times' origin
    row = rec.bind_row()
    for k in range(50):
        image.values[0] = float(k)
        row(k * 0.1)
    assert len(sink.rings) == 1
    wait_until(lambda: sink.rings[0].header[WRITTEN] == 50)  # written by the writer process while the run lasts
    assert rec.close({"station": "t", "ended": "duration", "scans": 50}) == []
    messages, attachments, _ = read_mcap(tmp_path / "run" / "scan.mcap")
    assert [json.loads(m.data)["t"] for _, _, m in messages] == [k * 0.1 for k in range(50)]
    assert json.loads(attachments["summary.json"].data)["scans"] == 50


def test_when_the_run_dies_the_writer_process_finishes_the_file(registry, tmp_path):
    rec, _ = recorder(registry, tmp_path, fmt="mcap")
    sink = rec.mcap
    assert sink is not None and sink.proc is not None and sink.proc.stdin is not None
    row = rec.bind_row()
    for k in range(20):
        row(k * 0.1)
    sink.proc.stdin.close()  # what the writer process sees when the run is killed
    assert sink.proc.wait(timeout=30) == 0
    messages, attachments, _ = read_mcap(tmp_path / "run" / "scan.mcap")  # indexed: summary section, footer
    assert len(messages) == 20 and not attachments
    problems = rec.close({"station": "t", "ended": "duration", "scans": 20})
    assert problems and "the pipe to the MCAP writer process is closed" not in problems[0]


def test_a_dead_writer_process_is_a_record_problem(registry, tmp_path):
    rec, _ = recorder(registry, tmp_path, fmt="both")
    row = rec.bind_row()
    assert rec.mcap is not None and rec.mcap.proc is not None
    rec.mcap.proc.kill()
    row(0.0)
    wait_until(lambda: rec.health() is not None)
    why = f"{tmp_path / 'run' / 'scan.mcap'}: the MCAP writer process ended (killed by signal 9)"
    assert rec.health() == why
    problems = rec.close({"station": "t", "ended": "duration", "scans": 1})
    assert problems[0] == why
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["fault"]["component"] == "record"
    assert (tmp_path / "run" / "scan.csv").read_text().count("\n") == 2  # the CSV still has its row


@pytest.mark.parametrize("fmt", ["mcap", "both"])
def test_asking_for_mcap_without_the_package_fails_at_load(station_from, monkeypatch, fmt):
    monkeypatch.setitem(sys.modules, "mcap", None)
    monkeypatch.setitem(sys.modules, "mcap.writer", None)
    text = (f"station: {{name: s}}\nscan: {{period: 0.1}}\nblocks:\n  c: {{type: hils.constant_load}}\n"
            f"record:\n  format: {fmt}\n")
    with pytest.raises(StationError) as info:
        station_from(text)
    msg = str(info.value)
    assert msg.endswith(":6:11: record.format: needs the mcap package, which is not installed: "
                        "pip install 'hilsplc[mcap]'"), msg
    assert station_from(text.replace(fmt, "csv")).record.format == "csv"  # csv needs nothing more


def test_a_failed_open_removes_the_mcap_file_too(registry, tmp_path, monkeypatch):
    from hilsplc.errors import RecordError
    from hilsplc.record import mcap_file as record_mcap

    def no_process(*a, **k):
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(record_mcap.subprocess, "Popen", no_process)
    with pytest.raises(RecordError, match=r"cannot write run directory .*/run: scan.mcap: Resource temporarily"):
        recorder(registry, tmp_path, fmt="both")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("how", ["deleted", "moved away", "replaced by another file"])
def test_health_says_what_happened_to_scan_mcap(registry, tmp_path, how):
    rec, _ = recorder(registry, tmp_path, fmt="mcap")
    path = tmp_path / "run" / "scan.mcap"
    assert rec.health() is None
    if how == "deleted":
        path.unlink()
    else:
        path.rename(tmp_path / "elsewhere.mcap")
        if how.startswith("replaced"):
            path.write_bytes(b"")
    assert rec.health() == f"{path} was {how}"
    problems = rec.close({"station": "t", "ended": "duration", "scans": 0})
    assert problems[0] == f"{path} was {how}"
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["fault"]["component"] == "record"


@pytest.mark.realtime
@pytest.mark.slow
def test_a_sigkilled_run_leaves_a_finished_mcap_with_its_rows(tmp_path):
    import subprocess

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", EXP1, "--clock", "realtime", "--duration", "60",
                             "--set", "scan.period=0.005", "--set", "scan.overrun.max_scan_periods=1e6",
                             "--set", "scan.overrun.max_consecutive=1000000000", "--set", "record.format=both",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    csv = out / "scan.csv"

    def rows() -> int:
        return len(csv.read_text().splitlines()) - 1 if csv.exists() else 0

    try:
        wait_until(lambda: rows() >= 60, 30, interval=0.02)
    finally:
        proc.kill()
        proc.wait(timeout=10)

    def finished():  # the writer process reads what it was sent, then finishes the file
        try:
            return read_mcap(out / "scan.mcap")
        except Exception:
            return None

    messages, attachments, _ = wait_until(finished, 30, interval=0.05)
    lines = csv.read_text().splitlines()[1:]
    # every row: the writer process drains the ring (the CSV's ring is filled first in a scan: one row more at most)
    assert len(lines) - 1 <= len(messages) <= len(lines) and not attachments
    for (_, _, msg), line in zip(messages, lines):
        assert list(json.loads(msg.data).values()) == [float(x) for x in line.split(",")]


def test_hilsplc_recover_reads_every_whole_chunk_of_a_file_cut_anywhere(tmp_path, capsys):
    out = run(tmp_path, "both")
    data = (out / "scan.mcap").read_bytes()
    full, _, _ = read_mcap(out / "scan.mcap")
    assert main(["recover", str(out)]) == 0 and "nothing to recover" in capsys.readouterr().out
    for cut in (0, 8, 200, len(data) // 2, len(data) - 30):  # the magic, the header, a chunk, the summary
        (out / "scan.mcap").write_bytes(data[:cut])
        with pytest.raises((McapError, struct.error, OSError)):
            read_mcap(out / "scan.mcap")  # mcap's reader refuses a file without its footer
        assert main(["recover", str(out)]) == 0, cut
        messages, _, metadata = read_mcap(out / "scan.mcap")
        assert [m.data for _, _, m in messages] == [m.data for _, _, m in full[:len(messages)]]
        assert "hilsplc.recovered" in metadata
        if cut > len(data) // 2:
            assert len(messages) == len(full)
    (out / "scan.mcap").unlink()
    assert main(["recover", str(out)]) == 2 and "scan.mcap: no such file" in capsys.readouterr().err


@pytest.mark.parametrize("station, sets", [("sim-exp1-hils.yaml", ("record.every=3",)),
                                           ("sim-exp1-hils-1khz-sensor.yaml", ("tasks.fast.record_every=7",)),
                                           ("sim-exp1-hils-1khz-sensor.yaml", ())])
def test_each_table_is_a_channel_with_the_csv_tables_rows(tmp_path, station, sets):
    """A multi-task station's tables (scan.csv, scan.TASK.csv) and decimated ones are channels of scan.mcap:
    topic scan and scan.TASK, a decimated one with the field scan (the scan's number), the CSV's rows."""
    from hilsplc.session import Session
    station = ROOT / "stations" / station
    out = tmp_path / "run"
    res = Session(station, overrides=[*sets, "record.format=both"]).executive(out, duration=5.0).run()
    assert res.summary["ended"] == "duration", res.summary
    messages, attachments, _ = read_mcap(out / "scan.mcap")
    tables = sorted(p.name for p in out.glob("scan*.csv"))
    assert tables == (["scan.csv", "scan.fast.csv"] if "1khz" in station.name else ["scan.csv"])
    for name in tables:
        topic = name[:-len(".csv")]
        lines = (out / name).read_text().splitlines()
        header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
        got = [json.loads(m.data) for _, ch, m in messages if ch.topic == topic]
        assert len(got) == len(rows) > 10
        keys = ["t" if h == "t[s]" else "scan" if h == "scan[1]" else h.split("[")[0] for h in header]
        assert list(got[0]) == keys
        for msg, row in zip(got, rows):
            assert [msg[k] for k in keys] == [int(x) if k == "scan" else float(x) for k, x in zip(keys, row)]
    assert json.loads(attachments["summary.json"].data)["scans"] == res.summary["scans"]
