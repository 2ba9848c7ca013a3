# Experiment 3 of the paper (obstacle traverse), self-propelled ("actual") drive on the
# simulated testbed: a physical 30 x 30 mm bar half buried (Condition 2), 0.15 m ahead of the wheel,
# resisting the free carriage with the same contact model as the virtual obstacle.
# Compare with sim-exp3-hils-half-buried.yaml (see there).

station:
  name: sim-exp3-actual-half-buried
  description: Paper Exp. 3, self-propelled drive, 10 deg/s, 30 mm bar half buried (Condition 2)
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
    F_D: 4.33 N
    m_c: 10 kg
    obstacle_x: 0.15 m
    obstacle_height: 30 mm
    obstacle_buried: 15 mm
    obstacle_width: 30 mm
    obstacle_mu: 0.8
  force: {type: sim.force_sensor, noise: 0.05 N}
  wheel: {type: sim.wheel_motor}
  carriage: {type: sim.carriage, mode: free, signals: {v_c: v}}
  x_scale: {type: sim.scale, axis: horizontal}
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}

record:
  dir: runs
