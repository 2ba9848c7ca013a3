# Soil calibration runs on the simulated testbed: the wheel turns at a constant speed while the
# carriage (ball screw attached) moves at a constant velocity, so the slip is fixed,
#   s = 1 - v / (r omega)      (r omega = 0.1 m x 10 deg/s = 17.45 mm/s),
# and the measured force and sinkage settle to the soil's at that slip and load. A set of runs over
# slips and loads is what `hilsplc calibrate` fits the soil to (docs/calibration.md):
#
#   hilsplc run stations/sim-calibration.yaml --set blocks.carriage_command.v=12.2mm/s --out runs/cal-s30
#   hilsplc calibrate runs/cal-* -o soils/my-sand.yaml
#
# On a rig, the same station with the rig's devices makes the same runs.

station:
  name: sim-calibration
  description: Fixed-slip runs of the simulated testbed for soil calibration (v sets the slip)
  seed: 1

scan:
  period: 0.1 s
  duration: 30 s

devices:
  testbed:
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    tau_servo: 0.05 s
    force_lag: 0.05 s
  force:
    type: sim.force_sensor
    noise: 0.05 N
  wheel:
    type: sim.wheel_motor
  carriage:              # follows the carriage command: the slip is fixed
    type: sim.carriage
    mode: servo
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
    omega: 10 deg/s
  carriage_command:
    type: hils.carriage_profile
    v: 15.705 mm/s       # s = 0.10
