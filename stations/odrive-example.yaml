# Experiment 1 (HILS) on the simulated testbed, with one real device: the wheel is an ODrive
# axis over CAN simple (plugins hilsplc-can and hilsplc-odrive) instead of the simulated wheel
# motor; the rest stays simulated. The wheel command omega_cmd goes to the axis (set input vel)
# and omega comes back from its encoder estimates.
#
# As shipped the bus is python-can's in-process 'virtual' interface, so `hilsplc check` passes
# without hardware (a run would find no axis on it: "no heartbeat from node 1"). On a rig:
#
#   hilsplc run stations/odrive-example.yaml --set devices.can0.interface=socketcan --set devices.can0.channel=can0
#
# Without an ODrive, against the emulator behind a fake slcan adapter on a pseudo-terminal:
#
#   python -m hilsplc_odrive.emulator --node 1          # prints /dev/pts/N
#   hilsplc run stations/odrive-example.yaml --duration 10 --set devices.can0.interface=slcan \
#       --set devices.can0.channel=/dev/pts/N --set devices.can0.options.sleep_after_open=0
#
# (the emulated axis does not feel the simulated soil: this checks the wiring and the device,
# not the physics).

station:
  name: odrive-example
  description: Paper Exp. 1, HILS, simulated testbed with an ODrive axis (CAN simple) as the wheel motor
  seed: 1

scan:
  period: 0.01 s             # the set input vel is sent every scan: it feeds the axis watchdog (set with odrivetool)
  duration: 60 s

devices:
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N, F_D: 4.33 N, tau_servo: 0.05 s, force_lag: 0.05 s}
  force: {type: sim.force_sensor, noise: 0.05 N}
  can0:                      # the CAN bus, declared before the devices that use it
    type: can.bus
    interface: virtual       # socketcan on a rig; slcan for a serial adapter
    channel: odrive-example  # can0 for socketcan; the adapter's serial port for slcan
    bitrate: null            # null: the interface's own (socketcan: set with ip link)
  wheel:                     # the in-wheel motor: one ODrive axis
    type: odrive.axis
    bus: can0
    node_id: 1               # axis.config.can.node_id
    quantity: angular        # cmd and vel in rad/s of the wheel, pos in rad
    gear_ratio: 1            # motor revolutions per wheel revolution
    input_mode: passthrough  # or vel_ramp (the ODrive ramps at its own vel_ramp_rate)
    ramp: null               # host-side rate limit of the command [rev/s^2 of the motor]
    clear_errors: false      # true: clear the axis errors at configure
    heartbeat_timeout: 0.3 s # no heartbeat this long: FAULT
    encoder_timeout: 50 ms   # no encoder estimate this long: STALE
    safe_state: idle         # or estop
    timeout: 1 s             # configure/activate waits: first heartbeat, closed loop
    signals: {cmd: omega_cmd, vel: omega, pos: wheel_angle, axis_state: wheel_axis_state,
              axis_error: wheel_axis_error}
  carriage: {type: sim.carriage, mode: servo, signals: {v_cmd: v}}
  x_scale: {type: sim.scale, axis: horizontal}
  z_scale: {type: sim.scale, axis: vertical, signals: {x: sinkage}}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  load: {type: hils.constant_load, F_vir: 0 N}
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
