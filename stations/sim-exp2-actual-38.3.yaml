# Experiment 2 of the paper, self-propelled ("actual") drive with a constant-force spring
# of 38.3 N on the free carriage (m_c dv/dt = DP - F_D - F_load), on the simulated testbed; the
# spring is a cable (F_load_slack: true, the default): slack behind its attach point x = 0.
# Compare with sim-exp2-hils-38.3.yaml (see there).

station:
  name: sim-exp2-actual-38.3
  description: Paper Exp. 2, self-propelled drive, 10 deg/s, spring 38.3 N, simulated Toyoura sand
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s

devices:
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N, F_D: 4.33 N, m_c: 10 kg, F_load: 38.3 N}
  force: {type: sim.force_sensor, noise: 0.05 N}
  wheel: {type: sim.wheel_motor}
  carriage: {type: sim.carriage, mode: free, signals: {v_c: v}}
  x_scale: {type: sim.scale, axis: horizontal}
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}

record:
  dir: runs
