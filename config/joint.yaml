# cdps-joint: the prototype wrist of docs/model.md (He, Xu, Gao, Appl. Sci. 2020).
# Every quantity carries its unit; the loader converts to SI once and validates every key.
# Unknown keys, missing keys, wrong units and inconsistent values are refused at load.

joint:
  # Hole radii and the lower shaft (docs/model.md "Prototype parameters", from the paper).
  base_hole_radius: 74 mm          # p: P1 = (0, -p, -d1), P2 = (0, +p, -d1)
  platform_hole_radius: 74 mm      # q: Q1 = (-q, 0, 0), Q2 = (+q, 0, 0) in the platform frame
  lower_shaft: 50 mm               # d1: O1 = (0, 0, -d1)
  home_lift: 50 mm                 # nominal d2 at the home pose
  pretension: 23.5 N               # every cable at home (lift 50 mm, platform mass only)
  spring:
    rate: 2.0 N/mm                 # K (chosen here, not given by the paper)
    free_length: solve             # "solve": l0 from the home pretension at load; or e.g. "130 mm"
  platform:
    mass: 0.5 kg                   # upper platform, centre of mass at o (chosen here)
  payload:                         # default payload; the CLI/API may give another at run time
    mass: 0 kg
    com_along_shaft: 0 mm          # centre of mass above o, along the upper shaft
  gravity: [0 m/s^2, 0 m/s^2, -9.81 m/s^2]   # global frame, Z up along the lower shaft

cables:
  # Topology of docs/model.md: every base hole paired with every platform hole.
  # drum_radius 10 mm and 2.12 N*m give 212 N per cable at full motor torque.
  # axial_rigidity E*A: polypropylene braided cord, 2 mm diameter, E ~ 1.5 GPa (typical
  # isotactic-PP fibre modulus, 1.3-1.8 GPa) -> E*A ~ 4.7 kN. ASSUMPTION: no datasheet for
  # the prototype's cord; rope construction lowers the effective modulus.
  # rated_tension: working load of that cord (ASSUMPTION, ~1/4 of a ~1.2 kN break load).
  - {name: "1", base_hole: P1, platform_hole: Q2, drum_radius: 10 mm, motor_torque: 2.12 N*m, rated_tension: 300 N, axial_rigidity: 4700 N}
  - {name: "2", base_hole: P1, platform_hole: Q1, drum_radius: 10 mm, motor_torque: 2.12 N*m, rated_tension: 300 N, axial_rigidity: 4700 N}
  - {name: "3", base_hole: P2, platform_hole: Q2, drum_radius: 10 mm, motor_torque: 2.12 N*m, rated_tension: 300 N, axial_rigidity: 4700 N}
  - {name: "4", base_hole: P2, platform_hole: Q1, drum_radius: 10 mm, motor_torque: 2.12 N*m, rated_tension: 300 N, axial_rigidity: 4700 N}

limits:
  tension_floor: 5 N               # below this a cable is slack (docs/model.md)
  tension_ceiling: 150 N           # below both 212 N (motor) and 300 N (rated)
  max_tilt: 18 deg                 # hypot(roll, pitch); the paper sweeps tilt to pi/10
  yaw: [-45 deg, 45 deg]           # statics degenerate as |yaw| -> 90 deg
  lift: [30 mm, 70 mm]             # d2 range of the linear bearing
  max_condition: 1000              # 4x4 statics (moment rows scaled by 1/p), 1-norm condition
  planning_margin: 1 N             # planned moves keep tensions in [floor + m, ceiling - m]: measured
                                   # tensions differ by torque resolution (0.21 N), friction, tracking

bus:
  interface: socketcan             # socketcan (can0 / vcan0) or virtual (in-process); cdpsd --sim forces virtual
  channel: can0
  bitrate: 1 Mbit/s
  load_ceiling: 70 %               # start-up refuses a cycle rate whose worst-case bus load exceeds this
  trace: none                      # none; default (<state dir>/trace); or a directory (relative to this
                                   # file, or absolute): every run writes candump-format .log files there
  trace_max_size: 64 MB            # a trace file is closed and a new one started at this size
  trace_keep: 8                    # trace files kept in the directory (the oldest removed): <= 8 x 64 MB

drives:
  # CANopen CiA 402 servo drives, cyclic synchronous position (CSP) with torque offset 0x60B2.
  master_node_id: 100              # the master's own heartbeat producer id (0x700 + id)
  master_heartbeat_period: 100 ms  # the master's heartbeat; drives consume it (0x1016)
  drive_consumer_timeout: 300 ms   # written to each drive's 0x1016: master silent this long -> quick stop
  drive_heartbeat_period: 50 ms    # written to each drive's 0x1017
  drive_heartbeat_timeout: 200 ms  # master declares a drive lost when its heartbeat is this late
  boot_timeout: 3 s                # per node, after NMT reset communication
  sdo_timeout: 1 s
  state_timeout: 1 s               # per CiA 402 power-state transition
  units:                           # shared by all four drives; a node may override any of these keys
                                   # with its own units: mapping, e.g. {cable: "1", ..., units: {gear_ratio: 2}}
    eds: drive_cia402.eds          # relative to this file, or absolute
    counts_per_rev: 65536          # encoder counts per motor revolution
    gear_ratio: 1                  # motor revolutions per drum revolution
    rated_torque: 2.12 N*m         # 0x6076; torque offset/actual are per mille of this (at the motor)
    zero_length: home              # cable length at count 0: "home" (the home pose's length) or e.g. "144.7 mm"
  nodes:                           # cable order of docs/model.md
    # optional per node (docs/commissioning.md): torque_polarity (1 | -1), sdo_writes
    #   [{index: 0x6085, sub: 0, value: 200000, name: quick-stop deceleration}, ...], each
    #   written only if the drive differs, then read back
    - {cable: "1", node_id: 1, direction: 1}
    - {cable: "2", node_id: 2, direction: -1}
    - {cable: "3", node_id: 3, direction: 1}
    - {cable: "4", node_id: 4, direction: -1}

daemon:
  # cdpsd's local API (newline-delimited JSON over a Unix domain socket, mode 0660).
  socket: default                  # "default": $XDG_RUNTIME_DIR/cdps/cdpsd.sock for a user, /run/cdps/cdpsd.sock for root; or a path
  group: none                      # owner group of the socket (e.g. cdps) or none (the daemon's group)
  max_clients: 8                   # further connections are refused with an error
  max_message: 65536               # bytes per request line; longer requests are refused
  idle_timeout: 30 s               # a client silent this long is dropped (1 s .. 1 h); stop, disable
                                   # and status get through even when max_clients are connected

control:
  # The fixed-rate cycle (controller/loop.py).
  rate: 500 Hz                     # refused at start if the bus budget (bus.load_ceiling) does not allow it
  deadline_miss_limit: 5           # consecutive late cycles -> soft fault (a single late cycle is only counted)
  command_queue: 32                # bounded queue between the API thread and the loop
  busy_wait: 200 us                # sleep until this long before each deadline, then spin. On a VM
                                   # whose timer wake-ups come late (tools/bench_loop shows it as
                                   # wake lateness) 1.5 ms removed them at 500 Hz: 0 misses/10k
  status_rate: 50 Hz               # status snapshots published to the API (and on every state change)
  max_stall: 20 ms                 # a gap between two cycles longer than this (the process stopped,
                                   # a host stall) is a fault: the drives held their setpoint meanwhile
  realtime:                        # each applied only when permitted; a log line says what was not
    sched_fifo_priority: 80        # SCHED_FIFO priority of the loop thread (0: off)
    lock_memory: true              # mlockall(MCL_CURRENT | MCL_FUTURE)
    cpus: [1]                      # CPU affinity of the loop thread ([]: no pinning)
    cpu_wakeup_latency: 0 us       # PM QoS request (/dev/cpu_dma_latency) while the loop runs; off: none
                                   # 0 keeps idle CPUs polling: on a VM host a halted vCPU woke
                                   # up to 19 ms late (10 misses/10k at 500 Hz), polling: 0.

trajectory:
  # ruckig limits in the (roll, pitch, yaw, lift) chart of docs/model.md.
  roll:  {velocity: 30 deg/s, acceleration: 120 deg/s^2, jerk: 1000 deg/s^3}
  pitch: {velocity: 30 deg/s, acceleration: 120 deg/s^2, jerk: 1000 deg/s^3}
  yaw:   {velocity: 30 deg/s, acceleration: 120 deg/s^2, jerk: 1000 deg/s^3}
  lift:  {velocity: 20 mm/s, acceleration: 100 mm/s^2, jerk: 1000 mm/s^3}
  auto_lift: true                  # a move without a lift target gets the lift keeping min tension = pretension
  check_step: 10 ms                # planned-move check: sample period along the whole trajectory
  stability_step: 100 ms           # ... and of its (slower) stability check

interlocks:
  pretension_tolerance: 1 N        # every measured tension within this of joint.pretension at home
  pretension_timeout: 10 s         # the procedure fails (naming the cable) after this long
  pretension_max_trim: 3 mm        # largest rest-length trim per cable
  pretension_settle: 100 ms        # wait after each adjustment before measuring again
  following_error: 1 mm            # |commanded - actual| rest length per cable
  tpdo_timeout_cycles: 3           # consecutive missing TPDOs of a drive -> fault
  fk_residual: 0.1 mm              # forward kinematics residual above this -> fault
  stability_check: true            # planned moves: elastic equilibrium must be stable along the move
  plausibility_warn: 0.5 N         # at rest: measured tension minus the statics of the measured pose -> warning
  plausibility_fault: 2 N          # ... -> soft fault (the same sign on every cable: a zero or spring error)
  tension_samples: 3               # a measured tension faults (tension_low/high) only after this many
                                   # consecutive cycles outside [limits.tension_floor, tension_ceiling]:
                                   # one noisy sample (friction, torque quantisation) never trips it;
                                   # detection takes (tension_samples - 1) cycles more (4 ms at 500 Hz)

telemetry:
  ring: 60 s                       # every cycle kept this long in memory
  postmortem: 10 s                 # written automatically on every fault, one file per fault
  postmortem_dir: default          # default: <state dir>/postmortem ($STATE_DIRECTORY, /var/lib/cdps for
                                   # root, ~/.local/state/cdps for a user); or a directory (relative to
                                   # this file, or absolute)
  postmortem_keep: 50              # post-mortem files kept in the directory (the oldest removed)
  postmortem_format: csv           # csv, or mcap: ROS 2 schemas as `cdpsctl record --format mcap` (Foxglove,
                                   # PlotJuggler, ros2 bag); the HIL fault matrix reads csv

ros:
  # The ROS 2 bridge over Zenoh (controller/service/ros; README "Use from ROS 2"). Off unless
  # enabled here or by `cdpsd --ros`; when off, nothing listens on the network.
  enabled: false
  domain_id: 0                     # ROS_DOMAIN_ID of the arm's graph (0..232)
  namespace: /cdps                 # topics <namespace>/joint_states, cable_states, events, joint_trajectory, stop
  mode: rmw_zenoh                  # rmw_zenoh: keys and liveliness of rmw_zenoh_cpp; ros2dds: zenoh-bridge-ros2dds layout
  endpoints: [tcp/127.0.0.1:7447]  # Zenoh listen endpoints; loopback only unless you list another address
  connect: []                      # endpoints to dial, e.g. [tcp/127.0.0.1:7447] of the arm's rmw_zenohd (then listen elsewhere)
  rate: 50 Hz                      # joint_states and cable_states (0 < rate <= 500 Hz)
  diagnostics_rate: 1 Hz           # /diagnostics (0 < it <= rate), and at once on every change; 1 Hz is ROS'
                                   # diagnostic_updater period (a status board, not a control signal)

homing:
  # `cdpsctl home` (docs/commissioning.md, "Zero and homing"). With real drives cdpsd starts not
  # homed unless this file holds a homing of the same drives (0x1018 identities), left where they are.
  file: default                    # default: <state dir>/homing.yaml (--sim: homing-sim.yaml); none; or a .yaml path
  trust_zero_length: false         # true: absolute encoders whose count 0 is drives.units.zero_length (no homing needed)
  speed: 2 mm/s                    # tension homing: winding speed while reeling each cable in
  contact_tension: 5 N             # ... a cable carrying this has taken up
  tolerance: 0.25 N                # ... the balance: every tension within this of joint.pretension
  sweep_tension: 1.2 N             # ... the refining sweeps' tension swing (several steps of the 0x6077 reading)
  sweep_speed: 2 mm/s              # ... and their speed
  settle: 400 ms                   # ... after each balance step, before measuring
  max_travel: 100 mm               # ... most rest-length change per cable (a cable not attached)
  timeout: 180 s                   # ... the whole procedure (it takes about 50 s)

calibration:
  # What `cdpsctl calibrate --apply` identified (spring, mass and centre of mass, E*A, zero offsets,
  # tension-reading biases), applied by cdpsd on top of this file at start; a file whose drives or
  # geometry differ from this configuration is refused. `cdpsctl calibrate --show` / `--revert`.
  file: default                    # default: <state dir>/calibration.yaml (used if it exists); none; or a .yaml path
  routing_length: 0 mm             # measured length of each cable from its drum to its base hole (its stretch
                                   # is part of what the drives read; fitted, it trades off with E*A)
