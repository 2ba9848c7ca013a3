# The rover of sim-rover-4wd-flat.yaml with every wheel virtual (no testbed): the reference the
# one-wheel-on-the-rig run is compared with (docs/rover.md, tests/test_rover.py). h_cg is 0 here
# and is set to 0 in the HILS run for the comparison, so that every wheel carries the testbed's 60 N.
#
#   hilsplc run stations/sim-rover-4wd-flat-virtual.yaml --out runs/rover-flat-virtual

station:
  name: sim-rover-4wd-flat-virtual
  description: Four-wheel rover on flat sand, every wheel virtual, 10 deg/s, 4 x 4.33 N drawbar load
  seed: 1

scan:
  period: 0.1 s
  duration: 30 s

blocks:
  command:
    type: hils.wheel_command
    omega: 10 deg/s
  load:
    type: hils.constant_load
    F_vir: 17.32 N
  wheels:
    type: rover.virtual_wheels
    wheels: [1, 2, 3, 4]
  body:
    type: rover.body
    M: 24.4732 kg
    I_pitch: 1.0         # kg m^2
    h_cg: 0 m
    wheel_x: [0.2, 0.2, -0.2, -0.2]
    loads: [F_vir]
    form: implicit       # backward Euler of M dv/dt = F_t: the transient of the rover's own mass
    c_v: 8315 N s/m      # 4 x dDP/ds / (r omega) at the steady slip 0.109 (python examples/rover.py)

record:
  dir: runs
