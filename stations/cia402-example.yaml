# The wheel and the carriage of the rig as two CANopen CiA 402 drives on one CAN bus (plugin
# hilsplc-cia402): the wheel turns at 10 deg/s, the carriage follows a constant 5 mm/s. Both
# drives share the bus's one SYNC per scan (sent after both have written their target) and
# hilsplc's heartbeat, which each drive's consumer heartbeat (0x1016) watches: if hilsplc dies,
# the drives quick-stop by themselves after consumer_heartbeat.
#
# As committed it runs on python-can's in-process `virtual` interface (no hardware; `hilsplc
# check` validates it). On the rig, set the bus to the real adapter:
#
#   hilsplc run stations/cia402-example.yaml --set devices.can0.interface=socketcan --set devices.can0.channel=can0
#
# Without drives, against the emulator behind a fake slcan adapter (one drive, node 2):
#
#   python -m hilsplc_cia402.emulator --node 2          # prints /dev/pts/N
#   hilsplc run stations/cia402-example.yaml --duration 10 --set devices.can0.interface=slcan \
#       --set devices.can0.channel=/dev/pts/N --set devices.carriage.node_id=2 ...
#
# Reset a drive in FAULT without starting a run: python -m hilsplc_cia402.reset stations/cia402-example.yaml wheel

station:
  name: cia402-example
  description: The wheel and carriage as CiA 402 velocity drives on one CAN bus
  seed: 1

scan:
  period: 0.01 s
  duration: 10 s

devices:
  can0:                          # the CAN bus, declared before its drives
    type: can.bus
    interface: virtual           # socketcan on the rig
    channel: cia402-example      # can0 on the rig
    bitrate: 500000
  wheel:                         # the in-wheel motor
    type: cia402.drive
    bus: can0
    node_id: 2
    eds: null                    # the drive's EDS/DCF, relative to this file (null: the plugin's generic one)
    mode: profile_velocity       # or cyclic_sync_velocity
    quantity: angular            # cmd/vel in rad/s of the wheel, pos in rad
    gear_ratio: 100              # motor revs per wheel rev
    counts_per_rev: 4096         # encoder counts per motor rev (0x6064)
    velocity_unit: null          # 0x60FF/0x606C in encoder counts/s
    heartbeat: 50 ms             # the drive's heartbeat (0x1017)
    consumer_heartbeat: 300 ms   # the drive quick-stops when hilsplc's heartbeat is older (0x1016, 0x6007)
    watchdog: 200 ms             # FAULT when the drive's heartbeat is older
    fault_reset: false           # true: reset a drive in FAULT at start
    signals: {cmd: omega_cmd, vel: omega, pos: wheel_angle, statusword: wheel_statusword}
  carriage:                      # the ball-screw carriage
    type: cia402.drive
    bus: can0
    node_id: 3
    quantity: linear             # cmd/vel in m/s, pos in m
    lead: 5 mm                   # ball-screw lead per motor rev
    counts_per_rev: 10000
    signals: {cmd: v_cmd, vel: v, pos: x, statusword: carriage_statusword}

blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  carriage_command: {type: hils.carriage_profile, v: 5 mm/s}

record:
  dir: runs
