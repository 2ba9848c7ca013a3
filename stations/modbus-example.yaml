# A Modbus load-cell amplifier and a Modbus wheel drive on one RTU line (plugin hilsplc-modbus): the
# devices are described here, register by register; no code. The wheel turns at the paper's 10 deg/s;
# the load cell's force and torque are recorded.
#
# Without the hardware, against the emulator (units 1 and 2 as below) on a pseudo-terminal:
#
#   python -m hilsplc_modbus.emulator                 # prints /dev/pts/N (RTU at 115200 baud), then ready
#   hilsplc run stations/modbus-example.yaml --duration 10 --set devices.mb.port=/dev/pts/N
#
# or over Modbus TCP:
#
#   python -m hilsplc_modbus.emulator --tcp           # prints 127.0.0.1:PORT
#   hilsplc run stations/modbus-example.yaml --duration 10 --set devices.mb.transport=tcp \
#       --set devices.mb.tcp_port=PORT

station:
  name: modbus-example
  description: A Modbus RTU load cell and wheel drive described in the station file
  seed: 1

scan:
  period: 0.01 s
  duration: 60 s
  clock: realtime                # real devices: real time
  overrun: {max_consecutive: 5, max_scan_periods: 30, grace_scans: 50}

devices:
  mb:                            # the shared Modbus link, declared before its devices
    type: modbus.client
    transport: rtu               # rtu (port, baudrate, parity, stopbits) | tcp (host, tcp_port)
    port: /dev/ttyUSB0           # better: /dev/serial/by-id/...
    baudrate: 115200
    parity: N
    stopbits: 1
    timeout: 50 ms               # a reply not complete 50 ms after its request is a timeout
    # poll_period: 5 ms          # default: poll as fast as the line allows
  loadcell:
    type: modbus.device
    bus: mb
    unit_id: 1
    inputs:                      # signal: register map
      F_hat: {table: input, address: 0, type: int16, scale: 0.01, offset: 0, unit: N}
      T_hat: {table: holding, address: 2, type: float32, word_order: big, unit: N m}
    status: {table: input, address: 10, type: uint16, fault_mask: 0x0001, stale_mask: 0x0002}
    max_age: 100 ms              # an older sample is STALE (stale_limit STALE scans in a row: FAULT)
  drive:
    type: modbus.device
    bus: mb
    unit_id: 2
    outputs:
      omega_cmd: {table: holding, address: 100, type: int32, word_order: big, scale: 0.001, unit: rad/s,
                  min: -2, max: 2, safe: 0}
    inputs:
      omega: {table: input, address: 200, type: int32, word_order: big, scale: 0.001, unit: rad/s}
    write_check: readback        # confirm a written command (and the safe value) by reading it back
    max_age: 100 ms

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}

record:
  dir: runs
