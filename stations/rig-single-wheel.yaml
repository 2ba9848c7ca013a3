# A real single-wheel testbed (the paper's Fig. 2), the paper's Experiment 1 as HILS.
# A template: change every port, node id and ratio marked CHANGE to your rig's, then
#
#   hilsplc check stations/rig-single-wheel.yaml        # validates without opening anything
#   hilsplc unit  stations/rig-single-wheel.yaml > /etc/systemd/system/hils-rig.service
#
# Hardware (each a plugin of its own, see plugins/*/README.md):
#   - force:    Leptrino 6-axis force-torque sensor on USB (hilsplc-leptrino)
#   - wheel:    the in-wheel motor, a CiA 402 velocity drive on CAN (hilsplc-cia402)
#   - carriage: the ball-screw carriage, a CiA 402 velocity drive on the same CAN bus
#   - z_scale:  the vertical linear scale (sinkage), a serial DRO (hilsplc-serial-scale)
# Safety without hilsplc: both drives arm their own heartbeat consumer (0x1016) and
# quick-stop (0x6007) when hilsplc's heartbeat stops for consumer_heartbeat, so a SIGKILL or
# a hung machine still stops the wheel and the carriage; `hilsplc safe` (ExecStopPost=)
# stops them after a crash without their full configure.

station:
  name: rig-single-wheel
  description: Paper Exp. 1, HILS on the real single-wheel testbed
  seed: 1

scan:
  period: 0.1 s                  # the paper's sampling interval
  duration: 60 s
  clock: realtime
  overrun: {max_consecutive: 3, max_scan_periods: 5, grace_scans: 5}
  realtime:
    fifo_priority: 50            # needs CAP_SYS_NICE or LimitRTPRIO= (hilsplc unit sets it)
    # cpus: [1]                  # pin the scan thread to an isolated CPU (checked against the machine)

devices:
  can0:                          # the CAN bus: declared before the drives that use it
    type: can.bus
    interface: socketcan         # CHANGE: or slcan with channel: /dev/serial/by-id/... and options: {sleep_after_open: 0}
    channel: can0                # CHANGE: `ip link set can0 up type can bitrate 500000` before the run
    bitrate: null                # socketcan takes the bit rate from ip link
    max_send_errors: 5           # consecutive failed sends (bus off) before the bus faults
  force:                         # the traction force F_hat
    type: leptrino.ft_sensor
    port: /dev/serial/by-id/usb-Leptrino_force_sensor-if00   # CHANGE
    axis: Fx                     # CHANGE: the sensor axis along the direction of travel
    sign: 1                      # CHANGE: -1 if mounted the other way round
    tare: activate               # the mean of tare_samples samples at start reads 0 N
    tare_samples: 100
    extra_ports: [Fz]            # record the vertical load too
    stale_limit: 300 ms          # no fresh sample for this long: fault
    max_warnings: {per_scan: 0.1, window: 10 s}   # more than 1 corrupt frame in 10 scans: fault
  wheel:                         # the in-wheel motor: omega follows omega_cmd
    type: cia402.drive
    bus: can0
    node_id: 2                   # CHANGE
    mode: profile_velocity
    quantity: angular            # rad/s of the wheel
    gear_ratio: 100              # CHANGE: motor revs per wheel rev
    counts_per_rev: 4096         # CHANGE: encoder counts per motor rev
    heartbeat: 50 ms             # the drive's own heartbeat (0x1017)
    consumer_heartbeat: 300 ms   # the drive quick-stops when hilsplc is silent this long
    watchdog: 200 ms             # hilsplc faults when the drive is silent this long
    safe_timeout: 3 s            # deadline of quick stop, disable and close
    signals: {cmd: omega_cmd, vel: omega, pos: wheel_angle, statusword: wheel_statusword}
  carriage:                      # the ball-screw carriage: follows the computed v (HILS)
    type: cia402.drive
    bus: can0
    node_id: 3                   # CHANGE
    quantity: linear             # m/s
    lead: 5 mm                   # CHANGE: ball-screw lead per motor rev
    counts_per_rev: 10000        # CHANGE
    heartbeat: 50 ms
    consumer_heartbeat: 300 ms
    watchdog: 200 ms
    safe_timeout: 3 s
    signals: {cmd: v, vel: v_c, pos: x, statusword: carriage_statusword}
  z_scale:                       # the vertical scale: sinkage
    type: serial.scale
    port: /dev/serial/by-id/usb-DRO_z-if00   # CHANGE
    baudrate: 9600
    signals: {x: sinkage}

blocks:                          # run in this order every scan
  command:
    type: hils.wheel_command
    omega: 10 deg/s
  load:
    type: hils.constant_load
    F_vir: 0 N                   # Experiment 1: no virtual traction load
  dynamics:
    type: hils.dynamics
    m: 10 kg
    F_D: 4.33 N
    d: 0.994
    form: effective_mass         # Eq. 3 as printed diverges against stiff soil at 0.1 s (docs/physics.md)
  guard:
    type: hils.divergence_guard  # stop the run if the computed v runs away
    max_abs: 0.05 m/s

record:
  dir: runs
  fsync_interval: 1 s

log:
  level: warning
  loggers: {canopen: error}      # canopen's "Transfer aborted" lines only when they matter
