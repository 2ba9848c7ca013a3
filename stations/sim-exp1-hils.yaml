# Experiment 1 of the paper (normal travelling), HILS mode, on the simulated testbed.
#
# The ball screw is attached: the carriage follows the velocity v that the dynamics
# block computes from the measured drawbar pull F_hat (paper Eq. 1-3, Table 1).
# Compare with sim-exp1-actual.yaml (the self-propelled drive):
#
#   hilsplc run stations/sim-exp1-hils.yaml   --out runs/exp1-hils
#   hilsplc run stations/sim-exp1-actual.yaml --out runs/exp1-actual
#   hilsplc compare runs/exp1-hils runs/exp1-actual
#
# Values take units: "0.1 s", "100 ms", "10 deg/s" all work; a bare number is in the
# parameter's own unit (hilsplc plugins --params lists them).

station:
  name: sim-exp1-hils
  description: Paper Exp. 1, HILS, 10 deg/s, Table 1 parameters, simulated Toyoura sand
  seed: 1

scan:
  period: 0.1 s          # the paper's sampling interval (Table 1)
  duration: 60 s         # default run length; --duration overrides
  # clock: virtual       # default for a station whose devices are all simulated

devices:
  testbed:               # the physics: wheel, Toyoura sand (Wong-Reece), carriage
    type: sim.testbed
    r: 0.10 m            # wheel radius
    b: 0.10 m            # wheel width
    W: 60 N              # vertical load: DP = F_D near s = 0.11 -> v ~ 1.56e-2 m/s
    F_D: 4.33 N          # guide friction (acts on the carriage only when it is free)
    tau_servo: 0.05 s    # carriage servo lag (ball screw attached)
    force_lag: 0.05 s    # measured force behind the soil force
  force:                 # the force-torque sensor
    type: sim.force_sensor
    noise: 0.05 N
  wheel:                 # the in-wheel motor
    type: sim.wheel_motor
  carriage:              # the translational actuator, following the computed v
    type: sim.carriage
    mode: servo
    signals: {v_cmd: v}  # its command port takes the dynamics' v
  x_scale:               # horizontal magnetic scale
    type: sim.scale
    axis: horizontal
  z_scale:               # vertical magnetic scale: sinkage
    type: sim.scale
    axis: vertical
    signals: {x: sinkage}

blocks:                  # run in this order every scan
  command:
    type: hils.wheel_command
    omega: 10 deg/s      # from t = 0
  load:
    type: hils.constant_load
    F_vir: 0 N           # Experiment 1: no virtual traction load (Eq. 6 with F_vir = 0)
  dynamics:
    type: hils.dynamics
    m: 10 kg             # Table 1
    F_D: 4.33 N          # Table 1
    d: 0.994             # Table 1
    # Eq. 3 printed in the paper is form: paper. Against this soil at 0.1 s it diverges
    # (g = c_s dt / m = 20.8 > 2 (1 - d) = 0.012: hilsplc stability). The effective-mass
    # form v_t = v_{t-1} + (1 - d) a_t dt behaves as the paper reports. Try both:
    #   hilsplc run stations/sim-exp1-hils.yaml --set blocks.dynamics.form=paper
    form: effective_mass

record:
  dir: runs
