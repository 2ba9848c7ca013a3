# A four-wheel rover on flat Toyoura sand, one wheel (wheel 1, front left) on the simulated testbed.
#
# Rover-level HILS (docs/rover.md): the testbed measures wheel 1's drawbar pull F_hat; the three
# other wheels are virtual (rover.virtual_wheels: the testbed's own Wong-Reece model at each
# wheel's load); rover.body sums the four wheels' pulls less a virtual drawbar load and
# integrates the rover's velocity v, which the testbed's carriage follows.
# M = 4 x 60 N / g: every wheel carries the testbed's 60 N at rest; the rig's load is fixed
# (hardware_load: fixed), so W_err is the computed load on wheel 1 less the rig's.
#
#   hilsplc run stations/sim-rover-4wd-flat.yaml --out runs/rover-flat

station:
  name: sim-rover-4wd-flat
  description: Four-wheel rover on flat sand, wheel 1 on the simulated testbed, 10 deg/s, 4 x 4.33 N drawbar load
  seed: 1

scan:
  period: 0.1 s
  duration: 30 s

devices:
  testbed:               # wheel 1's rig: the same soil as the virtual wheels
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    tau_servo: 0.05 s
    force_lag: 0.05 s
  force:
    type: sim.force_sensor
  wheel:
    type: sim.wheel_motor
  carriage:
    type: sim.carriage
    mode: servo
    signals: {v_cmd: v}  # the carriage moves wheel 1 at the rover's velocity
  x_scale:
    type: sim.scale
    axis: horizontal
  z_scale:
    type: sim.scale
    axis: vertical
    signals: {x: sinkage}

blocks:
  command:               # one command for every wheel (omega_cmd)
    type: hils.wheel_command
    omega: 10 deg/s
  load:                  # a virtual drawbar load on the rover: 4.33 N per wheel, as Exp. 1's guide
    type: hils.constant_load
    F_vir: 17.32 N
  wheels:                # wheels 2-4 on simulated Toyoura sand
    type: rover.virtual_wheels
    wheels: [2, 3, 4]
    r: 0.10 m
    b: 0.10 m
    model_wheel: 1       # and the model's prediction for the hardware wheel (DP_model)
  body:
    type: rover.body
    M: 24.4732 kg        # 4 x 60 N / g
    I_pitch: 1.0          # kg m^2
    h_cg: 0.1 m
    wheel_x: [0.2, 0.2, -0.2, -0.2]   # front left, front right, rear left, rear right
    loads: [F_vir]
    form: implicit       # backward Euler of M dv/dt = F_t: the transient of the rover's own mass
    c_v: 8315 N s/m      # 4 x dDP/ds / (r omega) at the steady slip 0.109 (python examples/rover.py)
    hardware_wheel: 1
    hardware_load: fixed
    W_fixed: 60 N

record:
  dir: runs
