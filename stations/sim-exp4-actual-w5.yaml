# Experiment 4 of the paper (parameter dependency), self-propelled ("actual") drive at
# omega = 5 deg/s, on the simulated testbed: the ball screw is detached and the carriage moves by its own
# dynamics, m_c dv/dt = DP - F_D - F_load, under the wheel's drawbar pull.
# No dynamics block: the velocity v is the carriage's measured velocity.
# Compare with sim-exp4-hils-w5.yaml (see there).

station:
  name: sim-exp4-actual-w5
  description: Paper Exp. 4, self-propelled drive, 5 deg/s, simulated Toyoura sand
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s

devices:
  testbed:
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    F_D: 4.33 N          # guide friction, Coulomb, on the free carriage
    F_load: 0 N          # no constant-force spring in Experiment 4
    m_c: 10 kg           # moving frame (Table 1's m)
    force_lag: 0.05 s
  force:
    type: sim.force_sensor
    noise: 0.05 N
  wheel:
    type: sim.wheel_motor
  carriage:
    type: sim.carriage
    mode: free           # self-propelled: no command port
    signals: {v_c: v}    # its measured velocity is this run's v
  x_scale:
    type: sim.scale
    axis: horizontal
  z_scale:
    type: sim.scale
    axis: vertical
    signals: {x: sinkage}

blocks:
  command:
    type: hils.wheel_command
    omega: 5 deg/s

record:
  dir: runs
