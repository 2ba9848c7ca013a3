# Virtual wheels that learn the soil from the real one (docs/rover.md): the four-wheel rover of
# sim-rover-4wd-flat, wheel 1 on the simulated testbed, whose soil is NOT the virtual wheels'
# starting soil: its shear modulus K and its k_phi are 30 % larger than Toyoura sand's. The virtual
# wheels start on Toyoura sand and learn K and k_phi from the testbed's wheel (its slip, load,
# measured force and sinkage), refitting every 5 s off the scan thread. A virtual drawbar load that
# ramps from 0 to 50 N over 60 s drives the wheels over a range of slips.
#
#   hilsplc run stations/sim-rover-4wd-learn.yaml --out runs/rover-learn

station:
  name: sim-rover-4wd-learn
  description: Four-wheel rover, wheel 1 on a testbed soil unknown to the virtual wheels, which learn K and k_phi
  seed: 1

scan:
  period: 0.1 s
  duration: 90 s

devices:
  testbed:               # the "real" soil: K and k_phi 1.3 times Toyoura sand's
    type: sim.testbed
    r: 0.10 m
    b: 0.10 m
    W: 60 N
    tau_servo: 0.05 s
    force_lag: 0.05 s
    K: 0.03679 m         # 1.3 x 0.0283
    k_phi: 159.51        # 1.3 x 122.7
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
    omega: 10 deg/s
  load:                  # a drawbar load on the rover, ramping over a range of slips
    type: hils.load
    profile: ramp
    F0: 0 N
    F: 50 N
    at: 5 s
    span: 60 s
  wheels:
    type: rover.virtual_wheels
    wheels: [2, 3, 4]
    model_wheel: 1
    soils: {sand: toyoura}
    learn: [K, k_phi]    # from the hardware wheel's slip, load, F_hat and sinkage
  body:
    type: rover.body
    M: 24.4732 kg
    I_pitch: 1.0
    h_cg: 0 m            # every wheel carries 60 N: the rig's fixed load is the body's
    wheel_x: [0.2, 0.2, -0.2, -0.2]
    loads: [F_vir]
    form: implicit
    c_v: 8315 N s/m      # Toyoura sand's at the slip 0.109 (python examples/rover.py)
    hardware_wheel: 1
    hardware_load: fixed
    W_fixed: 60 N

record:
  dir: runs
