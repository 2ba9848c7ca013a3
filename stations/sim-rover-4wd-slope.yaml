# A four-wheel rover climbing a ramp whose slope rises from 0 to 20 deg, wheel 1 (front left) on
# the simulated testbed with a vertical load actuator, the other three virtual (docs/rover.md).
#
# The slope is the terrain's (rover.body terrain_x/terrain_slope): 0 deg up to x = 0.5 m, rising
# linearly to 20 deg at x = 2.5 m, 20 deg beyond. Each wheel sees the slope at its own position;
# the grade M g sin(theta) and the load transfer to the rear wheels grow as the rover climbs.
#
#   hilsplc run stations/sim-rover-4wd-slope.yaml --out runs/rover-slope

station:
  name: sim-rover-4wd-slope
  description: Four-wheel rover on a 0-20 deg ramp of Toyoura sand, wheel 1 on the simulated testbed, 60 deg/s
  seed: 1

scan:
  period: 0.1 s
  duration: 40 s

devices:
  testbed:
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N              # the rig's nominal load: the load actuator's safe state
    tau_servo: 0.05 s
    force_lag: 0.05 s
  force:
    type: sim.force_sensor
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
  load:                  # the rig's vertical load actuator: wheel 1 carries the body's W_1 (W_cmd)
    type: sim.load_actuator

blocks:
  command:
    type: hils.wheel_command
    omega: 60 deg/s
  wheels:
    type: rover.virtual_wheels
    wheels: [2, 3, 4]
    model_wheel: 1
  body:
    type: rover.body
    M: 24.4732 kg        # 4 x 60 N / g
    I_pitch: 1.0         # kg m^2
    h_cg: 0.1 m
    wheel_x: [0.2, 0.2, -0.2, -0.2]   # front left, front right, rear left, rear right
    terrain_x: [0.5, 2.5]
    terrain_slope: [0, 20]            # deg: the ramp
    form: implicit       # backward Euler of M dv/dt = F_t: the transient of the rover's own mass
    c_v: 1000 N s/m      # the soil's 4 x dDP/ds / (r omega): 2020 on the flat, 956 at 20 deg (python
                         # examples/rover.py); stable for any soil stiffness below 2 (M / dt + c_v) = 2490
    hardware_wheel: 1
    hardware_load: actuated           # writes W_cmd, the load actuator's command

record:
  dir: runs
