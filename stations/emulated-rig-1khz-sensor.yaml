# Experiment 1 of the paper, HILS, on the EMULATED rig, with the Leptrino force sensor in a
# 1 kHz task: emulated-rig.yaml with tasks. The emulator streams the sensor at 1.2 kHz; the task
# "fast" reads its newest frame every 1 ms and hils.mean averages the last 100 into F_hat, which
# the 10 Hz task "hils" (the drives on CAN, the scales, the paper's blocks) reads at the start of
# each of its scans. Everything else is emulated-rig.yaml's.
#
#   python -m hilsplc_rig_emulator --print-every 1          # plugins/hilsplc-rig-emulator
#   hilsplc run stations/emulated-rig-1khz-sensor.yaml --duration 10
#
# The record: scan.csv (the 10 Hz task) and scan.fast.csv (F_raw, F_hat, Fz at 1 kHz).

station:
  name: emulated-rig-1khz-sensor
  description: Paper Exp. 1, HILS, against the emulated rig, the Leptrino read at 1 kHz and averaged into the 10 Hz loop
  seed: 1

scan:
  period: 1 ms                   # the base tick
  duration: 60 s
  clock: realtime                # real devices: real time (the only clock a station with hardware takes)
  overrun: {max_consecutive: 5, max_scan_periods: 10, grace_scans: 5}

tasks:
  fast:                          # the force sensor and its filter
    period: 1 ms
    overrun: {max_consecutive: 50, max_scan_periods: 100, grace_scans: 500}   # 50 ms in a row, 0.5 s of grace
  hils: {period: 0.1 s}          # the paper's loop: the drives, the scales, the blocks (the default task)

devices:
  can0:                          # the CAN bus of both drives, declared before them
    type: can.bus
    interface: slcan             # the emulator's fake LAWICEL adapter on a pty
    channel: /tmp/hilsplc-rig/can
    bitrate: 500000
    options: {sleep_after_open: 0}   # the fake adapter needs no settling time after open
  force:                         # the traction force: Fx follows the soil's drawbar pull, Fz = W
    type: leptrino.ft_sensor
    task: fast
    port: /tmp/hilsplc-rig/leptrino
    axis: Fx                     # the emulator puts the drawbar pull on Fx, positive forwards
    sign: 1
    tare: none                   # the wheel rests at start (no drawbar pull): nothing to tare away
    extra_ports: [Fz]            # the vertical load, recorded
    signals: {F_hat: F_raw}      # the raw samples; F_hat is their mean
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

blocks:                          # sim-exp1-hils.yaml's, in its order, after the filter
  anti_alias:                    # the mean of the last 100 samples (one HILS period)
    type: hils.mean
    task: fast
    signal: F_raw
    unit: N
    output: F_hat
    window: 0.1 s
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
