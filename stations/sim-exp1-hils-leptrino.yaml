# Experiment 1 (HILS) on the simulated testbed, with one real device: the drawbar pull F_hat
# comes from a Leptrino 6-axis force-torque sensor on a USB serial port (plugin
# hilsplc-leptrino) instead of the simulated force sensor; the rest stays simulated. The
# station has a hardware device, so it runs on the real-time clock by default.
#
# Without the sensor, try it against the emulator on a pseudo-terminal:
#
#   python -m hilsplc_leptrino.emulator --fx 4.33      # prints /dev/pts/N
#   hilsplc run stations/sim-exp1-hils-leptrino.yaml --duration 10 --set devices.force.port=/dev/pts/N
#
# (the emulator's Fx does not follow the simulated soil: this checks the wiring and the
# device, not the physics).

station:
  name: sim-exp1-hils-leptrino
  description: Paper Exp. 1, HILS, simulated testbed with a Leptrino force-torque sensor for F_hat
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s
  overrun: {max_consecutive: 5, max_scan_periods: 10}

devices:
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N, F_D: 4.33 N, tau_servo: 0.05 s, force_lag: 0.05 s}
  force:                   # the force-torque sensor: F_hat is the drawbar pull
    type: leptrino.ft_sensor
    port: /dev/ttyACM0     # the sensor's USB serial port (better: /dev/serial/by-id/...)
    axis: Fx               # the sensor axis along the direction of travel
    sign: 1                # -1 if the sensor is mounted the other way round
    tare: none             # or activate (average tare_samples at start), or six numbers
    extra_ports: [Fz]      # also record the vertical load
    timeout: 1 s           # each configure-time reply, the first sample
  wheel: {type: sim.wheel_motor}
  carriage: {type: sim.carriage, mode: servo, signals: {v_cmd: v}}
  x_scale: {type: sim.scale, axis: horizontal}
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  load: {type: hils.constant_load, F_vir: 0 N}
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
