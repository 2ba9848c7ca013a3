# Experiment 1 of the paper (normal travelling), HILS, with the traction force F_hat from a Modbus load
# cell and both actuators on the same Modbus RTU line (plugin hilsplc-modbus): the wheel drive (unit 2)
# turns at 10 deg/s, the carriage drive (unit 3) follows the computed v. The blocks and parameters are
# sim-exp1-hils.yaml's. Against the Modbus emulator, whose load cell measures the drawbar pull of the
# simulated Toyoura sand at the drives' actual v and omega (the rig emulator's soil physics, with
# sim.testbed's defaults), the loop is the paper's, closed through Modbus:
#
#   python -m hilsplc_modbus.emulator                 # prints /dev/pts/N, then ready
#   hilsplc run stations/sim-exp1-hils-modbus.yaml --duration 10 --set devices.mb.port=/dev/pts/N
#
# and compare with the pure simulation:
#
#   hilsplc run stations/sim-exp1-hils.yaml --duration 10 --out runs/sim
#   hilsplc compare runs/<this run> runs/sim

station:
  name: sim-exp1-hils-modbus
  description: Paper Exp. 1, HILS, with F_hat from a Modbus load cell and the drives on Modbus RTU
  seed: 1

scan:
  period: 0.1 s                  # the paper's sampling interval
  duration: 60 s
  clock: realtime
  overrun: {max_consecutive: 5, max_scan_periods: 10, grace_scans: 5}

devices:
  mb:
    type: modbus.client
    transport: rtu
    port: /dev/ttyUSB0
    baudrate: 115200
    timeout: 50 ms
  force:                         # the load-cell amplifier: F_hat is the drawbar pull
    type: modbus.device
    bus: mb
    unit_id: 1
    inputs:
      F_hat: {table: input, address: 0, type: int16, scale: 0.01, unit: N}
    status: {table: input, address: 10, type: uint16, fault_mask: 0x0001, stale_mask: 0x0002}
    max_age: 100 ms
  wheel:                         # the in-wheel motor's drive
    type: modbus.device
    bus: mb
    unit_id: 2
    outputs:
      omega_cmd: {table: holding, address: 100, type: int32, scale: 0.001, unit: rad/s, min: -2, max: 2, safe: 0}
    inputs:
      omega: {table: input, address: 200, type: int32, scale: 0.001, unit: rad/s}
    write_check: readback
    max_age: 200 ms
  carriage:                      # the ball-screw carriage's drive, following the computed v
    type: modbus.device
    bus: mb
    unit_id: 3
    outputs:
      v: {table: holding, address: 300, type: int32, scale: 1.0e-6, unit: m/s, min: -0.2, max: 0.2, safe: 0}
    inputs:
      v_c: {table: input, address: 400, type: int32, scale: 1.0e-6, unit: m/s}
    write_check: readback
    max_age: 200 ms

blocks:                          # sim-exp1-hils.yaml's, in its order
  command: {type: hils.wheel_command, omega: 10 deg/s}
  load: {type: hils.constant_load, F_vir: 0 N}
  dynamics: {type: hils.dynamics, m: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass}
  guard: {type: hils.divergence_guard, signal: v, max_abs: 0.1 m/s}

record:
  dir: runs
