"""Building a station's components: instances from specs, wired and bound.

:func:`build` constructs every device and block of a validated
:class:`~hilsplc.station.spec.Station` (constructors must not touch hardware), checks
the wiring (:func:`hilsplc.station.image.wire`) and binds each component to its slots of the
process image. Nothing is opened: that is the executive's ``configure`` step.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from hilsplc.contract.clock import Clock
from hilsplc.contract.component import Block, Context, Device
from hilsplc.errors import HilsError, StationError
from hilsplc.ports import Claim
from hilsplc.station.image import ProcessImage, Wired, wire
from hilsplc.station.instances import InstanceSpec
from hilsplc.station.spec import Station


@dataclass
class Assembly:
    """The built station: components in station order, the process image and the clock.

    (Named so as not to be confused with the HILS "plant", which is the testbed itself.)
    """

    station: Station
    devices: list[Device]
    blocks: list[Block]
    image: ProcessImage
    clock: Clock


def _construct(spec: InstanceSpec, ctx: Context) -> Device | Block:
    try:
        return spec.type.cls(spec.name, spec.params, ctx)
    except StationError as exc:
        if exc.location is None:  # a constructor's own check: point at the key, else the instance
            prefix = f"{spec.kind}s.{spec.name}."
            key = exc.key or f"{spec.kind}s.{spec.name}"
            sub = key[len(prefix):] if key.startswith(prefix) else ""
            where = spec.raw.where(sub) if sub and "." not in sub and sub in spec.raw else spec.location
            raise StationError(exc.message, location=where, key=key) from None
        raise
    except HilsError:
        raise
    except (ValueError, TypeError) as exc:
        raise StationError(str(exc), location=spec.location, key=f"{spec.kind}s.{spec.name}") from None
    except Exception as exc:  # a bug in a plugin: name it, its distribution and the instance
        info = spec.type
        raise StationError(f"{info.kind} type {info.name!r} ({info.plugin.distribution} {info.plugin.version}) "
                           f"failed to build: {type(exc).__name__}: {exc}", location=spec.location,
                           key=f"{spec.kind}s.{spec.name}") from None


def _check_order(station: Station, uses: list[tuple[InstanceSpec, str]]) -> None:
    """A device used by another (a shared resource) must be declared before it: it is configured
    and activated before its users and made safe and closed after them (station order)."""
    order = {d.name: k for k, d in enumerate(station.devices)}
    for user, name in uses:
        if user.kind == "device" and order[name] > order[user.name]:
            raise StationError(f"uses device {name!r}, which is declared after it: declare a shared resource "
                               f"before the devices that use it (it is opened before them and closed after them)",
                               location=user.location, key=f"devices.{user.name}")


def _check_claims(station: Station, devices: list[Device]) -> None:
    """No two devices may claim one thing: a StationError at the second instance that names the first one's
    file:line too. A device type says what it alone may use with an optional method ``claims()``, a list of
    :class:`hilsplc.ports.Claim` (its port, its bus channel, its CAN ids) made from its parameters without
    touching hardware (docs/plugins.md); a type without one claims nothing."""
    taken: dict[tuple[object, ...], list[tuple[Claim, InstanceSpec]]] = {}
    for spec, dev in zip(station.devices, devices):
        method = getattr(dev, "claims", None)
        if method is None:
            continue
        try:
            claims = list(method())
        except HilsError:
            raise
        except Exception as exc:  # a bug in a plugin: name the instance
            raise StationError(f"{type(exc).__name__} in claims(): {exc}", location=spec.location,
                               key=f"devices.{spec.name}") from None
        for claim in claims:
            for earlier, other in taken.get(claim.key, ()):
                if other.name != spec.name and claim.conflicts(earlier):
                    same = "" if earlier.what == claim.what else f" (there: {earlier.what})"
                    raise StationError(f"{claim.what} is also used by devices.{other.name} at {other.location}"
                                       f"{same}: one owner per piece of hardware", location=spec.location,
                                       key=f"devices.{spec.name}")
            taken.setdefault(claim.key, []).append((claim, spec))


def build(station: Station, clock: Clock, *, seed: int | None = None) -> Assembly:
    """Construct, wire and bind the station's components (no hardware is touched)."""
    devices: dict[str, Device] = {}
    uses: list[tuple[InstanceSpec, str]] = []  # (user, device it looked up)

    def lookup_for(user: InstanceSpec) -> Callable[[str], Device]:
        def lookup(name: str) -> Device:
            try:
                dev = devices[name]
            except KeyError:
                raise StationError(f"no device named {name!r} (devices: {', '.join(devices) or 'none'})",
                                   location=None) from None
            uses.append((user, name))
            return dev
        return lookup

    station_dir = station.path.parent if station.path else Path.cwd()
    run_seed = station.seed if seed is None else seed
    wired: list[Wired] = []
    built: list[Device | Block] = []
    for spec in station.devices + station.blocks:
        ctx = Context(name=spec.name, period=spec.period or station.scan.period, clock=clock, seed=run_seed,
                      station_dir=station_dir, lookup=lookup_for(spec), source=str(spec.location),
                      devices=lambda: MappingProxyType(devices))
        comp = _construct(spec, ctx)
        if spec.kind == "device":
            devices[spec.name] = comp  # type: ignore[assignment]  # the registry checked a device type is a Device
        built.append(comp)
        wired.append(Wired(f"{spec.kind}s.{spec.name}", comp, spec.signals, spec.location))
    _check_claims(station, [c for c in built if isinstance(c, Device)])  # one owner per port: before the wiring
    image, slots = wire(wired)
    scanned = [c for c in built if isinstance(c, Device) and c.STATUS_COLUMN
               and (c.has_read or c.has_write or c.has_end_of_scan)]
    image = image.with_status([d.name for d in scanned])  # a status column per scanned device
    for spec, comp, slot in zip(station.devices + station.blocks, built, slots):
        try:
            comp.bind(image.values, slot)
            comp.link()
        except HilsError as exc:
            if isinstance(exc, StationError) and exc.location is None:
                raise StationError(exc.message, location=spec.location,
                                   key=exc.key or f"{spec.kind}s.{spec.name}") from None
            raise
        except Exception as exc:
            raise StationError(f"{type(exc).__name__} while binding: {exc}", location=spec.location,
                               key=f"{spec.kind}s.{spec.name}") from None
    _check_order(station, uses)
    return Assembly(station, [c for c in built if isinstance(c, Device)], [c for c in built if isinstance(c, Block)],
                    image, clock)
