"""The public way to run a station: :func:`run` for one call, :class:`Session` for tools.

Contract:

* :class:`Session` loads a station (a path, or YAML text with :meth:`Session.from_text`) with
  ``--set``-style ``overrides``, validates it against the plugin registry and builds it: every
  component constructed, wired and bound, **no hardware touched**. A station error raises
  :class:`~hilsplc.errors.StationError` (``file:line:col: key: message``); a run that cannot
  happen on the chosen clock (a virtual clock with hardware, no duration) raises
  :class:`~hilsplc.errors.UsageError`, both before anything is opened.
* :meth:`Session.run` runs the built station once, through the
  :class:`~hilsplc.scan.executive.Executive`, into a new run directory (``out``; by default
  ``record.dir/<name>-<UTC time>``; ``record=False`` writes none) and returns its
  :class:`~hilsplc.scan.executive.RunResult`. Every exit path writes safe outputs and closes
  the devices (the executive's contract); it never raises for a fault of the run: the result
  says ``ended == "fault"`` and ``exit_code == 3`` (``"refused"`` and 2 when another process holds a
  port of the station: :mod:`hilsplc.ports`). A session runs once; :meth:`Session.rebuild`
  gives a fresh one for the next run.
* :func:`run` is ``Session(station, ...).run(...)``.

The ``hilsplc run`` command, the sweeps and experiments, the benchmarks and the plugins' tools all
run stations through this module.

Example (a notebook, from a checkout or an installed wheel)::

    import hilsplc
    from hilsplc.analysis.runs import load_run

    result = hilsplc.run(hilsplc.station_path("sim-exp1-hils.yaml"), duration=10, out="runs/try1",
                         overrides=["blocks.dynamics.d=0.992"])
    print(result.ended, result.scans, result.record)   # duration 100 runs/try1
    v = load_run("runs/try1").signal("v")      # the recorded velocity, a numpy array
"""
from __future__ import annotations

import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from hilsplc.contract.clock import Clock, RealtimeClock, VirtualClock
from hilsplc.errors import UsageError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import Executive, Observer, RunResult
from hilsplc.scan.online import Online
from hilsplc.scan.stop import StopRequest
from hilsplc.scan.tasks import record_every, record_layout
from hilsplc.station.assembly import Assembly, build
from hilsplc.station.registry import Registry, load_registry
from hilsplc.station.spec import Station, check_runnable, load_station, parse_station
from hilsplc.systemd.notify import Notifier

__all__ = ["ClockName", "Session", "default_run_dir", "run", "station_path"]

ClockName = Literal["realtime", "virtual"]

STATIONS = Path(__file__).parent / "stations"
"""The station files shipped with hilsplc (the top-level ``stations/`` of a checkout)."""


def station_path(name: str) -> Path:
    """The path of a station file shipped with hilsplc (``"sim-exp1-hils.yaml"``); UsageError if there is none."""
    path = STATIONS / name
    if not path.is_file():
        shipped = sorted(p.name for p in STATIONS.glob("*.yaml"))
        raise UsageError(f"no station {name!r} is shipped with hilsplc (stations: {', '.join(shipped)})",
                         option="STATION")
    return path


def default_run_dir(station: Station) -> Path:
    """``record.dir/<name>-<UTC time>``, with ``-1``, ``-2``, ... when that exists already."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(station.record.dir) / f"{station.name}-{stamp}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out


class Session:
    """A station loaded, checked and built, ready for one run (see the module docstring).

    ``clock``: ``"realtime"``, ``"virtual"`` or None (the station's default: virtual when every device is
    simulated). ``seed``: the run's random seed (default ``station.seed``). ``registry``: the plugin
    registry (default: every installed plugin, loaded once per session).
    """

    def __init__(self, station: str | Path | Station, *, overrides: Sequence[str] = (), clock: ClockName | None = None,
                 seed: int | None = None, registry: Registry | None = None):
        self.registry = registry if registry is not None else load_registry()
        if isinstance(station, Station):
            if overrides:
                raise ValueError("overrides apply when a station is loaded: pass a path or use Session.from_text")
            self.station = station
        else:
            self.station = load_station(station, self.registry, overrides=list(overrides))
        if clock not in (None, "realtime", "virtual"):
            raise UsageError(f"clock must be 'realtime' or 'virtual', got {clock!r}", option="--clock")
        self.clock_name: ClockName = clock or self.station.default_clock  # type: ignore[assignment]
        if seed is not None and not 0 <= seed < 2**63:
            raise UsageError(f"must be a whole number from 0 to 2**63 - 1, got {seed}", option="--seed")
        self.seed = seed
        self.assembly = self._build()
        self._ran = False

    @classmethod
    def from_text(cls, text: str, *, source: str = "<station>", overrides: Sequence[str] = (),
                  clock: ClockName | None = None, seed: int | None = None,
                  registry: Registry | None = None) -> Session:
        """A session of a station given as YAML text (``source`` names it in messages)."""
        reg = registry if registry is not None else load_registry()
        station = parse_station(text, reg, source=source, overrides=list(overrides))
        return cls(station, clock=clock, seed=seed, registry=reg)

    def _build(self) -> Assembly:
        st = self.station
        clock: Clock = (VirtualClock() if self.clock_name == "virtual"
                        else RealtimeClock(spin=st.scan.realtime.spin, period=st.scan.period))
        assembly = build(st, clock, seed=self.seed)
        Online(assembly)  # live.forceable checked now, before anything is opened
        return assembly

    def rebuild(self) -> Session:
        """A new session of the same station, clock and seed (a session runs once)."""
        return Session(self.station, clock=self.clock_name, seed=self.seed, registry=self.registry)

    def recorder(self, out: str | Path, *, fsync_interval: float | None = None, durable: bool = True) -> Recorder:
        """The recorder of a run into ``out`` in the station's record format. ``fsync_interval`` [s]
        defaults to ``record.fsync_interval``; ``durable=False`` never fsyncs (batch runs)."""
        st = self.station
        columns, tables = record_layout(self.assembly)  # a table per task (with tasks:), else the whole image
        every, task_every = record_every(st)
        return Recorder(Path(out), self.assembly.image, station_text=st.text,
                        fsync_interval=st.record.fsync_interval if fsync_interval is None else fsync_interval,
                        format=st.record.format, durable=durable, columns=columns, tables=tables, every=every,
                        task_every=task_every, csv_writer=st.record.csv_writer)

    def executive(self, out: str | Path | None = None, *, duration: float | None = None, record: bool = True,
                  recorder: Recorder | None = None, stop: StopRequest | None = None,
                  notifier: Notifier | None = None, observers: Sequence[Observer] = (),
                  summary_base: dict[str, Any] | None = None, schedule: Sequence[int] | None = None,
                  online: Online | None = None) -> Executive:
        """The executive of this session's run, not started (for tools that observe or stop it).

        ``duration`` [s] defaults to ``scan.duration``; ``out`` to :func:`default_run_dir`; an existing
        non-empty ``out`` is a UsageError. ``recorder`` replaces the default one (``record`` is then
        ignored). ``schedule``: the slots to scan (see :class:`~hilsplc.scan.executive.Executive`);
        ``online``: the run's online changes (:class:`~hilsplc.scan.online.Online`; default: one made from
        the station's ``live:``)."""
        if self._ran:
            raise UsageError("this session has run already: use session.rebuild() for another run")
        st = self.station
        duration = duration if duration is not None else st.scan.duration
        check_runnable(st, self.clock_name, duration)
        if recorder is None and record:
            path = Path(out) if out is not None else default_run_dir(st)
            if path.exists() and (not path.is_dir() or any(path.iterdir())):
                raise UsageError(f"run directory {path} exists and is not an empty directory", option="--out")
            recorder = self.recorder(path)
        base = {"command": list(sys.argv), "seed": self.seed if self.seed is not None else st.seed}
        base.update(summary_base or {})
        self._ran = True
        return Executive(self.assembly, recorder=recorder, duration=duration, stop=stop, notifier=notifier,
                         observers=observers, summary_base=base, schedule=schedule, online=online)

    def run(self, out: str | Path | None = None, *, duration: float | None = None, record: bool = True,
            stop: StopRequest | None = None, observers: Sequence[Observer] = ()) -> RunResult:
        """Run the station once (see the module docstring); the run directory is ``result.record``."""
        return self.executive(out, duration=duration, record=record, stop=stop, observers=observers).run()


def run(station: str | Path | Station, *, duration: float | None = None, out: str | Path | None = None,
        overrides: Sequence[str] = (), clock: ClockName | None = None, seed: int | None = None,
        record: bool = True, registry: Registry | None = None, observers: Sequence[Observer] = ()) -> RunResult:
    """Load, check, build and run ``station`` once; the :class:`~hilsplc.scan.executive.RunResult`.

    ``station`` is a path to a station file (or a :class:`~hilsplc.station.spec.Station`);
    ``overrides`` are ``KEY=VALUE`` strings as ``--set`` takes them; the rest as :class:`Session`
    and :meth:`Session.run` take them. Raises StationError or UsageError before anything is opened;
    a fault of the run is in the result (``exit_code`` 3), never raised."""
    session = Session(station, overrides=overrides, clock=clock, seed=seed, registry=registry)
    return session.run(out, duration=duration, record=record, observers=observers)
