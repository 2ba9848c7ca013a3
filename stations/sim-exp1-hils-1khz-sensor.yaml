# Experiment 1 of the paper (normal travelling), HILS, with the force sensor in a 1 kHz task.
#
# The rig's force-torque sensor streams far faster than the paper's 10 Hz HILS loop (a
# Leptrino at 1.2 kHz). Here the simulated sensor is read every 1 ms in the task "fast", and
# hils.mean averages its last 100 samples (one HILS period) into F_hat, which the 10 Hz task
# "hils" reads at the start of each of its scans: an anti-aliasing filter, instead of one raw
# sample of the noisy force per scan (sim-exp1-hils.yaml). Everything else is sim-exp1-hils.
#
#   hilsplc run stations/sim-exp1-hils-1khz-sensor.yaml --out runs/exp1-1khz
#   hilsplc compare runs/exp1-1khz runs/exp1-hils        # scan.csv is the 10 Hz task's table
#
# The record has one table per task: scan.csv (hils, 10 Hz) and scan.fast.csv (1 kHz).
# docs/tasks.md shows what the averaging does to the velocity noise (tools/tasks_noise.py).

station:
  name: sim-exp1-hils-1khz-sensor
  description: Paper Exp. 1, HILS, 10 deg/s, the force sensor read at 1 kHz and averaged into the 10 Hz loop
  seed: 1

scan:
  period: 1 ms           # the base tick: every task's period is a whole multiple of it
  duration: 60 s

tasks:
  fast: {period: 1 ms}   # the force sensor and its filter
  hils: {period: 0.1 s}  # the paper's loop (the default task: the slowest)

devices:
  testbed:
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    F_D: 4.33 N
    tau_servo: 0.05 s
    force_lag: 0.05 s
  force:
    type: sim.force_sensor
    task: fast
    noise: 0.05 N
    signals: {F_hat: F_raw}  # the raw 1 kHz samples
  wheel:
    type: sim.wheel_motor
  carriage:
    type: sim.carriage
    mode: servo
    signals: {v_cmd: v}
  x_scale:
    type: sim.scale
    axis: horizontal
  z_scale:
    type: sim.scale
    axis: vertical
    signals: {x: sinkage}

blocks:
  anti_alias:            # the mean of the last 100 raw samples: F_hat for the 10 Hz loop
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
    F_vir: 0 N
  dynamics:
    type: hils.dynamics
    m: 10 kg
    F_D: 4.33 N
    d: 0.994
    form: effective_mass

record:
  dir: runs
