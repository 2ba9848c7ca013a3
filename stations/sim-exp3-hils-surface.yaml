# Experiment 3 of the paper (obstacle traverse), HILS mode, on the simulated testbed:
# a virtual rigid bar of 30 x 30 mm on the sand surface (Condition 1), 0.15 m ahead of the wheel.
# The obstacle block turns the wheel-bar contact geometry into a resistance F_obs over
# the carriage position x (see docs/blocks-loads.md); the dynamics subtracts it like a
# virtual load. Compare with sim-exp3-actual-surface.yaml (a physical bar on the free carriage):
#
#   hilsplc run stations/sim-exp3-hils-surface.yaml   --out runs/exp3-hils-surface
#   hilsplc run stations/sim-exp3-actual-surface.yaml --out runs/exp3-actual-surface
#   hilsplc compare runs/exp3-hils-surface runs/exp3-actual-surface --window 0:60
#
# mu is the edge friction, a calibration parameter: with mu = 0 the wheel cannot climb a
# 30 mm bar (the peak resistance is about W), with mu = 0.8 it passes with a dip in
# velocity on contact and a surge when it slides off.

station:
  name: sim-exp3-hils-surface
  description: Paper Exp. 3, HILS, 10 deg/s, virtual 30 mm bar on the sand surface (Condition 1)
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s

devices:
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N}
  force: {type: sim.force_sensor, noise: 0.05 N}
  wheel: {type: sim.wheel_motor}
  carriage: {type: sim.carriage, mode: servo, signals: {v_cmd: v}}
  x_scale: {type: sim.scale, axis: horizontal}
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  bar: {type: hils.obstacle, x0: 0.15 m, height: 30 mm, buried: 0 mm, width: 30 mm, r: 0.10 m, W: 60 N, mu: 0.8, descent: true}
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass, loads: [F_obs]}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
