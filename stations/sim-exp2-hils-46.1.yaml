# Experiment 2 of the paper (wheel drive with traction load), HILS mode, F_vir = 46.1 N, on
# the simulated testbed: Experiment 1 plus a virtual constant-force spring (Eq. 6).
# The paper's loads: 3.9, 9.8, 19.6, 28.4, 38.3, 46.1 N (one station file each).
# Compare with sim-exp2-actual-46.1.yaml (a physical spring on the free carriage):
#
#   hilsplc run stations/sim-exp2-hils-46.1.yaml   --out runs/exp2-hils-46.1
#   hilsplc run stations/sim-exp2-actual-46.1.yaml --out runs/exp2-actual-46.1
#   hilsplc compare runs/exp2-hils-46.1 runs/exp2-actual-46.1
#
# With W = 60 N the simulated wheel's drawbar pull is 24.9 N at full slip, so it cannot
# pull the three largest loads. Self-propelled, static friction then holds the carriage at
# the start (24.9 - 28.4 N is within F_D = 4.33 N) or the cable spring pulls it back to its
# attach point, where it goes slack and the carriage stalls (38.3, 46.1 N; with
# F_load_slack: false the spring kept pulling it behind the start). The paper's Eq. 1
# subtracts a constant F_D whatever the direction of motion, so the HILS computes a backward
# velocity in all three cases; with the slack virtual spring (slack: true, the default)
# the computed velocity then chatters around the attach point and the divergence guard
# stops the run (exit 3, safe outputs) after 2-5 s: a limit of the model, not of the rig.
# With slack: false the HILS drives backwards for the whole run.

station:
  name: sim-exp2-hils-46.1
  description: Paper Exp. 2, HILS, 10 deg/s, virtual spring 46.1 N, simulated Toyoura sand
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
  load: {type: hils.spring_load, F: 46.1 N, travel: 1 m}     # the constant-force spring, virtual
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
