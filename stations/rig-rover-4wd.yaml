# A four-wheel rover as HILS on the real single-wheel testbed: the rig's wheel is the rover's
# wheel 1 (front left), the three others are virtual (rover.virtual_wheels on Toyoura sand,
# docs/rover.md). A template like stations/rig-single-wheel.yaml (same hardware, same CHANGE marks):
#
#   hilsplc check stations/rig-rover-4wd.yaml           # validates without opening anything
#
# Hardware (each a plugin of its own, see plugins/*/README.md):
#   - force:    Leptrino 6-axis force-torque sensor on USB (hilsplc-leptrino): wheel 1's F_hat
#   - wheel:    the in-wheel motor, a CiA 402 velocity drive on CAN (hilsplc-cia402)
#   - carriage: the ball-screw carriage, a CiA 402 velocity drive on the same CAN bus: it moves
#               wheel 1 at the rover's velocity v
#   - z_scale:  the vertical linear scale (sinkage), a serial DRO (hilsplc-serial-scale)
# The paper's rig has no vertical load actuator: its load is fixed (a dead weight, W_fixed), so
# rover.body writes W_err, the load it computes for wheel 1 less the rig's, and reports its mean
# and largest magnitude (docs/rover.md). A rig with an actuator sets hardware_load: actuated and
# wires W_cmd to it.
# Safety without hilsplc: as rig-single-wheel.yaml (both drives' heartbeat consumers and quick-stop).

station:
  name: rig-rover-4wd
  description: Four-wheel rover HILS, wheel 1 on the real single-wheel testbed, three virtual wheels
  seed: 1

scan:
  period: 0.1 s
  duration: 60 s
  clock: realtime
  overrun: {max_consecutive: 3, max_scan_periods: 5, grace_scans: 5}
  realtime:
    fifo_priority: 50            # needs CAP_SYS_NICE or LimitRTPRIO= (hilsplc unit sets it)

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
  command:                       # one command for all four wheels
    type: hils.wheel_command
    omega: 10 deg/s
  load:                          # a virtual drawbar load on the rover: 4.33 N per wheel
    type: hils.constant_load
    F_vir: 17.32 N
  wheels:
    type: rover.virtual_wheels
    wheels: [2, 3, 4]
    r: 0.10 m                    # CHANGE: the rig wheel's radius and width (the virtual wheels are its copies)
    b: 0.10 m
    model_wheel: 1               # the model's prediction for the rig's wheel, from its measured omega
    model_omega: omega
  body:
    type: rover.body
    M: 24.4732 kg                # 4 x 60 N / g: wheel 1 carries the rig's 60 N at rest
    I_pitch: 1.0                 # kg m^2
    h_cg: 0.1 m
    wheel_x: [0.2, 0.2, -0.2, -0.2]   # front left (the rig's), front right, rear left, rear right
    loads: [F_vir]
    form: implicit               # backward Euler of M dv/dt = F_t: the rover's own mass (docs/rover.md)
    c_v: 8315 N s/m              # CHANGE: the soil's 4 x dDP/ds / (r omega) at the steady slip (Toyoura sand's at
                                 # 10 deg/s: python examples/rover.py; hilsplc calibrate fits a real soil)
    hardware_wheel: 1
    hardware_load: fixed
    W_fixed: 60 N                # CHANGE: the rig's dead weight on the wheel
  guard:
    type: hils.divergence_guard  # stop the run if the computed v runs away
    max_abs: 0.05 m/s

record:
  dir: runs
  fsync_interval: 1 s

log:
  level: warning
  loggers: {canopen: error}      # canopen's "Transfer aborted" lines only when they matter
