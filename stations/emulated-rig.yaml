# Experiment 1 of the paper (normal travelling), HILS, on the EMULATED rig: the simulated
# testbed's physics (wheel, Toyoura sand, ball-screw carriage) runs in its own process and is
# served through the real protocols, so this station uses the real plugins exactly as
# rig-single-wheel.yaml does: a Leptrino sensor, two CiA 402 drives on one CAN bus behind a
# slcan adapter, two serial scales. The blocks and parameters are sim-exp1-hils.yaml's.
#
# Start the emulated rig first (it prints its ports and links them under /tmp/hilsplc-rig):
#
#   python -m hilsplc_rig_emulator --print-every 1          # plugins/hilsplc-rig-emulator
#   hilsplc run stations/emulated-rig.yaml --duration 10
#   hilsplc run stations/emulated-rig.yaml --duration 10 --set scan.period=0.01s \
#       --set scan.overrun.max_scan_periods=30 --set scan.overrun.grace_scans=50      # at 100 Hz
#
# (the overrun limits count periods: at 100 Hz they keep the time they mean at 10 Hz, 0.5 s of
# start-up grace, and allow a stall up to the drives' own 0.3 s consumer heartbeat; a shared
# machine stalls a process for 0.1 s now and then, 10 periods at 100 Hz)
#
# and compare with the pure simulation for the same duration and period:
#
#   hilsplc run stations/sim-exp1-hils.yaml --duration 10 --out runs/sim
#   hilsplc compare runs/<this run> runs/sim
#
# The emulator's physics options (--W, --tau-servo, --force-lag, ...) default to sim.testbed's,
# and its drive scaling (--carriage-lead, --wheel-gear-ratio, counts per rev) to the numbers below.

station:
  name: emulated-rig
  description: Paper Exp. 1, HILS, through the real plugins against the emulated rig (python -m hilsplc_rig_emulator)
  seed: 1

scan:
  period: 0.1 s                  # the paper's sampling interval; --set scan.period=0.01s for 100 Hz
  duration: 60 s
  clock: realtime                # real devices: real time (the only clock a station with hardware takes)
  overrun: {max_consecutive: 5, max_scan_periods: 10, grace_scans: 5}   # 0.5 s of grace at 10 Hz

devices:
  can0:                          # the CAN bus of both drives, declared before them
    type: can.bus
    interface: slcan             # the emulator's fake LAWICEL adapter on a pty
    channel: /tmp/hilsplc-rig/can
    bitrate: 500000
    options: {sleep_after_open: 0}   # the fake adapter needs no settling time after open
  force:                         # the traction force F_hat: Fx follows the soil's drawbar pull, Fz = W
    type: leptrino.ft_sensor
    port: /tmp/hilsplc-rig/leptrino
    axis: Fx                     # the emulator puts the drawbar pull on Fx, positive forwards
    sign: 1
    tare: none                   # the wheel rests at start (no drawbar pull): nothing to tare away
    extra_ports: [Fz]            # the vertical load, recorded
  wheel:                         # the in-wheel motor (its velocity lag is sim.testbed's tau_motor)
    type: cia402.drive
    bus: can0
    node_id: 2
    quantity: angular
    gear_ratio: 100              # = the emulator's --wheel-gear-ratio
    counts_per_rev: 4096         # = --wheel-counts-per-rev
    heartbeat: 50 ms
    consumer_heartbeat: 300 ms   # the drive quick-stops when hilsplc is silent this long
    watchdog: 200 ms
    signals: {cmd: omega_cmd, vel: omega, pos: wheel_angle, statusword: wheel_statusword}
  carriage:                      # the ball-screw carriage, following the computed v (its lag: tau_servo)
    type: cia402.drive
    bus: can0
    node_id: 3
    quantity: linear
    lead: 5 mm                   # = --carriage-lead
    counts_per_rev: 10000        # = --carriage-counts-per-rev
    heartbeat: 50 ms
    consumer_heartbeat: 300 ms
    watchdog: 200 ms
    signals: {cmd: v, vel: v_c, pos: x_c, statusword: carriage_statusword}
  x_scale:                       # horizontal scale: the carriage position
    type: serial.scale
    port: /tmp/hilsplc-rig/x_scale
    signals: {x: x}
  z_scale:                       # vertical scale: the sinkage
    type: serial.scale
    port: /tmp/hilsplc-rig/z_scale
    signals: {x: sinkage}

blocks:                          # sim-exp1-hils.yaml's, in its order
  command:
    type: hils.wheel_command
    omega: 10 deg/s
  load:
    type: hils.constant_load
    F_vir: 0 N                   # Experiment 1: no virtual traction load
  dynamics:
    type: hils.dynamics
    m: 10 kg
    F_D: 4.33 N
    d: 0.994
    form: effective_mass         # Eq. 3 as printed diverges against this soil at 0.1 s (docs/physics.md)

record:
  dir: runs

log:
  level: warning
  loggers: {canopen: error}
