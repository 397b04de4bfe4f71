"""The validated configuration as frozen dataclasses (SI units), and ConfigError.

controller.config reads the YAML file into these; the decisions (controller.control) and the
shell take them as plain data without the reader. Physical types (Payload) live with the
physics in controller.model.joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from controller.model.joint import Payload

__all__ = [
    "ConfigError", "Payload", "CableConfig", "JointConfig", "LimitsConfig", "BusConfig",
    "DriveConfig", "DrivesConfig", "DaemonConfig", "RealtimeConfig", "ControlConfig", "AxisLimits",
    "TrajectoryConfig", "InterlocksConfig", "TelemetryConfig", "POSTMORTEM_FORMATS", "RosConfig", "CalibrationConfig",
    "Config",
    "default_of",
]


def default_of(cls: type, name: str) -> Any:
    """The declared default of field ``name`` of dataclass ``cls`` (a slots dataclass has no
    class attribute holding it: ``cls.name`` is the slot's descriptor)."""
    return cls.__dataclass_fields__[name].default


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong unit, or inconsistent."""

    def __init__(self, key: str, value: Any, expected: str):
        self.key, self.value, self.expected = key, value, expected
        super().__init__(f"config key '{key}': got {value!r}; expected {expected}")


# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True, slots=True)
class CableConfig:
    """One cable: its holes (docs/model.md topology) and its drum/motor/cord ratings (SI)."""

    name: str
    base_hole: str          # "P1" | "P2"
    platform_hole: str      # "Q1" | "Q2"
    drum_radius_m: float
    motor_torque_nm: float  # torque limit at the drum
    rated_tension_n: float
    axial_rigidity_n: float  # E*A of the cord


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Tension and workspace limits (SI)."""

    tension_floor_n: float
    tension_ceiling_n: float
    max_tilt_rad: float
    yaw_min_rad: float
    yaw_max_rad: float
    lift_min_m: float
    lift_max_m: float
    max_condition: float
    planning_margin_n: float  # planned tensions keep this far inside [floor, ceiling]


@dataclass(frozen=True, slots=True)
class JointConfig:
    """The mechanism (docs/model.md), SI units, global frame Z up."""

    p_m: float
    q_m: float
    d1_m: float
    home_lift_m: float
    pretension_n: float
    spring_rate_n_per_m: float
    free_length_m: float          # solved from the home pretension unless given
    free_length_solved: bool
    platform_mass_kg: float
    payload: Payload
    gravity_m_s2: tuple[float, float, float]
    cables: tuple[CableConfig, CableConfig, CableConfig, CableConfig]
    platform_com_m: float = 0.0   # above o along the shaft; only a calibration sets it


@dataclass(frozen=True, slots=True)
class BusConfig:
    """The CAN bus: python-can interface and channel, bitrate, bus-load ceiling, trace dir."""

    interface: str            # "socketcan" | "virtual"
    channel: str
    bitrate_bps: int
    load_ceiling: float       # fraction, e.g. 0.70
    trace_dir: str | None     # None: no trace recorded
    trace_max_bytes: int = 64_000_000  # a trace file is rotated at this size (B)
    trace_keep: int = 8       # trace files kept in trace_dir (the oldest are removed)


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """One CiA 402 drive (cable order of docs/model.md)."""

    cable: str
    node_id: int              # 1..127
    eds_path: str             # absolute path of the device description
    counts_per_rev: int       # encoder counts per motor revolution
    gear_ratio: float         # motor revolutions per drum revolution
    direction: int            # +1 | -1: sign of counts for increasing cable length
    rated_torque_nm: float    # 0x6076 at the motor; torque objects are per mille of it
    zero_length_m: float      # cable length at which the drive reads 0 counts
    drum_radius_m: float      # copied from the cable
    tension_bias_n: float = 0.0  # subtracted from the measured tension (a calibration sets it)
    # start-up extras (drivers.startup): (index, sub, value, name) written if they differ and
    # read back; an explicit torque polarity for a drive wired the other way (None: default)
    sdo_writes: tuple[tuple[int, int, int, str], ...] = ()
    torque_polarity: int | None = None


@dataclass(frozen=True, slots=True)
class DrivesConfig:
    """The four drives and the CANopen timing shared by them (SI seconds)."""

    nodes: tuple[DriveConfig, DriveConfig, DriveConfig, DriveConfig]
    master_node_id: int
    master_heartbeat_period_s: float
    drive_consumer_timeout_s: float
    drive_heartbeat_period_s: float
    drive_heartbeat_timeout_s: float
    boot_timeout_s: float
    sdo_timeout_s: float
    state_timeout_s: float


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """cdpsd's local API: Unix socket path (None: the default path shared with cdpsctl),
    owner group (None: the daemon's own), client count and request size bounds (bytes), the
    time (s) after which an idle client is dropped."""

    socket_path: str | None = None
    group: str | None = None
    max_clients: int = 8
    max_message_bytes: int = 65536
    idle_timeout_s: float = 30.0


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """Real-time settings of the loop thread, each applied only when permitted (logged if not):
    SCHED_FIFO priority (0: off), mlockall, CPU affinity (empty: no pinning), and the CPU
    wake-up latency requested through PM QoS (/dev/cpu_dma_latency, s; None: no request) while
    the loop runs: 0 keeps idle CPUs polling instead of halting, so a sleeping loop wakes on
    time (cyclictest does the same)."""

    sched_fifo_priority: int = 80
    lock_memory: bool = True
    cpus: tuple[int, ...] = (1,)
    cpu_wakeup_latency_s: float | None = 0.0


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """The fixed-rate cycle: rate (Hz), consecutive deadline misses that fault (0: counted only,
    set by ``cdpsd --sim`` on a desktop; the configuration file needs >= 1), command queue
    capacity, the busy-wait before each deadline (s), the status publication rate (Hz) and the
    longest gap between two cycles (s) that is not a fault (a stall)."""

    rate_hz: float = 500.0
    deadline_miss_limit: int = 5
    max_stall_s: float = 0.02
    command_queue: int = 32
    busy_wait_s: float = 200e-6
    status_rate_hz: float = 50.0
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Kinematic limits of one trajectory axis: rad/s, rad/s^2, rad/s^3 (angles) or m/s,
    m/s^2, m/s^3 (lift)."""

    velocity: float
    acceleration: float
    jerk: float


@dataclass(frozen=True, slots=True)
class TrajectoryConfig:
    """ruckig limits per axis (roll, pitch, yaw, lift); auto-lift of moves whose lift is not
    given; sample periods (s) of the planned-move check and of its stability check."""

    roll: AxisLimits = AxisLimits(math.radians(30), math.radians(120), math.radians(1000))
    pitch: AxisLimits = AxisLimits(math.radians(30), math.radians(120), math.radians(1000))
    yaw: AxisLimits = AxisLimits(math.radians(30), math.radians(120), math.radians(1000))
    lift: AxisLimits = AxisLimits(0.020, 0.100, 1.0)
    auto_lift: bool = True
    check_step_s: float = 0.010
    stability_step_s: float = 0.100

    @property
    def axes(self) -> tuple[AxisLimits, AxisLimits, AxisLimits, AxisLimits]:
        return (self.roll, self.pitch, self.yaw, self.lift)


@dataclass(frozen=True, slots=True)
class InterlocksConfig:
    """Interlock thresholds (SI): pretension tolerance (N), time limit (s), largest per-cable
    trim (m) and settle time (s); following error (m of cable); TPDO timeout (cycles); FK
    residual (m); stability check of planned moves on/off; at rest, the measured tensions'
    largest excess over the statics of the measured pose (N) that is a warning / a fault;
    consecutive samples a measured tension must be outside [tension_floor, tension_ceiling]
    before it faults (cycles)."""

    pretension_tolerance_n: float = 1.0
    pretension_timeout_s: float = 10.0
    pretension_max_trim_m: float = 0.003
    pretension_settle_s: float = 0.1
    following_error_m: float = 0.001
    tpdo_timeout_cycles: int = 3
    fk_residual_m: float = 1e-4
    stability_check: bool = True
    plausibility_warn_n: float = 0.5
    plausibility_fault_n: float = 2.0
    tension_samples: int = 3


POSTMORTEM_FORMATS = ("csv", "mcap")   # telemetry.postmortem_format


@dataclass(frozen=True, slots=True)
class TelemetryConfig:
    """Telemetry ring length (s of cycles), post-mortem length (s), directory, how many
    post-mortem files are kept there (the oldest are removed) and their format (csv | mcap)."""

    ring_s: float = 60.0
    postmortem_s: float = 10.0
    postmortem_dir: str = "out/postmortem"
    postmortem_keep: int = 50
    postmortem_format: str = "csv"


@dataclass(frozen=True, slots=True)
class RosConfig:
    """The ROS 2 bridge over Zenoh (controller/service/ros): off unless enabled. ``endpoints``
    are Zenoh listen endpoints (loopback by default), ``connect`` endpoints to dial (e.g. the
    arm computer's rmw_zenohd router); ``rate_hz`` of joint_states/cable_states, ``diagnostics_rate_hz``
    of /diagnostics (<= rate_hz; 1 Hz by default, as ROS' diagnostic_updater publishes)."""

    enabled: bool = False
    domain_id: int = 0
    namespace: str = "/cdps"
    mode: str = "rmw_zenoh"        # "rmw_zenoh" | "ros2dds"
    endpoints: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    rate_hz: float = 50.0
    diagnostics_rate_hz: float = 1.0


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    """Where cdpsd finds the calibration it applies on top of this configuration
    (``cdpsctl calibrate --apply`` writes it); None: no calibration is applied. ``applied``:
    what was applied (set by controller.calibration_file, reported in info/status).
    ``routing_length_m``: the measured length of each cable from its drum to its base hole (m),
    a known input of the fit (it trades off with E*A when fitted)."""

    file: str | None = None
    routing_length_m: float = 0.0
    applied: dict | None = field(default=None, compare=False)


@dataclass(frozen=True, slots=True)
class HomingConfig:
    """``cdpsctl home`` (control.homing), SI: where the result is kept (None: not kept); whether
    the configured zero (drives.units.zero_length) is trusted without homing (absolute encoders
    zeroed with the vendor's tool; the simulated drives of the HIL rigs); the tension homing's
    winding speed (m/s), contact tension (N), balance tolerance (N), refining sweeps' tension
    swing (N) and speed (m/s), settle after each step (s), most travel per cable (m) and time
    limit (s)."""

    file: str | None = None
    trust_zero_length: bool = False
    speed_m_s: float = 0.002
    contact_tension_n: float = 5.0
    tolerance_n: float = 0.25
    sweep_tension_n: float = 0.8
    sweep_speed_m_s: float = 0.004
    settle_s: float = 0.4
    max_travel_m: float = 0.1
    timeout_s: float = 180.0


@dataclass(frozen=True, slots=True)
class Config:
    """The whole validated configuration. Sections of later subsystems are added here."""

    joint: JointConfig
    limits: LimitsConfig
    bus: BusConfig
    drives: DrivesConfig
    source: str = "<memory>"
    extra: dict = field(default_factory=dict, compare=False)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    interlocks: InterlocksConfig = field(default_factory=InterlocksConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    ros: RosConfig = field(default_factory=RosConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    homing: HomingConfig = field(default_factory=HomingConfig)
    origin: str = field(default="", compare=False)  # controller.config_paths: which step found it
