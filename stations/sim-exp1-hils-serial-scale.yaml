# Experiment 1 (HILS) on the simulated testbed, with one real device: the carriage's
# horizontal position comes from a linear scale on a serial port (plugin
# hilsplc-serial-scale) instead of the simulated scale. A template for wiring hardware:
# the station has a hardware device, so it runs on the real-time clock by default.
#
# Without the scale, try it against the emulator on a pseudo-terminal:
#
#   python -m hilsplc_serial_scale.emulator --position 0 --velocity 15.6   # prints /dev/pts/N
#   hilsplc run stations/sim-exp1-hils-serial-scale.yaml --duration 10 --set devices.x_scale.port=/dev/pts/N
#
# (the emulator's position does not follow the simulated carriage: this checks the wiring
# and the device, not the physics).

station:
  name: sim-exp1-hils-serial-scale
  description: Paper Exp. 1, HILS, simulated testbed with a serial linear scale for x
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s
  overrun: {max_consecutive: 5, max_scan_periods: 10}

devices:
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N}
  force: {type: sim.force_sensor, noise: 0.05 N}
  wheel: {type: sim.wheel_motor}
  carriage: {type: sim.carriage, mode: servo, signals: {v_cmd: v}}
  x_scale:
    type: serial.scale
    port: /dev/ttyUSB1     # the scale's serial port (or a pyserial URL)
    baudrate: 9600
    request: "?\r"         # one reading per request; null for a free-running scale
    unit: mm               # the number on the wire
    stale_timeout: 0.5 s   # fault when the scale is silent this long
    stale_limit: 5         # scans without a fresh reading before the run faults
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  load: {type: hils.constant_load, F_vir: 0 N}
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
