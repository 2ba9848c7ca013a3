"""``odrive.axis``: one ODrive axis, velocity-controlled over CAN simple on a shared ``can.bus``.

Contract
--------
* Ports: READS ``cmd``, WRITES ``vel``, ``pos``, ``axis_state``, ``axis_error``. With
  ``quantity: angular`` ``cmd``/``vel`` are the wheel's rad/s and ``pos`` rad (motor rev /
  ``gear_ratio``); with ``linear`` m/s and m (motor rev * ``lead`` [m/rev]). ``axis_state`` is
  the heartbeat's state number, ``axis_error`` its error bits (as a float; exact below 2**24).
* ``link()`` resolves ``bus`` to a ``hilsplc_can.CanBus`` of the station (``Component.resource``:
  else a StationError naming the key) and takes the axis's place in its per-scan transmit queue.
* ``configure()`` adds a bus listener that decodes this node's frames
  (:func:`hilsplc_odrive.protocol.decode`) into the newest heartbeat and encoder estimates, each
  published with its arrival time (``time.monotonic``) as one tuple (an atomic store: no lock);
  frames it cannot decode are counted and reported by ``read`` as ``corrupt_frame`` warnings.
  It waits at most ``timeout`` [s] for a heartbeat (none: a DeviceError naming node and bus),
  sends clear errors if ``clear_errors`` and waits for a heartbeat without error, refuses an
  axis with an error (DeviceError naming the error bits), then sends the controller mode
  (velocity control, input mode ``input_mode``). CAN simple has no reply to the controller mode:
  a mode the firmware does not accept cannot be seen here.
* ``activate()`` sends set input vel 0 and set axis state closed loop, and waits at most
  ``timeout`` for a heartbeat saying closed loop (8); an error or another state then is a
  DeviceError naming both.
* ``read(t)`` never blocks: FAULT when the last heartbeat is older than ``heartbeat_timeout``,
  carries an axis error (decoded to names), or a state other than closed loop while active;
  else it writes the ports from the newest heartbeat and encoder estimate and returns STALE when
  that estimate is older than ``encoder_timeout`` (or none came yet: ``vel``/``pos`` are then not
  written), OK otherwise.
* ``write(t)`` converts ``cmd`` to motor rev/s, limits its rate to ``ramp`` [rev/s^2 of the motor]
  when given (host-side, one step per scan period), packs set input vel into its preallocated
  frame and queues it on the bus (``Sender.queue``: sent by the bus's end of scan; never raises;
  a failed send is the bus's warning, counts toward its fault, and is a ``send_failed`` warning of
  the axis at its next ``write``). A non-finite ``cmd`` sends 0 at once and is a FAULT.
* ``safe()`` sends set input vel 0, then set axis state idle (``safe_state: idle``) or estop
  (``estop``), and waits at most ``SAFE_WAIT`` for a heartbeat saying idle. ``safe_open()`` only
  attaches the listener (no heartbeat wait, no error check), so ``hilsplc safe`` gets the stop to
  an axis in fault too. No idle heartbeat (or no open bus) is a :class:`hilsplc.NotConfirmedError`:
  the run says NOT confirmed.
  ``deactivate()`` sends idle; ``close()`` removes the listener.
* Watchdog: this plugin cannot arm the axis watchdog over CAN. CAN simple (firmware 0.5.x) has no
  command for ``axis.config.watchdog_timeout`` / ``enable_watchdog``; firmware 0.6.x can write
  endpoints over CAN (RxSdo, 0x004), but by endpoint ids that come from that exact build's
  ``flat_endpoints.json``, which this plugin does not use. So a station's ``watchdog:`` key is refused
  when the station is built (``hilsplc check``: :data:`WATCHDOG_REFUSED`, naming the odrivetool
  settings to make instead), rather than reported as armed when nothing armed it; the configure
  log says, for every axis, that the watchdog must be set with odrivetool. The set input vel
  sent every scan feeds an armed watchdog. See the README.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Any

import can

from hilsplc import Context, DeviceError, NotConfirmedError, Param, Ports, StationError, Status
from hilsplc.ports import Claim
from hilsplc_can import BUS_PARAM, CanDevice

from . import protocol as p

SAFE_WAIT = 0.5
"""safe() waits at most this long [s] for the heartbeat that confirms idle."""
WATCHDOG_REFUSED = (
    "odrive.axis cannot arm the axis watchdog over CAN (CAN simple of firmware 0.5.x has no command for it; "
    "firmware 0.6.x endpoint writes need that build's flat_endpoints.json, which this plugin does not use), so "
    "hilsplc would report a watchdog nothing armed: remove watchdog: from the station and set it on the ODrive "
    "with odrivetool: odrv0.axis{axis}.config.watchdog_timeout = {value:g}; odrv0.axis{axis}.config.enable_watchdog "
    "= True; odrv0.save_configuration() (the set input vel hilsplc sends every scan feeds it)")
"""The StationError of a station that gives ``watchdog``: the key, formatted with its value."""


class ODriveAxis(CanDevice):
    """One ODrive axis over CAN simple; see the module docstring."""

    TYPE = "odrive.axis"
    SAFE_TIMEOUT = 2.0
    PARAMS = (
        BUS_PARAM,
        Param("node_id", "int", minimum=0, maximum=p.MAX_NODE, doc="the axis's CAN node id (axis.config.can.node_id)"),
        Param("quantity", "choice", default="angular", choices=("angular", "linear"),
              doc="angular: cmd/vel in rad/s, pos in rad of the wheel; linear: m/s and m"),
        Param("gear_ratio", "float", default=1.0, minimum=0.0, exclusive_minimum=True,
              doc="motor revolutions per wheel revolution (quantity: angular)"),
        Param("lead", "float", default=None, unit="m", nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="metres per motor revolution (quantity: linear; required there)"),
        Param("input_mode", "choice", default="passthrough", choices=("passthrough", "vel_ramp"),
              doc="the controller's input mode (velocity control)"),
        Param("ramp", "float", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="host-side limit of the command's rate [rev/s^2 of the motor]; null: none"),
        Param("clear_errors", "bool", default=False, doc="send clear errors at configure"),
        Param("heartbeat_timeout", "float", default=0.3, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="no heartbeat this long: FAULT"),
        Param("encoder_timeout", "float", default=0.05, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="no encoder estimate this long: STALE"),
        Param("watchdog", "float", default=None, unit="s", nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="refused: the axis watchdog cannot be armed over CAN; set axis.config.watchdog_timeout and "
                  "enable_watchdog with odrivetool (the error says how)"),
        Param("safe_state", "choice", default="idle", choices=("idle", "estop"),
              doc="what safe() sends after a zero velocity"),
        Param("timeout", "float", default=1.0, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="configure/activate waits: the first heartbeat, closed loop"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        q = self.params
        if q["quantity"] == "linear" and q["lead"] is None:
            raise StationError("quantity: linear needs lead [m/rev]", key=f"devices.{name}.lead")
        if q["watchdog"] is not None:
            raise StationError(WATCHDOG_REFUSED.format(axis=0, value=q["watchdog"]), key=f"devices.{name}.watchdog")
        self.node_id: int = q["node_id"]
        # motor rev -> port unit
        self._scale = float(q["lead"]) if q["quantity"] == "linear" else 2.0 * math.pi / float(q["gear_ratio"])
        self._hb_timeout = float(q["heartbeat_timeout"])
        self._enc_timeout = float(q["encoder_timeout"])
        self._ramp_step = None if q["ramp"] is None else float(q["ramp"]) * ctx.period
        self._timeout = float(q["timeout"])
        self._hb: tuple[p.Heartbeat, float] | None = None
        self._enc: tuple[p.EncoderEstimates, float] | None = None
        self._hb_event = threading.Event()
        self._bad_frames = 0
        self._bad_reported = 0
        self._last_bad = ""
        self._listening = False
        self._sent_vel = 0.0
        self._ids = {c: p.frame_id(self.node_id, c) for c in
                     (p.ESTOP, p.SET_AXIS_STATE, p.SET_CONTROLLER_MODE, p.SET_INPUT_VEL, p.CLEAR_ERRORS)}
        # the per-scan frame, reused: queued once per scan, python-can serialises (or copies) it when sent
        self._vel_msg = can.Message(arbitration_id=self._ids[p.SET_INPUT_VEL], data=bytearray(8), is_extended_id=False)
        self._s_cmd = self._s_vel = self._s_pos = self._s_state = self._s_err = -1

    def claims(self) -> list[Claim]:
        """The node id and its CAN simple ids (node_id << 5 | command, commands 1 to 0x1F; 0 is reserved for
        CANopen NMT by the ODrive)."""
        n, bus = self.node_id, self.params["bus"]
        return [Claim(("odrive-node", bus, n), f"ODrive node id {n} on bus {bus}"),
                *(self.id_claim(p.frame_id(n, cmd), f"ODrive node {n}, command 0x{cmd:02X}") for cmd in range(1, 0x20))]

    def ports(self) -> Ports:
        lin = self.params["quantity"] == "linear"
        return Ports({"cmd": "m/s" if lin else "rad/s"},
                     {"vel": "m/s" if lin else "rad/s", "pos": "m" if lin else "rad", "axis_state": "1",
                      "axis_error": "1"})

    def on_bind(self) -> None:
        s = self.slot
        self._s_cmd, self._s_vel, self._s_pos = s["cmd"], s["vel"], s["pos"]
        self._s_state, self._s_err = s["axis_state"], s["axis_error"]

    # ---------------------------------------------------------------- frames (notifier thread)
    def _on_frame(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame or msg.arbitration_id >> 5 != self.node_id:
            return
        try:
            value = p.decode(msg.arbitration_id & 0x1F, msg.data)
        except p.FrameError as exc:
            self._last_bad = str(exc)
            self._bad_frames += 1
            return
        if isinstance(value, p.Heartbeat):
            self._hb = (value, time.monotonic())
            self._hb_event.set()
        elif value is not None:
            self._enc = (value, time.monotonic())

    def _where(self) -> str:
        bp = self.can.params if self.can is not None else {}
        return f"node {self.node_id} on bus {self.params['bus']!r} ({bp.get('interface')} {bp.get('channel')})"

    def _send(self, cmd: int, data: bytes) -> bool:
        if self.can is None:
            return False
        return bool(self.can.send(can.Message(arbitration_id=self._ids[cmd], data=data, is_extended_id=False)))

    def _listen(self) -> None:
        if self.can is None:
            self.link()
        assert self.can is not None  # link() raised otherwise
        if not self._listening:
            self.can.add_listener(self._on_frame)
            self._listening = True

    def _wait_heartbeat(self, ok: Any, timeout: float) -> p.Heartbeat | None:
        """The first heartbeat arriving from now on for which ``ok(hb)`` holds, or None at the deadline."""
        deadline = time.monotonic() + timeout
        start = time.monotonic()
        while True:
            self._hb_event.clear()
            got = self._hb
            if got is not None and got[1] >= start and ok(got[0]):
                return got[0]
            rest = deadline - time.monotonic()
            if rest <= 0:
                return None
            self._hb_event.wait(min(rest, 0.05))

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self) -> None:
        self._listen()
        hb = self._wait_heartbeat(lambda h: True, self._timeout)
        if hb is None:
            raise DeviceError(self.name, f"no heartbeat from {self._where()} within {self._timeout:g} s "
                                         f"(powered? node_id? bit rate? CAN heartbeat rate set?)")
        if self.params["clear_errors"] and hb.axis_error:
            self._send(p.CLEAR_ERRORS, p.clear_errors())
            hb = self._wait_heartbeat(lambda h: not h.axis_error, self._timeout) or hb
        if hb.axis_error:
            raise DeviceError(self.name, f"{self._where()} reports axis error 0x{hb.axis_error:X} "
                                         f"({p.axis_error_text(hb.axis_error)}); fix it or set clear_errors: true")
        self.log.warning("%s: hilsplc cannot arm or check the axis watchdog over CAN simple: unless "
                         "axis.config.watchdog_timeout and enable_watchdog were set with odrivetool, the axis keeps "
                         "its last velocity if this process is killed", self._where())
        mode = p.INPUT_VEL_RAMP if self.params["input_mode"] == "vel_ramp" else p.INPUT_PASSTHROUGH
        self._send(p.SET_CONTROLLER_MODE, p.controller_mode(p.CONTROL_VELOCITY, mode))

    def on_safe_open(self) -> None:
        self._listen()

    def on_activate(self) -> None:
        self._sent_vel = 0.0
        self._send(p.SET_INPUT_VEL, p.set_input_vel(0.0))
        self._send(p.SET_AXIS_STATE, p.set_axis_state(p.STATE_CLOSED_LOOP))
        hb = self._wait_heartbeat(lambda h: h.axis_state == p.STATE_CLOSED_LOOP or h.axis_error, self._timeout)
        if hb is None or hb.axis_state != p.STATE_CLOSED_LOOP or hb.axis_error:
            last = self._hb[0] if self._hb is not None else None
            seen = "no heartbeat" if last is None else (
                f"state {p.state_text(last.axis_state)}, axis error 0x{last.axis_error:X} "
                f"({p.axis_error_text(last.axis_error)})")
            raise DeviceError(self.name, f"{self._where()} refused closed loop within {self._timeout:g} s: {seen}")

    def on_safe(self) -> None:
        """Zero velocity, then idle (or estop); confirmed by a heartbeat saying idle, else NotConfirmedError."""
        if self.can is None or self.can.bus is None:
            raise NotConfirmedError(self.name, f"cannot stop {self._where()}: the bus is not open")
        self._sent_vel = 0.0
        self._send(p.SET_INPUT_VEL, p.set_input_vel(0.0))
        if self.params["safe_state"] == "estop":
            self._send(p.ESTOP, p.estop())
        else:
            self._send(p.SET_AXIS_STATE, p.set_axis_state(p.STATE_IDLE))
        if self._wait_heartbeat(lambda h: h.axis_state == p.STATE_IDLE, SAFE_WAIT) is None:
            raise NotConfirmedError(self.name, f"{self._where()}: no heartbeat saying idle within {SAFE_WAIT:g} s "
                                               f"after the stop (the axis is not known to be stopped)")

    def on_deactivate(self) -> None:
        self._send(p.SET_AXIS_STATE, p.set_axis_state(p.STATE_IDLE))

    def on_close(self) -> None:
        if self._listening and self.can is not None:
            self.can.remove_listener(self._on_frame)
        self._listening = False

    def info(self) -> Mapping[str, Any]:
        q = self.params
        return {"node_id": self.node_id, "bus": q["bus"], "input_mode": q["input_mode"],
                "hardware_watchdog": "not armed by hilsplc (CAN simple cannot): axis.config.watchdog_timeout as "
                                     "set with odrivetool, if it was, fed by set input vel every scan",
                "corrupt_frames": self._bad_frames}

    # ---------------------------------------------------------------- per scan
    def read(self, t: float) -> Status:
        if self._bad_frames != self._bad_reported:
            self._bad_reported = self._bad_frames
            self.warn("corrupt_frame", self._last_bad)
        now = time.monotonic()
        got = self._hb
        if got is None or now - got[1] > self._hb_timeout:
            age = "never" if got is None else f"for {now - got[1]:.3f} s"
            self.fault_reason = f"no heartbeat from {self._where()} {age} (heartbeat_timeout {self._hb_timeout:g} s)"
            return Status.FAULT
        hb = got[0]
        img = self.image
        img[self._s_state] = float(hb.axis_state)   # the image holds floats only (the recorder relies on it)
        img[self._s_err] = float(hb.axis_error)
        if hb.axis_error:
            self.fault_reason = f"axis error 0x{hb.axis_error:X} ({p.axis_error_text(hb.axis_error)}), " \
                                f"state {p.state_text(hb.axis_state)}"
            return Status.FAULT
        if self.state == "active" and hb.axis_state != p.STATE_CLOSED_LOOP:
            self.fault_reason = f"the axis left closed loop: state {p.state_text(hb.axis_state)}"
            return Status.FAULT
        enc = self._enc
        if enc is None:
            self.stale_reason = "no encoder estimate yet"
            return Status.STALE
        est = enc[0]
        img[self._s_vel] = est.vel * self._scale  # the newest estimate, also when STALE
        img[self._s_pos] = est.pos * self._scale
        if now - enc[1] > self._enc_timeout:
            self.stale_reason = f"no encoder estimate for {(now - enc[1]) * 1e3:.0f} ms"
            return Status.STALE
        return Status.OK

    def write(self, t: float) -> Status:
        tx = self.tx  # set by link(), which configure() needs
        if tx.failed != tx.reported:
            tx.report(self)
        cmd = self.image[self._s_cmd]
        if not math.isfinite(cmd):
            self._sent_vel = 0.0
            self._send(p.SET_INPUT_VEL, p.set_input_vel(0.0))
            self.fault_reason = f"non-finite command {cmd!r}: sent 0"
            return Status.FAULT
        vel = cmd / self._scale
        step = self._ramp_step
        if step is not None:
            vel = self._sent_vel + max(-step, min(step, vel - self._sent_vel))
        self._sent_vel = vel
        msg = self._vel_msg
        p.pack_input_vel(msg.data, vel)
        tx.queue(msg)  # sent by the bus's end of scan
        return Status.OK
