"""The soil that ``rover.virtual_wheels`` learns from the hardware wheel (its ``learn`` key).

Contract. :class:`SoilLearner` takes, every scan, the hardware wheel's slip ``s`` (from the rover's
velocity and the wheel's measured angular velocity), its load ``W``, its measured force and its
sinkage (:meth:`SoilLearner.add`: a few float additions into preallocated bins of 0.01 in slip and
5 N in load; nothing else on the scan thread), and every ``every`` seconds wakes a worker thread (an
event set), which takes a snapshot of the bins with at least 3 scans, refits the learned parameters
(:func:`hilsplc.sim.soil_fit.fit_soil`, from the current estimate) and builds the virtual wheels' new
:class:`~hilsplc.sim.loaded_soil.LoadedSoil` (about 150 ms). The scan thread picks a finished refit up
at its next :meth:`poll` (one attribute read): the virtual wheels switch to the new soil from that
scan on. A refit that fails keeps the soil and is counted. Only forward driving (``0 < s < 1``) after
``settle`` seconds is learned. The worker is a daemon thread: a run that ends drops a refit in flight.
On the virtual clock the refit runs on the scan thread instead (``inline``), so that a simulation's
result is the same on any machine: the soil then changes at the scan after the one it is due at.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from hilsplc.sim.loaded_soil import LoadedSoil
from hilsplc.sim.soil import SoilParams, WheelGeometry
from hilsplc.sim.soil_fit import MIN_SCANS, Samples, fit_soil

SLIP_BINS = 100
LOAD_STEP = 5.0


class SoilLearner:
    """See the module docstring. ``names``: the soil keys learned (``K``, ``k_phi``, ...)."""

    def __init__(self, geom: WheelGeometry, soil: SoilParams, names: Sequence[str], loads: Sequence[float],
                 every: float, settle: float, *, inline: bool = False):
        self.geom, self.soil, self.names = geom, soil, tuple(names)
        self.inline = inline
        """Refit on the scan thread, done by the next poll (the virtual clock: a simulation's result must not
        depend on how fast the machine is)."""
        self.loads = tuple(loads)
        self.every, self.settle = float(every), float(settle)
        self._w0 = math.floor(min(loads) / LOAD_STEP)
        self._nw = int(math.ceil(max(loads) / LOAD_STEP)) - self._w0 + 1
        self.reset()

    def reset(self) -> None:
        n = SLIP_BINS * self._nw
        self._n = [0] * n
        self._sums = [[0.0] * n for _ in range(6)]  # s, W, F, F^2, z, z^2
        self._next = self.every
        self._busy = False
        if not hasattr(self, "_worker"):
            self._worker: threading.Thread | None = None
            self._wake = threading.Event()
            self._request: tuple[int, float] | None = None
            self.running = False
            """The worker is refitting."""
        self._result: Any = None
        self._generation = getattr(self, "_generation", 0) + 1
        self.updates: list[dict[str, Any]] = []
        self.failures: list[str] = []
        self.stderr = {k: math.nan for k in self.names}

    def add(self, t: float, s: float, W: float, F: float, z: float) -> None:
        """One scan of the hardware wheel (scan thread)."""
        if t < self.settle or not 0.0 < s < 1.0 or F != F or z != z:
            return
        wb = int(W / LOAD_STEP + 0.5) - self._w0
        if not 0 <= wb < self._nw:
            return
        k = wb * SLIP_BINS + int(s * SLIP_BINS)
        self._n[k] += 1
        ss, sw, sf, sf2, sz, sz2 = self._sums
        ss[k] += s
        sw[k] += W
        sf[k] += F
        sf2[k] += F * F
        sz[k] += z
        sz2[k] += z * z

    def due(self, t: float) -> bool:
        """Time for a refit, and none running (scan thread)."""
        return t >= self._next and not self._busy

    def start(self, t: float) -> None:
        """Ask for a refit at ``t`` (scan thread, every ``every`` s): the worker takes its own snapshot of the
        bins, so the scan thread only sets an event (inline: the refit itself)."""
        self._next = t + self.every
        self._busy = True
        if self.inline:
            self._refit(self._generation, t)
            return
        if self._worker is None:
            self._worker = threading.Thread(target=self._serve, name="hilsplc-soil-learn", daemon=True)
            self._worker.start()
        self._request = (self._generation, t)
        self._wake.set()

    def _serve(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            request, self._request = self._request, None
            if request is not None:
                self.running = True
                try:
                    self._refit(*request)
                finally:
                    self.running = False

    def _snapshot(self) -> Samples | None:
        n = np.asarray(self._n, dtype=float)
        keep = n >= MIN_SCANS
        if keep.sum() < len(self.names):
            return None
        ss, sw, sf, sf2, sz, sz2 = (np.asarray(x)[keep] for x in self._sums)
        m = n[keep]
        F, z = sf / m, sz / m
        se_F = np.sqrt(np.maximum(sf2 / m - F * F, 0.0) / np.maximum(m - 1, 1))
        se_z = np.sqrt(np.maximum(sz2 / m - z * z, 0.0) / np.maximum(m - 1, 1))
        return Samples(ss / m, sw / m, F, z, se_F, se_z, m.astype(int), runs=("online",))

    def _refit(self, gen: int, t: float) -> None:
        samples = self._snapshot()  # (a bin the scan thread adds to meanwhile is off by a scan at most)
        if samples is None:
            self._result = (gen, t, None, None)
            return
        try:
            fit = fit_soil(samples, self.geom, self.soil, self.names)
            loaded = LoadedSoil(self.geom, fit.soil, self.loads)
            self._result = (gen, t, fit, loaded)
        except Exception as exc:  # a fit that does not converge, a soil that cannot carry a load
            self._result = (gen, t, exc, None)

    def poll(self) -> LoadedSoil | None:
        """A finished refit's new soil for the virtual wheels, or None (scan thread, every scan)."""
        result = self._result
        if result is None:
            return None
        self._result, self._busy = None, False
        gen, t, fit, loaded = result
        if gen != self._generation or fit is None:  # a reset since, or too few samples yet
            return None
        if loaded is None:
            self.failures.append(f"t = {t:g} s: {type(fit).__name__}: {fit}")
            return None
        self.soil = fit.soil
        self.stderr = dict(fit.stderr)
        self.updates.append({"t": t, "samples": len(fit.samples), "values": {k: fit.value(k) for k in self.names},
                             "stderr": dict(fit.stderr), "force_rms": fit.force_rms, "warnings": list(fit.warnings)})
        return loaded

    def value(self, name: str) -> float:
        return float(getattr(self.soil, "phi_deg" if name == "phi" else name))

    def info(self) -> dict[str, Any]:
        """The estimate and every update, for the run's summary."""
        return {"learned": list(self.names), "estimate": {k: self.value(k) for k in self.names},
                "stderr": dict(self.stderr), "updates": list(self.updates), "failures": list(self.failures)}
