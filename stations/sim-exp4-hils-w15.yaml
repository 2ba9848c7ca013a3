# Experiment 4 of the paper (parameter dependency), HILS mode, omega = 15 deg/s, on the
# simulated testbed. The paper sweeps d from 0.990 in steps of 0.002; run each with
#   hilsplc run stations/sim-exp4-hils-w15.yaml --set blocks.dynamics.d=0.992   (0.990 ... 0.998)
#
# The ball screw is attached: the carriage follows the velocity v that the dynamics
# block computes from the measured drawbar pull F_hat (paper Eq. 1-3, Table 1).
# Compare with sim-exp4-actual-w15.yaml (the self-propelled drive):
#
#   hilsplc run stations/sim-exp4-hils-w15.yaml   --out runs/exp4-hils-w15
#   hilsplc run stations/sim-exp4-actual-w15.yaml --out runs/exp4-actual-w15
#   hilsplc compare runs/exp4-hils-w15 runs/exp4-actual-w15
#
# Values take units: "0.1 s", "100 ms", "10 deg/s" all work; a bare number is in the
# parameter's own unit (hilsplc plugins --params lists them).

station:
  name: sim-exp4-hils-w15
  description: Paper Exp. 4, HILS, 15 deg/s, d = 0.990 (swept to 0.998), simulated Toyoura sand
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
    W: 60 N              # vertical load: DP = F_D near s = 0.11 -> v ~ 2.33e-2 m/s at 15 deg/s
    F_D: 4.33 N          # guide friction (acts on the carriage only when it is free)
    tau_servo: 0.05 s    # carriage servo lag (ball screw attached)
    force_lag: 0.05 s    # measured force behind the soil force
    # With these 50 ms lags the effective-mass form is overdamped: no overshoot. The
    # overshoot of the paper's Figure 12 (falling as d rises) appears with a slower
    # carriage servo, keeping Exp. 1's force at t = dt (docs/experiments-physics.md):
    #   --set devices.testbed.tau_servo=0.5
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
    omega: 15 deg/s       # Experiment 4: 5 and 15 deg/s
  load:
    type: hils.constant_load
    F_vir: 0 N           # Experiment 4: no virtual traction load (Eq. 6 with F_vir = 0)
  dynamics:
    type: hils.dynamics
    m: 10 kg             # Table 1
    F_D: 4.33 N          # Table 1
    d: 0.990             # Experiment 4: 0.990, 0.992, 0.994, 0.996, 0.998
    # Eq. 3 printed in the paper is form: paper. Against this soil at 0.1 s it diverges
    # (g = c_s dt / m = 13.9 > 2 (1 - d) = 0.02: hilsplc stability). The effective-mass
    # form v_t = v_{t-1} + (1 - d) a_t dt settles (overdamped with the shipped lags). Try both:
    #   hilsplc run stations/sim-exp4-hils-w15.yaml --set blocks.dynamics.form=paper
    form: effective_mass

record:
  dir: runs
