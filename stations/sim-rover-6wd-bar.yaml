# A six-wheel rocker-bogie rover crossing a 30 mm rigid bar, wheel 1 (front left) on the simulated
# testbed with a physical bar, the five other wheels virtual, each meeting the bar at its own
# position (docs/rover.md).
#
# Wheels: 1-3 the left side front, middle, rear (offsets 0.3, 0, -0.3 m from the CG), 4-6 the
# right side; the bogie pivots at -0.15 m. The bar's front edge is at x = 1.0 m: wheel 1 starts
# at x_1 = 0.3 m, so on the rig the bar is 0.7 m ahead of the carriage (obstacle_x); the middle
# and rear wheels meet it 0.3 m and 0.6 m of travel later.
#
#   hilsplc run stations/sim-rover-6wd-bar.yaml --out runs/rover-bar

station:
  name: sim-rover-6wd-bar
  description: Six-wheel rocker-bogie rover over a 30 mm bar, wheel 1 on the simulated testbed, 30 deg/s
  seed: 1

scan:
  period: 0.1 s
  duration: 45 s

devices:
  testbed:
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    tau_servo: 0.05 s
    force_lag: 0.05 s
    obstacle_x: 0.7 m    # the bar at x = 1.0 m less wheel 1's start at 0.3 m
    obstacle_height: 30 mm
    obstacle_width: 30 mm
    obstacle_mu: 0.8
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

blocks:
  command:
    type: hils.wheel_command
    omega: 30 deg/s
  wheels:
    type: rover.virtual_wheels
    wheels: [2, 3, 4, 5, 6]
    model_wheel: 1
    bar_x0: 1.0 m
    bar_height: 30 mm
    bar_width: 30 mm
    bar_mu: 0.8
  body:
    type: rover.body
    M: 36.7098 kg        # 6 x 60 N / g
    I_pitch: 2.0         # kg m^2
    h_cg: 0.15 m
    wheel_x: [0.3, 0.0, -0.3, 0.3, 0.0, -0.3]
    suspension: rocker_bogie
    bogie_x: [-0.15, -0.15]
    form: implicit       # backward Euler of M dv/dt = F_t: the transient of the rover's own mass
    c_v: 6060 N s/m      # 6 x dDP/ds / (r omega) at the steady slip 0.009 (python examples/rover.py)
    hardware_wheel: 1
    hardware_load: fixed
    W_fixed: 60 N

record:
  dir: runs
