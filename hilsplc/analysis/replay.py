"""Replay: the blocks of a recorded run re-run on its recorded device inputs (``hilsplc replay``).

``hilsplc replay RUN_DIR [--set KEY=VALUE]... [--out DIR]`` reads, from the run directory,
``station.yaml`` (the station text), ``summary.json`` (the run's ``overrides``, its ``signals``
with the component that wrote each, ``replay.seed`` and ``period``) and ``scan.csv``. It then:

1. parses the station text with the run's overrides, then the replay's ``--set``, then its
   ``devices`` section emptied: **only the blocks are built**. No device is constructed, so a
   replay never touches hardware (not even for a rig's run) and needs no device plugin. In
   place of each device, a stand-in (:class:`RecordedInputs`) writes the signals that device
   wrote in the run, with their recorded units, so the wiring is checked as in a run: a block
   that reads a signal no device wrote and no block computes is refused;
2. each scan, for each row of ``scan.csv`` in order: loads the device-written columns into the
   process image, runs every block's ``update(t)`` in station order with the row's scan time
   ``t`` (skipped scans stay skipped), checks that no signal is NaN or infinite (as the
   executive does), and records the row with the same :class:`~hilsplc.record.recorder.Recorder`;
3. writes the new run directory (default ``RUN_DIR/replay-<UTC time>``, or ``--out``) in the
   record format of the station (``scan.csv``, ``summary.json`` with ``replay_of``,
   ``replay.sets`` and, per block output, how many rows differ from the recording and by how
   much at most, ``station.yaml``): ``compare`` and ``plot`` read it as any run, and it can be
   replayed in turn.

**Exactness.** Without ``--set``, every column equals the recorded one bit for bit: blocks are
functions of the image, the scan time, the period and the seed (their generators are drawn from
the run's ``replay.seed``), values are read back exactly (``repr`` in ``scan.csv``). The replay
assumes what the device contract says: devices write the image in ``read``, at the start of a
scan.

**Not replayable** (:class:`NotReplayable`, exit status 2, naming the run directory and file):
a missing or unreadable file; a summary without ``signals`` and their writers, or one that says
``"replayable": false`` (and why); a ``scan.csv`` whose header does not match the summary's
signals, a malformed row (file:line), or rows missing: a first row not at ``t = 0``, times not
increasing, or more slots missing between rows than the run skipped; a ``--set`` of
``devices.*`` or ``scan.period`` (the inputs and their times are the recording's); a block that
looks up a device. A run that faulted or was killed mid-way is replayable up to its last row; a
block fault in the replay ends it with the rows before it recorded (exit status 3).
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NoReturn

from hilsplc import __version__
from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.component import Block, Component, Context, Device, Ports
from hilsplc.errors import FaultError, HilsError, Location, StationError
from hilsplc.record.recorder import SCAN_CSV, STATION_COPY, SUMMARY, Recorder
from hilsplc.station.assembly import _construct
from hilsplc.station.image import ProcessImage, Wired, wire
from hilsplc.station.registry import Registry
from hilsplc.station.spec import Station, parse_station

EXIT_OK, EXIT_FAULT = 0, 3


class NotReplayable(HilsError):
    """A run directory cannot be replayed (or a replay's option is invalid): exit status 2."""


class RecordedInputs(Component):
    """Stands in for one device of the run: writes the signals it wrote (loaded from each row)."""

    def __init__(self, label: str, writes: Mapping[str, str], ctx: Context):
        super().__init__(label, {}, ctx)
        self._writes = dict(writes)

    def ports(self) -> Ports:
        return Ports({}, self._writes)


class Recording:
    """What a run directory holds for a replay (checked as it is read; see the module docstring)."""

    def __init__(self, run_dir: Path):
        self.dir = run_dir
        self.summary = self._summary()
        self.station_text = self._read(STATION_COPY)
        signals = self.summary.get("signals")
        if not isinstance(signals, list) or not all(isinstance(s, dict) and {"name", "unit", "writer"} <= set(s)
                                                    for s in signals):
            self.refuse(SUMMARY, "it does not say which component wrote each signal (a record made before "
                                 "hilsplc recorded signals with their writers)")
        self.signals: list[dict[str, str]] = signals
        if self.summary.get("replayable") is False:
            why = (self.summary.get("replay") or {}).get("not_replayable") or "the run says so"
            self.refuse(SUMMARY, why)
        seed = (self.summary.get("replay") or {}).get("seed", self.summary.get("seed"))
        if not isinstance(seed, int):
            self.refuse(SUMMARY, "the run's random seed is not recorded (replay.seed)")
        self.seed: int = seed
        self.period = float(self.summary.get("period") or 0.0)
        if not self.period > 0:
            self.refuse(SUMMARY, "no scan period recorded")
        self.overrides: list[str] = [str(o) for o in self.summary.get("overrides") or []]
        self.inputs = [s for s in signals if str(s["writer"]).startswith("devices.")]
        self.header = self._header()

    def refuse(self, name: str, why: str) -> NoReturn:
        raise NotReplayable(f"{self.dir / name}: not replayable: {why}")

    def _read(self, name: str) -> str:
        try:
            return (self.dir / name).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            return self.refuse(name, f"cannot be read ({getattr(exc, 'strerror', None) or exc})")

    def _summary(self) -> dict[str, Any]:
        if not self.dir.is_dir():
            raise NotReplayable(f"{self.dir}: not a run directory")
        try:
            summary = json.loads(self._read(SUMMARY))
        except ValueError as exc:
            return self.refuse(SUMMARY, f"malformed JSON ({exc})")
        return summary if isinstance(summary, dict) else self.refuse(SUMMARY, "not a JSON object")

    def _header(self) -> list[str]:
        try:
            with open(self.dir / SCAN_CSV, encoding="ascii") as f:
                first = f.readline()
        except (OSError, UnicodeDecodeError) as exc:
            return self.refuse(SCAN_CSV, f"cannot be read ({getattr(exc, 'strerror', None) or exc})")
        header = first.rstrip("\n").split(",")
        expected = ["t[s]"] + [f"{s['name']}[{s['unit']}]" for s in self.signals]
        if header != expected:
            self.refuse(SCAN_CSV, f"its header ({','.join(header)[:200]}) does not match the signals of "
                                  f"{SUMMARY} ({','.join(expected)[:200]})")
        return [h.split("[", 1)[0] for h in header]

    def rows(self) -> Iterator[list[float]]:
        """Every complete row of ``scan.csv``, as numbers, read as they are needed (a long run's record
        is never held in memory). A last row without its line end (cut off by a kill) is left out."""
        width = len(self.header)
        with open(self.dir / SCAN_CSV, encoding="ascii") as f:
            f.readline()
            for n, line in enumerate(f, start=2):
                if not line.endswith("\n"):
                    return
                try:
                    row = [float(x) for x in line.split(",")]
                except ValueError:
                    row = []
                if len(row) != width or not all(map(math.isfinite, row)):
                    self.refuse(f"{SCAN_CSV}:{n}", f"malformed row (expected {width} finite numbers)")
                yield row

    def check_rows(self) -> int:
        """Read every row once before the replay starts: numbers, a first row at t = 0, increasing
        times, no more slots missing than the run skipped. Returns the number of rows."""
        count, slot, last = 0, 0, -math.inf
        for n, row in enumerate(self.rows(), start=2):
            t = row[0]
            if count == 0 and t != 0.0:
                self.refuse(f"{SCAN_CSV}:{n}", f"the first row is at t = {t!r} s, not 0: rows are missing")
            if not t > last:
                self.refuse(f"{SCAN_CSV}:{n}", f"t = {t!r} s does not follow {last!r} s")
            count, last, slot = count + 1, t, round(t / self.period)
        if not count:
            self.refuse(SCAN_CSV, "no scan recorded")
        gaps = slot - (count - 1)
        skipped = self.summary.get("skipped_scans")
        if self.summary.get("ended") is not None and isinstance(skipped, int) and gaps > skipped:
            self.refuse(SCAN_CSV, f"rows are missing: {gaps} slots are missing between rows but the run skipped "
                                  f"{skipped} scans")
        return count


def replay_station(rec: Recording, sets: Sequence[str], registry: Registry) -> Station:
    """The station of the replay: the recorded text, the run's overrides, ``sets``, no devices."""
    for s in sets:
        key = s.partition("=")[0].strip()
        if key == "devices" or key.startswith("devices.") or key == "scan.period":
            raise NotReplayable(f"--set {s}: a replay re-runs the blocks on the recorded device inputs, at the "
                                f"recorded period: {key} cannot change")
    try:
        return parse_station(rec.station_text, registry, source=str(rec.dir / STATION_COPY),
                             overrides=[*rec.overrides, *sets, "devices={}"])
    except StationError as exc:
        raise NotReplayable(f"not replayable: {exc}") from None


class Replay:
    """The blocks of ``station`` bound to an image whose device-written signals come from ``rec``."""

    def __init__(self, rec: Recording, station: Station, seed: int):
        self.rec, self.station = rec, station
        station_file = str(rec.summary.get("station_file") or "")
        station_dir = Path(station_file).parent if station_file and station_file != "<station>" else rec.dir

        def lookup(name: str) -> Device:
            raise StationError(f"looks up device {name!r}: a replay builds no device")

        def ctx(name: str, source: str) -> Context:
            return Context(name=name, period=rec.period, clock=VirtualClock(), seed=seed, station_dir=station_dir,
                           lookup=lookup, source=source)

        wired: list[Wired] = []
        for label in dict.fromkeys(str(s["writer"]) for s in rec.inputs):
            writes = {str(s["name"]): str(s["unit"]) for s in rec.inputs if s["writer"] == label}
            wired.append(Wired(label, RecordedInputs(label, writes, ctx(label, SUMMARY)), {}, Location(SUMMARY)))
        self.blocks: list[Block] = []
        try:
            for spec in station.blocks:
                blk = _construct(spec, ctx(spec.name, str(spec.location)))
                assert isinstance(blk, Block)
                self.blocks.append(blk)
                wired.append(Wired(f"blocks.{spec.name}", blk, spec.signals, spec.location))
            self.image: ProcessImage
            self.image, slots = wire(wired)
            for w, slot in zip(wired, slots):
                w.component.bind(self.image.values, slot)
                w.component.link()
        except StationError as exc:
            raise NotReplayable(f"{rec.dir}: not replayable: {exc}") from None
        index = {n: k for k, n in enumerate(rec.header)}
        self.loads = [(index[str(s["name"])], self.image.index[str(s["name"])]) for s in rec.inputs]
        self.outputs = [(s.name, self.image.index[s.name], index.get(s.name)) for s in self.image.signals
                        if s.writer.startswith("blocks.")]
        self.t_prev = 0.0
        """The scan time of the last row replayed."""

    def run(self, rows: Iterable[list[float]], recorder: Recorder) -> tuple[int, dict[str, Any] | None, dict[str, Any]]:
        """Replay ``rows`` into ``recorder``; (rows replayed, the fault or None, per output: rows that differ)."""
        values, blocks = self.image.values, self.blocks
        diff: dict[str, dict[str, Any]] = {name: {"rows": 0, "max_abs": 0.0} for name, _, _ in self.outputs}
        for blk in blocks:
            blk.reset()
        row_fn = recorder.bind_row()
        done = 0
        self.t_prev = 0.0
        for row in rows:
            t = row[0]
            for col, slot in self.loads:
                values[slot] = row[col]
            for blk in blocks:
                try:
                    blk.update(t)
                except Exception as exc:
                    why = exc.reason if isinstance(exc, FaultError) else f"{type(exc).__name__}: {exc}"
                    return done, {"reason": why, "component": f"blocks.{blk.name}", "t": t}, diff
            if (s := sum(values)) - s:
                bad = next(sig for sig, v in zip(self.image.signals, values) if not math.isfinite(v))
                return done, {"reason": f"signal {bad.name} is {values[self.image.index[bad.name]]!r}",
                              "component": bad.writer, "t": t}, diff
            row_fn(t)
            done += 1
            self.t_prev = t
            for name, slot, was in self.outputs:
                if was is not None and values[slot] != row[was]:
                    d = diff[name]
                    d["rows"] += 1
                    d["max_abs"] = max(d["max_abs"], abs(values[slot] - row[was]))
        return done, None, diff


def replay(run_dir: Path, sets: Sequence[str], out: Path | None,
           registry: Registry) -> tuple[int, Path, dict[str, Any]]:
    """Replay ``run_dir`` with ``sets`` into ``out`` (default ``run_dir/replay-<UTC time>``).

    Returns (exit status, the replay's directory, its summary). Raises NotReplayable."""
    rec = Recording(run_dir)
    station = replay_station(rec, sets, registry)
    seed = station.seed if any(s.partition("=")[0].strip() == "station.seed" for s in sets) else rec.seed
    rp = Replay(rec, station, seed)
    n_rows = rec.check_rows()
    out = out or _default_out(run_dir)
    recorder = Recorder(out, rp.image, station_text=rec.station_text, fsync_interval=station.record.fsync_interval,
                        format="both" if station.record.format == "mcap" else station.record.format)
    base = _summary(rec, station, rp, sets, seed)
    wall0 = time.monotonic()
    recorder.open({**base, "ended": None, "scans": 0})
    try:
        done, fault, diff = rp.run(rec.rows(), recorder)
    except BaseException:
        recorder.close({**base, "ended": "fault", "reason": "interrupted", "scans": 0})
        raise
    t_last = rp.t_prev  # the last row replayed
    ended = "fault" if fault else "duration"
    reason = (f"{fault['component']}: {fault['reason']} at t = {fault['t']!r} s" if fault
              else f"replayed every row of {rec.dir / SCAN_CSV}")
    summary = {**base, "ended": ended, "reason": reason, "fault": fault, "exit_code": EXIT_FAULT if fault else EXIT_OK,
               "scans": done, "skipped_scans": round(t_last / rec.period) + 1 - done if done else 0,
               "duration": round(t_last + rec.period, 9) if done else 0.0,
               "wall_time": round(time.monotonic() - wall0, 6)}
    summary["replay"] = {**summary["replay"], "rows_recorded": n_rows, "differences": diff}
    problems = recorder.close(summary)
    code = EXIT_FAULT if fault or problems else EXIT_OK
    return code, out, summary


def _default_out(run_dir: Path) -> Path:
    base = run_dir / f"replay-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out


def _summary(rec: Recording, station: Station, rp: Replay, sets: Sequence[str], seed: int) -> dict[str, Any]:
    s = rec.summary
    resolved = dict(s.get("resolved_station") or {})
    resolved["blocks"] = station.resolved["blocks"]
    resolved["record"] = station.resolved["record"]
    versions = {"hilsplc": __version__, **{b.type.plugin.distribution: b.type.plugin.version for b in station.blocks}}
    return {
        "command": list(sys.argv), "replay_of": str(rec.dir), "station": station.name,
        "station_file": s.get("station_file"), "station_hash": station.digest,
        "overrides": [*rec.overrides, *sets], "resolved_station": resolved, "seed": seed,
        "started": datetime.now(UTC).isoformat(timespec="milliseconds"), "clock": "replay", "period": rec.period,
        "versions": versions,
        "signals": [{"name": g.name, "unit": g.unit, "writer": g.writer, "readers": list(g.readers)}
                    for g in rp.image.signals],
        "replayable": True,
        "replay": {"inputs": [str(g["name"]) for g in rec.inputs], "seed": seed, "not_replayable": None,
                   "of": str(rec.dir), "sets": list(sets)},
    }


__all__ = ["NotReplayable", "RecordedInputs", "Recording", "Replay", "replay"]
