"""The emulated rig: the soil physics coupled to the real protocols' emulators, on the monotonic clock.

Contract
--------
* :class:`Coupling` is one physics step of the rig, without threads: it reads the drives'
  actual velocity and position (encoder counts, through :class:`DriveScaling`: the carriage
  in m/s and m, the wheel in rad/s), advances :class:`~.physics.SoilPhysics` by ``dt`` with
  them, then sets the Leptrino sensor's forces (``Fx`` = the measured force, ``Fz`` = ``W``,
  the rest 0) and the two scales (horizontal: the carriage position from the carriage drive's
  encoder; vertical: the sinkage), both in the scales' wire unit, mm.
* :class:`EmulatedRig` owns what the real rig has: a fake slcan adapter on a pty with the wheel
  drive (node ``wheel_node``, velocity lag ``tau_motor``) and the carriage drive (node
  ``carriage_node``, velocity lag ``tau_servo``) behind it on ONE CAN bus, the Leptrino sensor
  on a pty and two serial scales on ptys. :meth:`EmulatedRig.start` starts them and a physics
  thread that runs :class:`Coupling` every ``step`` seconds on absolute monotonic deadlines,
  with the measured time since the previous step as ``dt`` (a late step integrates the real
  time that passed; one more than a step late is counted in ``late_steps`` and the deadlines
  restart from now, no burst). The drives' own tick threads run their lags at the same tick.
  An exception ends the physics thread with ``failure`` set to what it was (the physics then
  stands still: the command exits on it).
* The CAN frames are counted by a listener on the bus, drained every physics step:
  ``frames_from_master`` are those hilsplc sends (NMT 0x000, SYNC 0x080, RPDOs 1-4 (0x200, 0x300, 0x400, 0x500 + node),
  SDO requests 0x600-0x67F, its heartbeat 0x700 + 0x7F), ``frames_from_drives`` all others.
* Stable names: :meth:`EmulatedRig.start` makes symlinks ``leptrino``, ``can``, ``x_scale``,
  ``z_scale`` in ``links`` to the ptys (created, or replaced atomically) and, if ``ports_file``
  is given, writes it atomically (JSON, :meth:`EmulatedRig.describe`) once everything runs.
  :meth:`EmulatedRig.close` stops the physics, the emulators and the adapter, then removes the
  ports file and each link that still points to this rig's pty. Idempotent.
* A failure to start (the links directory not writable, a soil model that cannot be solved)
  is a :class:`~hilsplc.errors.UsageError` naming what failed; nothing started is left running.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import can

from hilsplc import UsageError
from hilsplc_can.slcan_emulator import SlcanAdapter
from hilsplc_cia402.emulator import DriveEmulator
from hilsplc_leptrino.emulator import LeptrinoEmulator
from hilsplc_serial_scale.emulator import ScaleEmulator

from .physics import RigParams, SoilPhysics

PORT_NAMES = ("leptrino", "can", "x_scale", "z_scale")
"""The links the rig makes, one per port."""
MASTER_HEARTBEAT_ID = 0x700 + 0x7F
"""hilsplc's heartbeat (``hilsplc_cia402.cia402.MASTER_NODE_ID`` 0x7F)."""
MM = 1000.0
"""Scale wire units (mm) per metre."""


def from_master(can_id: int) -> bool:
    """True for a frame hilsplc (the CANopen master) sends: NMT, SYNC, RPDO, SDO request, its heartbeat."""
    return can_id in (0x000, 0x080, MASTER_HEARTBEAT_ID) or can_id & 0x780 in (0x200, 0x300, 0x400, 0x500, 0x600)


@dataclass(frozen=True)
class DriveScaling:
    """Encoder counts of the two drives in physical units; the same numbers as the station's ``cia402.drive``
    devices (``counts_per_rev`` per motor rev; the carriage ``lead`` [m per motor rev], the wheel
    ``gear_ratio`` motor revs per wheel rev; 0x606C in counts/s)."""

    carriage_lead: float = 0.005
    carriage_counts_per_rev: int = 10000
    wheel_gear_ratio: float = 100.0
    wheel_counts_per_rev: int = 4096

    @property
    def metres_per_count(self) -> float:
        return self.carriage_lead / self.carriage_counts_per_rev

    @property
    def radians_per_count(self) -> float:
        return 2.0 * math.pi / (self.wheel_counts_per_rev * self.wheel_gear_ratio)


class Drive(Protocol):
    """What the coupling reads of a drive: actual velocity [counts/s] and position [counts]."""

    velocity: float
    position: float


class ForceSensor(Protocol):
    def set_forces(self, fx: float, fy: float = 0.0, fz: float = 0.0, mx: float = 0.0, my: float = 0.0,
                   mz: float = 0.0) -> None: ...


class Scale(Protocol):
    position: float


class Coupling:
    """One physics step from the drives to the sensors; see the module docstring."""

    def __init__(self, physics: SoilPhysics, scaling: DriveScaling, wheel: Drive, carriage: Drive,
                 sensor: ForceSensor, x_scale: Scale, z_scale: Scale):
        self.physics, self.scaling = physics, scaling
        self.wheel, self.carriage = wheel, carriage
        self.sensor, self.x_scale, self.z_scale = sensor, x_scale, z_scale
        self.x = 0.0
        self._m_per_count = scaling.metres_per_count
        self._rad_per_count = scaling.radians_per_count

    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` [s] from the drives' state; update the sensor and the scales."""
        ph = self.physics
        v = self.carriage.velocity * self._m_per_count
        omega = self.wheel.velocity * self._rad_per_count
        self.x = self.carriage.position * self._m_per_count
        ph.step(dt, v, omega)
        self.sensor.set_forces(ph.f_meas, 0.0, ph.params.W)
        self.x_scale.position = self.x * MM
        self.z_scale.position = ph.h * MM


class EmulatedRig:
    """The emulated single-wheel testbed behind its real protocols; see the module docstring."""

    def __init__(self, params: RigParams, *, links: Path, ports_file: Path | None = None,
                 scaling: DriveScaling | None = None, wheel_node: int = 2, carriage_node: int = 3,
                 step: float = 0.001, leptrino_rate: float = 1200.0):
        if not 0.0 < step <= 0.01:
            raise UsageError(f"--step must be in (0, 0.01] s, got {step}")
        self.params = params
        self.links = Path(links)
        self.ports_file = ports_file
        self.scaling = scaling or DriveScaling()
        self.wheel_node, self.carriage_node = wheel_node, carriage_node
        self.step = step
        self.leptrino_rate = leptrino_rate
        try:
            self.physics = SoilPhysics(params)
        except ValueError as exc:
            raise UsageError(f"soil model: {exc}") from None
        self.channel = f"hilsplc-rig-{os.getpid()}-{id(self):x}"
        self.ptys: dict[str, str] = {}
        self.frames_from_master = 0
        self.frames_from_drives = 0
        self.steps = 0
        self.late_steps = 0
        self.failure: str | None = None
        self.t0 = 0.0
        self._closers: list[Any] = []
        self._made_links: dict[Path, str] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.coupling: Coupling | None = None

    # ------------------------------------------------------------- lifecycle

    def start(self) -> EmulatedRig:
        """Start the emulators, the physics thread, the links and the ports file (module docstring)."""
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def _start(self) -> None:
        p = self.params
        adapter = SlcanAdapter(self.channel)
        self._closers.append(adapter.close)
        self.counter = can.Bus(interface="virtual", channel=self.channel)
        self._closers.append(self.counter.shutdown)
        wheel = DriveEmulator(self.channel, self.wheel_node, tau=max(p.tau_motor, 1e-6), tick=self.step)
        self._closers.append(wheel.close)
        carriage = DriveEmulator(self.channel, self.carriage_node, tau=max(p.tau_servo, 1e-6), tick=self.step)
        self._closers.append(carriage.close)
        sensor = LeptrinoEmulator((0.0, 0.0, p.W, 0.0, 0.0, 0.0), rate=self.leptrino_rate).start()
        self._closers.append(sensor.stop)
        x_scale, z_scale = ScaleEmulator().start(), ScaleEmulator().start()
        self._closers += [x_scale.stop, z_scale.stop]
        self.adapter, self.wheel, self.carriage, self.sensor = adapter, wheel, carriage, sensor
        self.x_scale, self.z_scale = x_scale, z_scale
        self.coupling = Coupling(self.physics, self.scaling, wheel, carriage, sensor, x_scale, z_scale)
        self.coupling.step(0.0)
        self.ptys = {"leptrino": sensor.port, "can": adapter.port, "x_scale": x_scale.port, "z_scale": z_scale.port}
        self._make_links()
        self.t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="rig-physics", daemon=True)
        self._thread.start()
        if self.ports_file is not None:
            self._write_ports_file(self.ports_file)

    def _make_links(self) -> None:
        try:
            self.links.mkdir(parents=True, exist_ok=True)
            for name in PORT_NAMES:
                link, tmp = self.links / name, self.links / f".{name}.{os.getpid()}"
                tmp.unlink(missing_ok=True)
                os.symlink(self.ptys[name], tmp)
                os.replace(tmp, link)
                self._made_links[link] = self.ptys[name]
        except OSError as exc:
            raise UsageError(f"cannot make the port links in {self.links}: {exc.strerror or exc}") from None

    def _write_ports_file(self, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(self.describe(), indent=2) + "\n")
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise UsageError(f"cannot write the ports file {path}: {exc.strerror or exc}") from None

    def describe(self) -> dict[str, Any]:
        """What the ports file holds: the links and their ptys, the nodes, the scaling, the physics, the pid."""
        return {"pid": os.getpid(), "links": {name: str(self.links / name) for name in PORT_NAMES},
                "ptys": dict(self.ptys), "nodes": {"wheel": self.wheel_node, "carriage": self.carriage_node},
                "scaling": asdict(self.scaling), "physics": asdict(self.params), "step": self.step}

    def close(self) -> None:
        """Stop everything, remove the ports file and this rig's links (module docstring). Idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(2.0)
        if self.ports_file is not None and self._made_links:
            self.ports_file.unlink(missing_ok=True)
        for link, target in self._made_links.items():
            try:
                if os.readlink(link) == target:
                    link.unlink()
            except OSError:
                pass
        self._made_links = {}
        closers, self._closers = self._closers, []
        for close in reversed(closers):
            close()

    def __enter__(self) -> EmulatedRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------- physics thread

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # an emulator that went away, a bug: said, never a silently frozen rig
            self.failure = f"physics thread: {type(exc).__name__}: {exc}"

    def _loop(self) -> None:
        coupling, counter, step = self.coupling, self.counter, self.step
        assert coupling is not None
        last = deadline = time.monotonic()
        while not self._stop.is_set():
            deadline += step
            delay = deadline - time.monotonic()
            if delay > 0.0:
                if self._stop.wait(delay):
                    return
            elif delay < -step:
                self.late_steps += 1
                deadline = time.monotonic()
            now = time.monotonic()
            coupling.step(now - last)
            last = now
            self.steps += 1
            while (msg := counter.recv(0.0)) is not None:
                if from_master(msg.arbitration_id):
                    self.frames_from_master += 1
                else:
                    self.frames_from_drives += 1

    def state_line(self) -> str:
        """One line of the rig's state, for ``--print-every``."""
        ph = self.physics
        x = self.coupling.x if self.coupling is not None else 0.0
        return (f"t={time.monotonic() - self.t0:.3f} s v={ph.v:.6f} m/s omega={ph.omega:.5f} rad/s s={ph.s:.4f} "
                f"DP={ph.dp:.3f} N Fx={ph.f_meas:.3f} N h={ph.h * MM:.3f} mm x={x * MM:.3f} mm "
                f"frames_from_master={self.frames_from_master} frames_from_drives={self.frames_from_drives} "
                f"steps={self.steps} late_steps={self.late_steps}")
