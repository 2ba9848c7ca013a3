"""Soil files: a soil's parameters in YAML, named (the soils shipped in ``soils/``) or by path.

A soil file is a mapping with the key ``soil``: the soil keys of ``sim.testbed``
(:data:`~hilsplc.sim.loaded_soil.SOIL_KEYS`: ``c`` [Pa], ``phi`` [deg], ``n``, ``k_c``, ``k_phi``,
``rho`` [kg/m^3], ``K`` [m], ``a0``, ``a1``, ``kappa``), plain numbers in those units; a key left out
is Toyoura sand's. Any other top-level key (``name``, ``description``, ``fit``: what ``hilsplc
calibrate`` fitted, to what, with which residuals) is for the reader and is not read here::

    name: toyoura
    description: Toyoura sand (Ishigami 2007 lineage): the simulated testbed's defaults
    soil: {c: 0, phi: 38, n: 1.703, k_c: 0, k_phi: 122.7, rho: 1490, K: 0.0283}

A reference to a soil (``sim.testbed``'s ``soil``, a value of ``rover.virtual_wheels``' ``soils``,
``hilsplc calibrate --soil``, ``hilsplc experiment --soil``) is a **name** (letters, digits, ``-``,
``_``: ``soils/NAME.yaml`` of hilsplc's own soils, :func:`soil_names`) or a **path** (anything with
a ``/`` or ending in ``.yaml``/``.yml``), relative to the station file's folder (the working folder
for the commands).

Errors are :class:`~hilsplc.errors.StationError` naming the file and the key.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from hilsplc.errors import StationError
from hilsplc.sim.loaded_soil import SOIL_KEYS, soil_params
from hilsplc.sim.soil import SoilParams

SOILS_DIR = Path(__file__).resolve().parent.parent / "soils"
"""hilsplc's own soils (the package's ``soils/``, a link to the top-level ``soils/`` of the source tree)."""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
MAX_BYTES = 1 << 20


def soil_names() -> list[str]:
    """The names of hilsplc's own soils."""
    return sorted(p.stem for p in SOILS_DIR.glob("*.yaml"))


def is_soil_name(ref: str) -> bool:
    """A reference by name (hilsplc's soils), not by path."""
    return "/" not in ref and not ref.endswith((".yaml", ".yml"))


def soil_path(ref: str, base: Path) -> Path:
    """The file a soil reference names (see the module docstring). StationError for an unknown name."""
    if is_soil_name(ref):
        if not _NAME.fullmatch(ref):
            raise StationError(f"soil {ref!r}: not a soil name (letters, digits, - and _) nor a path to a .yaml file")
        path = SOILS_DIR / f"{ref}.yaml"
        if not path.is_file():
            raise StationError(f"soil {ref!r}: no such soil (hilsplc's soils: {', '.join(soil_names())}; "
                               "or give a path to a soil file)")
        return path
    return (base / ref) if not Path(ref).is_absolute() else Path(ref)


def read_soil_file(path: Path) -> dict[str, Any]:
    """The whole mapping of a soil file, checked: its ``soil`` holds only soil keys with numbers."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StationError(f"soil file {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_BYTES:
        raise StationError(f"soil file {path}: {len(data)} bytes, more than a soil file holds ({MAX_BYTES})")
    try:
        doc = yaml.safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise StationError(f"soil file {path}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("soil"), dict):
        raise StationError(f"soil file {path}: expected a mapping with the key soil (a mapping of "
                           f"{', '.join(SOIL_KEYS)})")
    for key, value in doc["soil"].items():
        values = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(x, float) and not math.isfinite(x) for x in values):
            raise StationError(f"soil file {path}: soil.{key}: not a finite number: {value!r}")
    try:
        soil_params(doc["soil"])
    except ValueError as exc:
        text = str(exc)
        raise StationError(f"soil file {path}: " + (text.removeprefix("SoilParams: ") if text.startswith(
            "SoilParams: ") else f"soil.{text}")) from None
    return doc


def load_soil(ref: str, base: Path) -> SoilParams:
    """The soil a reference names (a name or a path relative to ``base``). StationError when it cannot."""
    path = soil_path(ref, base)
    return soil_params(read_soil_file(path)["soil"])


def soil_mapping(soil: SoilParams) -> dict[str, Any]:
    """The soil keys of ``soil`` (the ``soil`` mapping of a soil file, units as ``sim.testbed``'s)."""
    out: dict[str, Any] = {}
    for key in SOIL_KEYS:
        value = getattr(soil, "phi_deg" if key == "phi" else key)
        out[key] = [float(x) for x in value] if key == "kappa" else float(value)
    return out


def testbed_soil(params: Mapping[str, Any], station_dir: Path, key: str) -> SoilParams:
    """The soil of a ``sim.testbed``'s parameters: its ``soil`` file when it names one (then none of the
    soil keys may differ from Toyoura sand's defaults: they would be ignored), else its soil keys.
    StationError (with ``key``, the component's key in the station) when it cannot be made."""
    ref = params.get("soil")
    try:
        if ref is None:
            return soil_params({k: params[k] for k in SOIL_KEYS if k in params})
        defaults = soil_mapping(SoilParams())
        here = [k for k in SOIL_KEYS if k in params and _plain(params[k]) != defaults[k]]
        if here:
            raise StationError(f"{', '.join(here)} set beside soil {ref!r}: set them in the soil file, or leave "
                               "out soil", key=f"{key}.soil")
        return load_soil(str(ref), station_dir)
    except StationError as exc:
        raise StationError(str(exc), key=exc.key or f"{key}.soil") from None
    except ValueError as exc:
        raise StationError(str(exc), key=key) from None


def _plain(value: Any) -> Any:
    return [float(x) for x in value] if isinstance(value, (list, tuple)) else float(value)
