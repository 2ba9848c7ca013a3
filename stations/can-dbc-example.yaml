# Experiment 1 (HILS) on the simulated testbed, with F_hat from a CAN force sensor described by a
# DBC file (plugin hilsplc-can-dbc): the DBC's ForceSensor message (0x181, multiplexed: Fx, Fy on
# channel 0, Fz and the temperature on channel 1, every 10 ms) gives F_hat and Fz, and the wheel
# command goes out in the DBC's WheelCommand message (0x201, deg/s in the DBC, rad/s in hilsplc).
# The rest stays simulated. It checks without hardware (the bus is python-can's in-process
# virtual interface, opened only by `hilsplc run`).
#
# On a rig: set the bus to the real interface, e.g.
#   hilsplc run stations/can-dbc-example.yaml --set devices.can0.interface=socketcan --set devices.can0.channel=can0
# Without hardware, against the DBC emulator behind a fake slcan adapter on a pseudo-terminal:
#   python -m hilsplc_can_dbc.emulator --set ForceSensor.Fx=4.33 --set ForceSensor.Fz=60   # prints /dev/pts/N
#   hilsplc run stations/can-dbc-example.yaml --duration 10 --set devices.can0.interface=slcan \
#       --set devices.can0.channel=/dev/pts/N --set 'devices.can0.options={sleep_after_open: 0}'
# (the emulator's Fx does not follow the simulated soil: this checks the wiring and the devices).

station:
  name: can-dbc-example
  description: Paper Exp. 1, HILS, simulated testbed with F_hat from a DBC-described CAN force sensor
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s
  overrun: {max_consecutive: 5, max_scan_periods: 10}

devices:
  can0:                    # the CAN bus, shared by every CAN device: declare it before them
    type: can.bus
    interface: virtual     # socketcan on a rig
    channel: can0
    bitrate: 500000
  testbed: {type: sim.testbed, r: 0.10 m, b: 0.10 m, W: 60 N, F_D: 4.33 N, tau_servo: 0.05 s, force_lag: 0.05 s}
  force:                   # the CAN force sensor and the wheel command, both from the DBC
    type: dbc.device
    bus: can0
    dbc: ../plugins/hilsplc-can-dbc/hilsplc_can_dbc/example.dbc   # relative to this file
    inputs: {F_hat: ForceSensor.Fx, Fz: ForceSensor.Fz}           # port: MESSAGE.SIGNAL; units from the DBC (N)
    outputs: {omega_cmd: WheelCommand.omega_cmd}                  # the DBC signal is in deg/s
    units: {omega_cmd: rad/s}                                     # the port is in rad/s, converted
    defaults: {WheelCommand.Enable: 1}                            # the other signals of WheelCommand
    safe_values: {omega_cmd: 0 rad/s}                             # sent once by safe()
    send: every_scan       # or cycle_time: at the DBC's GenMsgCycleTime (20 ms), counted in scans
    # max_age: 30 ms       # default: 3 x the DBC cycle time of each received message
    first_timeout: 1 s     # configure waits this long for every received message
  wheel: {type: sim.wheel_motor}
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
