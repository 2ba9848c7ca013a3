"""The closed-loop what-if of a recorded run (``hilsplc whatif``): its station re-run on the simulated testbed.

``hilsplc whatif RUN_DIR [--set KEY=VALUE]... [--soil SOIL | --calibrate] [--duration S] [--out DIR]``
reads the run directory's ``station.yaml`` (the station text) and ``summary.json`` (its ``overrides``,
``seed``, ``resolved_station``, ``signals`` with their writers and readers, ``duration``, ``changes``), and
runs the station again, **closed loop**: the blocks command the simulated testbed (``sim.testbed`` and its
devices, :mod:`hilsplc.sim`) and read what it measures, so a change inside the loop (``d``, ``m``, a
load) changes the measured force as it would on the testbed. (``hilsplc replay`` keeps the recorded
inputs: :mod:`hilsplc.analysis.replay`; docs/whatif.md compares the two.)

* **A simulated run** (every device of its resolved station is of a simulated type): its station with
  the run's overrides, then the ``--set``; with no ``--set`` and no soil option it reproduces the run
  (same seed, virtual clock).
* **A rig's run**: its ``devices`` are replaced (:func:`substitute`) by a ``sim.testbed`` named ``testbed``
  (its defaults: give the rig's ``--set devices.testbed.r=...``, ``W``, ``F_D``, lags, which the ``--set``
  apply after the substitution) and a simulated device for each rig device, matched by what it read and
  wrote in the run (the units of its signals): one ``rad/s`` command read -> ``sim.wheel_motor`` (its
  ``rad/s`` reading ``omega``); one ``m/s`` command -> ``sim.carriage`` in mode ``servo`` (its ``m/s``
  reading ``v_c``), none but an ``m/s`` reading -> mode ``free``; an ``N`` reading with no command ->
  ``sim.force_sensor`` (one ``N`` signal: the one a block reads); each ``m`` reading -> a ``sim.scale``
  (``vertical`` for a signal named ``sinkage`` or ``z``, else ``horizontal``); a device that read and
  wrote nothing (a bus) is left out. A recorded signal the substitutes do not write is left out when no
  block reads it (named in the summary's ``whatif.not_simulated``). **Refused** (UsageError, exit 2,
  naming the device and its signals): another command, a signal a block reads that no simulated
  device writes, a unit other than the simulated testbed's.
* **The soil**: the station's own (``soil: recorded``), or ``--soil NAME|PATH`` (a soil file,
  :mod:`hilsplc.sim.soil_file`), or ``--calibrate``: fitted to the record itself
  (:func:`hilsplc.analysis.calibrate.run_samples` of its slip, load, force and sinkage, then
  :func:`~hilsplc.analysis.calibrate.fit_soil` of ``DEFAULT_FIT`` from the station's soil, the rig's from
  Toyoura sand), the fit's warnings logged; the fitted soil is written as ``soil.yaml`` in the what-if's
  directory. Either sets every soil key of the station's single ``sim.testbed`` (more than one: refused).

The what-if is a run like any other (default directory ``RUN_DIR/whatif-<UTC time>``, or ``out``), of
``duration`` (default: the recorded run's station time), with the run's seed (unless ``--set
station.seed``) and its recorded online changes applied again after as many scans; its summary's
``overrides`` are every override it ran with (so it can be run, replayed and what-if'd in turn) and
``whatif`` says ``of``, ``sets``, ``soil`` (``recorded``, ``sim.testbed's own`` for a rig's run, the ``--soil``
reference, or ``calibrated`` and the fit), ``substituted`` (rig device -> its simulated devices) and
``not_simulated``. ``compare`` and ``plot`` read it as any run. Errors: UsageError naming the run
directory and file (a missing or malformed file, a replay's directory: what-if the run it replays).
"""
from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilsplc.analysis.reruns import new_run_dir, recorded_changes
from hilsplc.errors import HilsError, StationError, UsageError
from hilsplc.record.recorder import STATION_COPY, SUMMARY
from hilsplc.session import Session
from hilsplc.station.registry import Registry
from hilsplc.station.spec import Station, parse_station

log = logging.getLogger("hilsplc")

TESTBED = "sim.testbed"
SOIL_FILE = "soil.yaml"
"""The fitted soil of a ``--calibrate`` what-if, in its run directory."""


@dataclass
class Plan:
    """How a run's station becomes the what-if's: the overrides, and what was substituted or left out."""

    overrides: list[str]
    substituted: dict[str, list[str]] = field(default_factory=dict)
    not_simulated: list[dict[str, str]] = field(default_factory=list)


class RecordedRun:
    """What a what-if reads of a run directory (checked as it is read)."""

    def __init__(self, run_dir: Path):
        self.dir = run_dir
        if not run_dir.is_dir():
            raise UsageError(f"{run_dir}: not a run directory")
        try:
            self.station_text = (run_dir / STATION_COPY).read_text(encoding="utf-8")
            summary = json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise UsageError(f"{run_dir}: cannot read its {STATION_COPY} and {SUMMARY} "
                             f"({getattr(exc, 'strerror', None) or exc})") from None
        if not isinstance(summary, dict):
            raise UsageError(f"{run_dir / SUMMARY}: not a JSON object")
        if summary.get("replay_of"):
            raise UsageError(f"{run_dir}: a replay (of {summary['replay_of']}): its devices are the recorded inputs; "
                             "what-if the run it replays")
        self.summary: dict[str, Any] = summary
        resolved = summary.get("resolved_station")
        devices = resolved.get("devices") if isinstance(resolved, dict) else None
        overrides = summary.get("overrides") or []
        signals = summary.get("signals")
        if (not isinstance(devices, dict) or not all(isinstance(d, dict) for d in devices.values())
                or not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides)
                or not isinstance(signals, list) or not all(isinstance(s, dict) and isinstance(s.get("name"), str)
                                                            for s in signals)):
            raise UsageError(f"{run_dir / SUMMARY}: it does not hold the run's resolved_station devices, overrides "
                             "and signals (a record made before hilsplc recorded them)")
        self.devices: dict[str, dict[str, Any]] = devices
        self.overrides: list[str] = overrides
        self.signals: list[dict[str, Any]] = signals
        seed = summary.get("seed")
        self.seed = seed if isinstance(seed, int) and not isinstance(seed, bool) else None
        station_file = summary.get("station_file")
        path = Path(station_file) if isinstance(station_file, str) else None
        self.station_path = path if path is not None and path.is_file() else run_dir / STATION_COPY
        """Where relative references of the station (a soil file) resolve, as in the run."""

    def duration(self) -> float:
        """The station time the run covered (its ``duration``, else the one it asked for)."""
        for key in ("duration", "requested_duration"):
            value = self.summary.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
                return float(value)
        raise UsageError(f"{self.dir / SUMMARY}: no duration recorded: give --duration", option="--duration")

    def simulated(self, registry: Registry) -> bool:
        """Whether every device of the run is of a simulated type (of ``registry``)."""
        types = registry.devices
        return all(getattr(getattr(types.get(str(d.get("type"))), "cls", None), "SIMULATED", False)
                   for d in self.devices.values())


def substitute(rec: RecordedRun) -> Plan:
    """The overrides that replace a rig run's devices by the simulated testbed's (module docstring)."""
    reads: dict[str, list[tuple[str, str]]] = {d: [] for d in rec.devices}
    writes: dict[str, list[tuple[str, str, bool]]] = {d: [] for d in rec.devices}
    for s in rec.signals:
        name, unit, writer = str(s["name"]), str(s.get("unit", "")), str(s.get("writer", ""))
        readers = [str(r) for r in s.get("readers") or ()]
        if writer.startswith("devices.") and writer[8:] in writes:
            writes[writer[8:]].append((name, unit, any(r.startswith("blocks.") for r in readers)))
        for r in readers:
            if r.startswith("devices.") and r[8:] in reads:
                reads[r[8:]].append((name, unit))
    bed = "testbed"
    while bed in rec.devices:
        bed += "_"
    new: dict[str, dict[str, Any]] = {bed: {"type": TESTBED}}
    plan = Plan([])

    def refuse(dev: str, why: str) -> UsageError:
        kind = rec.devices[dev].get("type")
        io = ", ".join([f"reads {n} [{u}]" for n, u in reads[dev]] + [f"writes {n} [{u}]" for n, u, _ in writes[dev]])
        return UsageError(f"{rec.dir}: device {dev} ({kind}; {io or 'no signals'}) cannot be substituted by the "
                          f"simulated testbed: {why}")

    for dev in rec.devices:
        left = list(writes[dev])

        def take(unit: str, dev: str = dev, left: list[tuple[str, str, bool]] = left) -> str | None:
            found = sorted((w for w in left if w[1] == unit), key=lambda w: not w[2])
            if len(found) > 1 and found[1][2]:
                raise refuse(dev, f"two {unit} signals read by blocks ({found[0][0]}, {found[1][0]}): the simulated "
                                  "device has one")
            if not found:
                return None
            left.remove(found[0])
            return found[0][0]

        subs: dict[str, dict[str, Any]] = {}
        cmd = reads[dev]
        if len(cmd) > 1 or (cmd and cmd[0][1] not in ("rad/s", "m/s")):
            raise refuse(dev, "the simulated testbed takes one wheel-speed command [rad/s] or one carriage-velocity "
                              "command [m/s] per device")
        if cmd and cmd[0][1] == "rad/s":
            subs[dev] = {"type": "sim.wheel_motor", "signals": {"omega_cmd": cmd[0][0],
                                                                "omega": take("rad/s") or f"{dev}_omega"}}
        elif cmd:
            subs[dev] = {"type": "sim.carriage", "mode": "servo",
                         "signals": {"v_cmd": cmd[0][0], "v_c": take("m/s") or f"{dev}_v_c"}}
        elif (v := take("m/s")) is not None:
            subs[dev] = {"type": "sim.carriage", "mode": "free", "signals": {"v_c": v}}
        if not cmd and (f := take("N")) is not None:
            subs[dev if dev not in subs else f"{dev}_force"] = {"type": "sim.force_sensor", "signals": {"F_hat": f}}
        while (x := take("m")) is not None:
            subs[dev if dev not in subs else f"{dev}_{x}"] = {
                "type": "sim.scale", "axis": "vertical" if x in ("sinkage", "z") else "horizontal", "signals": {"x": x}}
        for name, unit, by_block in left:
            if by_block:
                raise refuse(dev, f"a block reads its {name} [{unit}], which no simulated device measures")
            plan.not_simulated.append({"signal": name, "device": dev})
        for sub, spec in subs.items():
            new[sub if sub not in new else f"{sub}_"] = {**spec, "testbed": bed}
        plan.substituted[dev] = list(subs)
    plan.overrides = ["devices={}", *(f"devices.{n}={json.dumps(spec)}" for n, spec in new.items())]
    return plan


def _testbed(station: Station, option: str) -> Any:
    beds = [d for d in station.devices if d.type.name == TESTBED]
    if len(beds) != 1:
        raise UsageError(f"the what-if's station has {len(beds)} {TESTBED} devices: the soil is set on exactly one",
                         option=option)
    return beds[0]


def _port(station: Station, kind: str, port: str, **params: Any) -> str:
    """The signal of ``port`` of the (first) device of type ``kind`` with ``params``; ``port`` itself when none."""
    for d in station.devices:
        if d.type.name == kind and all(d.params.get(k) == v for k, v in params.items()):
            return str(d.signals.get(port, port))
    return port


def calibrated_soil(rec: RecordedRun, station: Station, *, settle: float = 5.0) -> tuple[Any, dict[str, Any]]:
    """The soil fitted to ``rec``'s own record (module docstring), and its soil file's mapping.
    The wheel (``r``, ``b``) and load ``W`` are the what-if testbed's; the signals its devices'."""
    from hilsplc.analysis.calibrate import DEFAULT_FIT, fit_soil, run_samples, soil_document
    from hilsplc.analysis.runs import load_run
    from hilsplc.errors import CompareError
    from hilsplc.sim.soil import WheelGeometry
    from hilsplc.sim.soil_file import testbed_soil

    bed = _testbed(station, "--calibrate")
    start = testbed_soil(bed.params, station.path.parent if station.path else Path.cwd(), f"devices.{bed.name}")
    sig = {"omega": _port(station, "sim.wheel_motor", "omega"), "v": _port(station, "sim.carriage", "v_c"),
           "sinkage": _port(station, "sim.scale", "x", axis="vertical"), "force": _port(station, "sim.force_sensor",
                                                                                    "F_hat")}
    try:
        run = load_run(rec.dir)
        for name in sig.values():
            if name not in run.columns:
                raise CompareError(f"{rec.dir}: no signal {name} recorded (the calibration needs slip, sinkage and "
                                   f"force: {', '.join(sig.values())})")
        samples = run_samples(run, r=float(bed.params["r"]), W=float(bed.params["W"]), settle=settle, **sig)
        fit = fit_soil(samples, WheelGeometry(float(bed.params["r"]), float(bed.params["b"])), start, DEFAULT_FIT)
    except (HilsError, ValueError) as exc:
        raise UsageError(f"cannot calibrate the soil from the record: {exc}", option="--calibrate") from None
    for warning in fit.warnings:
        log.warning("whatif: calibrate: %s", warning)
    return fit.soil, soil_document(fit, "whatif-calibrated", f"fitted by hilsplc whatif --calibrate to {rec.dir}")


def soil_overrides(station: Station, soil: Any, option: str) -> list[str]:
    """Every soil key of the station's one ``sim.testbed`` set to ``soil``'s (its ``soil`` file reference cleared)."""
    from hilsplc.sim.soil_file import soil_mapping
    name = _testbed(station, option).name
    keys = [f"devices.{name}.{k}={json.dumps(v)}" for k, v in soil_mapping(soil).items()]
    return [f"devices.{name}.soil=null", *keys]


def whatif_station(rec: RecordedRun, sets: Sequence[str], registry: Registry, *, soil: str | None = None,
                   calibrate: bool = False) -> tuple[Station, Plan, dict[str, Any] | None]:
    """The what-if's station (module docstring), its plan, and the fitted soil file's mapping (``calibrate``)."""
    if soil is not None and calibrate:
        raise UsageError("give --soil or --calibrate, not both", option="--soil")
    plan = Plan([*rec.overrides]) if rec.simulated(registry) else substitute(rec)
    if plan.substituted:
        plan.overrides = [*rec.overrides, *plan.overrides]
    source = str(rec.dir / STATION_COPY)

    def parse(extra: Sequence[str]) -> Station:
        try:
            return parse_station(rec.station_text, registry, source=source, path=rec.station_path,
                                 overrides=[*plan.overrides, *extra, *sets])
        except StationError as exc:
            raise UsageError(f"{rec.dir}: the what-if's station is invalid: {exc}") from None

    station, document = parse(()), None
    if soil is not None or calibrate:
        if calibrate:
            params, document = calibrated_soil(rec, station)
        else:
            from hilsplc.sim.soil_file import load_soil
            try:
                params = load_soil(soil or "", Path.cwd())
            except StationError as exc:
                raise UsageError(str(exc), option="--soil") from None
        # before the --set: a --set devices.testbed.phi=... still applies on top
        plan.overrides = [*plan.overrides, *soil_overrides(station, params, "--calibrate" if calibrate else "--soil")]
        station = parse(())
    plan.overrides = [*plan.overrides, *sets]
    return station, plan, document


def whatif(run_dir: Path, sets: Sequence[str], out: Path | None, registry: Registry, *, soil: str | None = None,
           calibrate: bool = False, duration: float | None = None) -> tuple[int, Path, dict[str, Any]]:
    """The what-if of ``run_dir`` into ``out`` (default ``run_dir/whatif-<UTC time>``): (exit status, its
    directory, its summary). UsageError for what cannot be re-run (module docstring)."""
    rec = RecordedRun(run_dir)
    station, plan, document = whatif_station(rec, sets, registry, soil=soil, calibrate=calibrate)
    seed = None if any(s.partition("=")[0].strip() == "station.seed" for s in sets) else rec.seed
    session = Session(station, clock="virtual", seed=seed, registry=registry)
    online, refused = recorded_changes(session.assembly, rec.summary)
    if refused:
        raise UsageError(f"{run_dir / SUMMARY}: {refused}")
    out = out or new_run_dir(run_dir, "whatif")
    soil_name = "calibrated" if calibrate else soil or ("sim.testbed's own" if plan.substituted else "recorded")
    base = {"whatif_of": str(run_dir), "overrides": plan.overrides,
            "whatif": {"of": str(run_dir), "sets": list(sets), "soil": soil_name, "substituted": plan.substituted,
                       "not_simulated": plan.not_simulated,
                       "fit": None if document is None else {"soil": document["soil"],
                                                             "warnings": document["fit"].get("warnings", [])}}}
    result = session.executive(out, duration=duration if duration is not None else rec.duration(),
                               summary_base=base, online=online).run()
    if document is not None:
        import yaml
        (out / SOIL_FILE).write_text("# written by hilsplc whatif --calibrate (docs/whatif.md)\n"
                                     + yaml.safe_dump(document, sort_keys=False, width=100))
    return result.exit_code, out, result.summary


__all__ = ["Plan", "RecordedRun", "calibrated_soil", "soil_overrides", "substitute", "whatif", "whatif_station"]
