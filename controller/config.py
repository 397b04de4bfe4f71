"""YAML configuration -> frozen, validated dataclasses in SI units (controller.config_types),
and the builders from a configuration to the joint model and to the drivers' settings.
The file carries units (``radius: 74 mm``); this module parses them once, validates every key
(unknown, missing, wrong unit, out of range, inconsistent) and raises ``ConfigError`` naming
the key, the value and what was expected. Nothing downstream re-validates.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from controller import config_paths
from controller.config_homing import parse_homing
from controller.config_reader import Section as _Section
from controller.config_reader import count as _count
from controller.config_reader import flag as _flag
from controller.config_reader import is_off as _is_off
from controller.config_reader import path_value as _path
from controller.config_types import (
    POSTMORTEM_FORMATS,
    AxisLimits,
    BusConfig,
    CableConfig,
    CalibrationConfig,
    Config,
    ConfigError,
    ControlConfig,
    DaemonConfig,
    DriveConfig,
    DrivesConfig,
    InterlocksConfig,
    JointConfig,
    LimitsConfig,
    Payload,
    RealtimeConfig,
    RosConfig,
    TelemetryConfig,
    TrajectoryConfig,
    default_of,
)
from controller.config_yaml import KeyProblem, check_known_keys, load_yaml
from controller.model.kinematics import Pose, cable_vectors
from controller.model_build import complete_joint, model_from_joint, with_payload
from drivers.pdo import DriveScale
from drivers.settings import BusSettings, DriveNode, MasterSettings

__all__ = [
    "ConfigError", "Payload", "CableConfig", "JointConfig", "LimitsConfig", "BusConfig",
    "DriveConfig", "DrivesConfig", "DaemonConfig", "RealtimeConfig", "ControlConfig", "AxisLimits",
    "TrajectoryConfig", "InterlocksConfig", "TelemetryConfig", "RosConfig", "Config", "load_config", "parse_config",
    "DEFAULT_CONFIG_PATH", "with_payload", "model_from_joint", "drive_scales", "master_settings",
    "load_config_from",
]

# the default shipped in the package (controller/data; config/joint.yaml of the checkout)
DEFAULT_CONFIG_PATH = config_paths.packaged("joint.yaml")

BASE_HOLES = ("P1", "P2")
PLATFORM_HOLES = ("Q1", "Q2")


# --------------------------------------------------------------------------- sections
def _payload(sec: _Section) -> Payload:
    p = Payload(mass_kg=sec.q("mass", "mass", lo=0.0, lo_open=False),
                com_along_shaft_m=sec.q("com_along_shaft", "length", lo=-1.0, hi=1.0))
    sec.done()
    return p


def _cables(path: str, data: Any) -> tuple[CableConfig, ...]:
    if not isinstance(data, list) or len(data) != 4:
        raise ConfigError(path, data, "a list of exactly 4 cables")
    cables = []
    for i, item in enumerate(data):
        sec = _Section(f"{path}[{i}]", item)
        name = sec.raw("name")
        if not isinstance(name, (str, int)) or isinstance(name, bool):
            raise ConfigError(sec.key("name"), name, "a cable name string")
        c = CableConfig(
            name=str(name),
            base_hole=sec.string("base_hole", BASE_HOLES),
            platform_hole=sec.string("platform_hole", PLATFORM_HOLES),
            drum_radius_m=sec.q("drum_radius", "length", lo=0.0, hi=1.0),
            motor_torque_nm=sec.q("motor_torque", "torque", lo=0.0),
            rated_tension_n=sec.q("rated_tension", "force", lo=0.0),
            axial_rigidity_n=sec.q("axial_rigidity", "force", lo=0.0),
        )
        sec.done()
        cables.append(c)
    names = [c.name for c in cables]
    if len(set(names)) != 4:
        raise ConfigError(path, names, "4 distinct cable names")
    pairs = [(c.base_hole, c.platform_hole) for c in cables]
    if len(set(pairs)) != 4:
        raise ConfigError(path + "[*].base_hole/platform_hole", pairs,
                          "each (base hole, platform hole) pairing used exactly once")
    return tuple(cables)


def _joint(sec: _Section, cables: tuple[CableConfig, ...]) -> JointConfig:
    p = sec.q("base_hole_radius", "length", hi=1.0)
    if not p > 0:
        raise ConfigError(sec.key("base_hole_radius"), sec.data["base_hole_radius"],
                          "a radius > 0 m (at 0 the base holes P1 and P2 coincide)")
    q = sec.q("platform_hole_radius", "length", hi=1.0)
    if not q > 0:
        raise ConfigError(sec.key("platform_hole_radius"), sec.data["platform_hole_radius"],
                          "a radius > 0 m (at 0 the platform holes Q1 and Q2 coincide)")
    d1 = sec.q("lower_shaft", "length", lo=0.0, hi=1.0)
    home_lift = sec.q("home_lift", "length", lo=0.0, hi=1.0)
    pretension = sec.q("pretension", "force", lo=0.0)
    spring = sec.sub("spring")
    k = spring.q("rate", "stiffness", lo=0.0)
    fl_raw = spring.raw("free_length")
    if fl_raw == "solve":
        free_length, solved = math.nan, True
    else:
        free_length, solved = spring.q("free_length", "length", lo=0.0, hi=2.0), False
    spring.done()
    plat = sec.sub("platform")
    mass = plat.q("mass", "mass", lo=0.0, lo_open=False)
    plat.done()
    payload = _payload(sec.sub("payload"))
    g_raw = sec.raw("gravity")
    if not isinstance(g_raw, list) or len(g_raw) != 3:
        raise ConfigError(sec.key("gravity"), g_raw, "a list of 3 accelerations, e.g. [0 m/s^2, 0 m/s^2, -9.81 m/s^2]")
    g = tuple(sec.q("gravity", "acceleration", value=v, key=f"{sec.key('gravity')}[{i}]")
              for i, v in enumerate(g_raw))
    if math.hypot(*g) > 100.0:
        raise ConfigError(sec.key("gravity"), g_raw, "a magnitude <= 100 m/s^2")
    sec.done()
    return JointConfig(p_m=p, q_m=q, d1_m=d1, home_lift_m=home_lift, pretension_n=pretension,
                       spring_rate_n_per_m=k, free_length_m=free_length, free_length_solved=solved,
                       platform_mass_kg=mass, payload=payload, gravity_m_s2=g,  # type: ignore[arg-type]
                       cables=cables)  # type: ignore[arg-type]


def _range(sec: _Section, k: str, dim: str) -> tuple[float, float]:
    v = sec.raw(k)
    if not isinstance(v, list) or len(v) != 2:
        raise ConfigError(sec.key(k), v, f"a list [min, max] of two {dim}s with units")
    lo = sec.q(k, dim, value=v[0], key=f"{sec.key(k)}[0]")
    hi = sec.q(k, dim, value=v[1], key=f"{sec.key(k)}[1]")
    if not lo < hi:
        raise ConfigError(sec.key(k), v, "min < max")
    return lo, hi


def _limits(sec: _Section) -> LimitsConfig:
    floor = sec.q("tension_floor", "force", lo=0.0)
    ceiling = sec.q("tension_ceiling", "force", lo=0.0)
    if ceiling <= floor:
        raise ConfigError(sec.key("tension_ceiling"), sec.data["tension_ceiling"],
                          f"a ceiling above limits.tension_floor ({floor:g} N)")
    max_tilt = sec.q("max_tilt", "angle", lo=0.0, hi=math.radians(40.0))
    yaw_lo, yaw_hi = _range(sec, "yaw", "angle")
    if yaw_lo <= -math.radians(85) or yaw_hi >= math.radians(85):
        raise ConfigError(sec.key("yaw"), sec.data["yaw"],
                          "a range inside (-85 deg, 85 deg): statics degenerate at |yaw| = 90 deg")
    lift_lo, lift_hi = _range(sec, "lift", "length")
    if lift_lo <= 0:
        raise ConfigError(sec.key("lift") + "[0]", sec.data["lift"][0], "a positive lift")
    cond = sec.number("max_condition", lo=1.0, lo_open=True)
    margin = sec.q("planning_margin", "force", lo=0.0, lo_open=False)
    if 2.0 * margin >= ceiling - floor:
        raise ConfigError(sec.key("planning_margin"), sec.data["planning_margin"],
                          f"a margin below half the tension window ({(ceiling - floor) / 2:g} N)")
    sec.done()
    return LimitsConfig(floor, ceiling, max_tilt, yaw_lo, yaw_hi, lift_lo, lift_hi, cond, margin)


def _bus(sec: _Section, base_dir: Path = DEFAULT_CONFIG_PATH.parent) -> BusConfig:
    interface = sec.string("interface", ("socketcan", "virtual"))
    channel = sec.string("channel")
    bitrate = sec.q("bitrate", "bitrate", lo=0.0, hi=1e6)
    load = sec.q("load_ceiling", "ratio", lo=0.0, hi=1.0)
    trace_dir = _path(sec, "trace", base_dir, "trace", none_ok=True)
    max_size = sec.q("trace_max_size", "size", lo=10e3, lo_open=False, hi=100e9) if sec.has("trace_max_size") \
        else float(default_of(BusConfig, "trace_max_bytes"))
    keep = _count(sec, "trace_keep", 1, 10000) if sec.has("trace_keep") else default_of(BusConfig, "trace_keep")
    sec.done()
    return BusConfig(interface, channel, int(round(bitrate)), load, trace_dir, int(max_size), keep)


def _drives(sec: _Section, cables: tuple[CableConfig, ...], base_dir: Path,
            home_lengths: tuple[float, ...]) -> DrivesConfig:
    master_id = sec.number("master_node_id", lo=1, hi=127, integer=True)
    t = {k: sec.q(k, "time", lo=0.0, hi=60.0) for k in (
        "master_heartbeat_period", "drive_consumer_timeout", "drive_heartbeat_period",
        "drive_heartbeat_timeout", "boot_timeout", "sdo_timeout", "state_timeout")}
    if t["drive_consumer_timeout"] <= t["master_heartbeat_period"]:
        raise ConfigError(sec.key("drive_consumer_timeout"), sec.data["drive_consumer_timeout"],
                          "a timeout longer than drives.master_heartbeat_period")
    if t["drive_heartbeat_timeout"] <= t["drive_heartbeat_period"]:
        raise ConfigError(sec.key("drive_heartbeat_timeout"), sec.data["drive_heartbeat_timeout"],
                          "a timeout longer than drives.drive_heartbeat_period")
    for k in ("master_heartbeat_period", "drive_consumer_timeout", "drive_heartbeat_period"):
        ms = t[k] * 1e3
        if abs(ms - round(ms)) > 1e-6 or ms > 65535:
            raise ConfigError(sec.key(k), sec.data[k],
                              "a whole number of milliseconds, <= 65535 ms (CANopen 16-bit ms field)")
    shared_raw = sec.raw("units")
    shared = _drive_units(sec.sub("units"), base_dir)
    nodes_raw = sec.raw("nodes")
    if not isinstance(nodes_raw, list) or len(nodes_raw) != 4:
        raise ConfigError(sec.key("nodes"), nodes_raw, "a list of exactly 4 drives, in cable order")
    by_name = {c.name: i for i, c in enumerate(cables)}
    nodes: list[DriveConfig] = []
    for i, item in enumerate(nodes_raw):
        ns = _Section(f"{sec.key('nodes')}[{i}]", item)
        cable = str(ns.raw("cable"))
        if cable != cables[i].name:
            raise ConfigError(ns.key("cable"), cable, f"cable '{cables[i].name}' (drives are listed in cable order)")
        node_id = ns.number("node_id", lo=1, hi=127, integer=True)
        direction = ns.number("direction", integer=True)
        if direction not in (1, -1):
            raise ConfigError(ns.key("direction"), direction, "1 or -1")
        u = shared
        if ns.has("units"):  # per-drive override of some shared keys (validated the same way)
            own = ns.raw("units")
            if not isinstance(own, dict):
                raise ConfigError(ns.key("units"), own, "a mapping of drives.units keys to override")
            u = _drive_units(_Section(ns.key("units"), {**shared_raw, **own}), base_dir)
        extras = _node_extras(ns)
        ns.done()
        ci = by_name[cable]
        eds, cpr, gear, rated, zero_len = u
        nodes.append(DriveConfig(**extras,
            cable=cable, node_id=int(node_id), eds_path=str(eds), counts_per_rev=int(cpr),
            gear_ratio=float(gear), direction=int(direction), rated_torque_nm=rated,
            zero_length_m=home_lengths[ci] if math.isnan(zero_len) else zero_len,
            drum_radius_m=cables[ci].drum_radius_m))
    ids = [n.node_id for n in nodes]
    if len(set(ids)) != 4 or master_id in ids:
        raise ConfigError(sec.key("nodes") + "[*].node_id", ids,
                          "4 distinct node ids, none equal to drives.master_node_id")
    sec.done()
    return DrivesConfig(nodes=tuple(nodes), master_node_id=int(master_id),  # type: ignore[arg-type]
                        master_heartbeat_period_s=t["master_heartbeat_period"],
                        drive_consumer_timeout_s=t["drive_consumer_timeout"],
                        drive_heartbeat_period_s=t["drive_heartbeat_period"],
                        drive_heartbeat_timeout_s=t["drive_heartbeat_timeout"],
                        boot_timeout_s=t["boot_timeout"], sdo_timeout_s=t["sdo_timeout"],
                        state_timeout_s=t["state_timeout"])


def _drive_units(units: _Section, base_dir: Path) -> tuple[Path, int, float, float, float]:
    """drives.units (or a node's merged override): (EDS path, counts/rev, gear ratio, rated
    torque N*m, zero length m; NaN for "home")."""
    eds_raw = units.string("eds")
    eds = (base_dir / eds_raw).resolve() if not os.path.isabs(eds_raw) else Path(eds_raw)
    if not eds.is_file():
        raise ConfigError(units.key("eds"), eds_raw, f"an existing EDS file (looked at {eds})")
    cpr = units.number("counts_per_rev", lo=1, hi=2**31 - 1, integer=True)
    gear = units.number("gear_ratio", lo=0.0, lo_open=True, hi=1000.0)
    rated = units.q("rated_torque", "torque", lo=0.0)
    zl_raw = units.raw("zero_length")
    zero_len = math.nan if zl_raw == "home" else units.q("zero_length", "length", lo=0.0, hi=10.0)
    units.done()
    return eds, int(cpr), float(gear), rated, zero_len


def _node_extras(ns: _Section) -> dict:
    """One node's start-up extras: torque_polarity (1 | -1) and sdo_writes (list of
    {index, sub, value, name}, each written only if the drive differs, then read back)."""
    out: dict = {"sdo_writes": (), "torque_polarity": None}
    if ns.has("torque_polarity"):
        tp = ns.number("torque_polarity", integer=True)
        if tp not in (1, -1):
            raise ConfigError(ns.key("torque_polarity"), tp, "1 or -1")
        out["torque_polarity"] = int(tp)
    if ns.has("sdo_writes"):
        items = ns.raw("sdo_writes")
        if not isinstance(items, list):
            raise ConfigError(ns.key("sdo_writes"), items, "a list of {index, sub, value, name}")
        writes = []
        for k, item in enumerate(items):
            w = _Section(f"{ns.key('sdo_writes')}[{k}]", item)
            index = w.number("index", lo=0x1000, hi=0xFFFF, integer=True)
            sub = w.number("sub", lo=0, hi=255, integer=True)
            value = w.number("value", lo=-(2**31), hi=2**32 - 1, integer=True)
            name = w.string("name")
            w.done()
            writes.append((int(index), int(sub), int(value), name))
        out["sdo_writes"] = tuple(writes)
    return out


def _daemon(sec: _Section) -> DaemonConfig:
    sock = sec.string("socket")
    group = sec.string("group")
    clients = sec.number("max_clients", lo=1, hi=256, integer=True)
    message = sec.number("max_message", lo=1024, hi=16 * 1024 * 1024, integer=True)
    idle = sec.q("idle_timeout", "time", lo=1.0, lo_open=False, hi=3600.0)
    sec.done()
    return DaemonConfig(socket_path=None if sock == "default" else sock, group=None if group == "none" else group,
                        max_clients=int(clients), max_message_bytes=int(message), idle_timeout_s=idle)


def _control(sec: _Section) -> ControlConfig:
    rate = sec.q("rate", "frequency", lo=0.0, hi=2000.0)
    misses = sec.number("deadline_miss_limit", lo=1, hi=1000, integer=True)
    queue = sec.number("command_queue", lo=1, hi=1024, integer=True)
    busy = sec.q("busy_wait", "time", lo=0.0, lo_open=False, hi=0.01)
    if busy >= 1.0 / rate:
        raise ConfigError(sec.key("busy_wait"), sec.data["busy_wait"],
                          f"a busy-wait shorter than the cycle period {1e6 / rate:g} us")
    status = sec.q("status_rate", "frequency", lo=0.0, hi=rate)
    stall = sec.q("max_stall", "time", lo=0.0, hi=1.0)
    if stall < 2.0 / rate:
        raise ConfigError(sec.key("max_stall"), sec.data["max_stall"],
                          f"at least two cycle periods ({2e3 / rate:g} ms)")
    rt = sec.sub("realtime")
    prio = rt.number("sched_fifo_priority", lo=0, hi=99, integer=True)
    lock = _flag(rt, "lock_memory")
    cpus_raw = rt.raw("cpus")
    if not isinstance(cpus_raw, list) or not all(
            isinstance(c, int) and not isinstance(c, bool) and 0 <= c < 1024 for c in cpus_raw):
        raise ConfigError(rt.key("cpus"), cpus_raw, "a list of CPU numbers (0..1023), [] for no pinning")
    wake_raw = rt.raw("cpu_wakeup_latency")
    try:
        wake = None if _is_off(wake_raw) else rt.q("cpu_wakeup_latency", "time", lo=0.0, lo_open=False, hi=0.01)
    except ConfigError as e:
        raise ConfigError(e.key, e.value, e.expected + ", or off (no PM QoS request)") from None
    rt.done()
    sec.done()
    return ControlConfig(rate_hz=rate, deadline_miss_limit=int(misses), command_queue=int(queue),
                         busy_wait_s=busy, status_rate_hz=status, max_stall_s=stall,
                         realtime=RealtimeConfig(int(prio), lock, tuple(cpus_raw), wake))


def _axis(sec: _Section, angular: bool) -> AxisLimits:
    pre = "angular_" if angular else ""
    a = AxisLimits(velocity=sec.q("velocity", pre + "velocity", lo=0.0),
                   acceleration=sec.q("acceleration", pre + "acceleration", lo=0.0),
                   jerk=sec.q("jerk", pre + "jerk", lo=0.0))
    sec.done()
    return a


def _trajectory(sec: _Section) -> TrajectoryConfig:
    axes = {k: _axis(sec.sub(k), k != "lift") for k in ("roll", "pitch", "yaw", "lift")}
    auto = _flag(sec, "auto_lift")
    step = sec.q("check_step", "time", lo=0.0, hi=1.0)
    stab = sec.q("stability_step", "time", lo=0.0, hi=10.0)
    if stab < step:
        raise ConfigError(sec.key("stability_step"), sec.data["stability_step"], "a period >= trajectory.check_step")
    sec.done()
    return TrajectoryConfig(**axes, auto_lift=auto, check_step_s=step, stability_step_s=stab)


def _interlocks(sec: _Section) -> InterlocksConfig:
    pw, pf = (sec.q(k, "force", lo=0.0, hi=1000.0) if sec.has(k) else getattr(InterlocksConfig(), f"{k}_n")
              for k in ("plausibility_warn", "plausibility_fault"))
    if not pf >= pw:
        raise ConfigError(sec.key("plausibility_fault"), pf, f">= interlocks.plausibility_warn ({pw:g} N)")
    c = InterlocksConfig(
        pretension_tolerance_n=sec.q("pretension_tolerance", "force", lo=0.0),
        pretension_timeout_s=sec.q("pretension_timeout", "time", lo=0.0, hi=600.0),
        pretension_max_trim_m=sec.q("pretension_max_trim", "length", lo=0.0, hi=0.05),
        pretension_settle_s=sec.q("pretension_settle", "time", lo=0.0, lo_open=False, hi=10.0),
        following_error_m=sec.q("following_error", "length", lo=0.0, hi=0.1),
        tpdo_timeout_cycles=int(sec.number("tpdo_timeout_cycles", lo=1, hi=1000, integer=True)), plausibility_warn_n=pw,
        fk_residual_m=sec.q("fk_residual", "length", lo=0.0, hi=0.01), stability_check=_flag(sec, "stability_check"),
        plausibility_fault_n=pf,
        tension_samples=int(sec.number("tension_samples", lo=1, hi=100, integer=True)) if sec.has("tension_samples")
        else default_of(InterlocksConfig, "tension_samples"))
    sec.done()
    return c


def _telemetry(sec: _Section, base_dir: Path = DEFAULT_CONFIG_PATH.parent) -> TelemetryConfig:
    ring = sec.q("ring", "time", lo=0.0, hi=3600.0)
    pm = sec.q("postmortem", "time", lo=0.0, hi=ring)
    d = _path(sec, "postmortem_dir", base_dir, "postmortem")
    keep = _count(sec, "postmortem_keep", 1, 10000) if sec.has("postmortem_keep") \
        else default_of(TelemetryConfig, "postmortem_keep")
    fmt = sec.string("postmortem_format", POSTMORTEM_FORMATS) if sec.has("postmortem_format") \
        else default_of(TelemetryConfig, "postmortem_format")
    sec.done()
    return TelemetryConfig(ring_s=ring, postmortem_s=pm, postmortem_dir=str(d), postmortem_keep=keep,
                           postmortem_format=fmt)


def _calibration(sec: _Section, base_dir: Path = DEFAULT_CONFIG_PATH.parent) -> CalibrationConfig:
    v = sec.raw("file")
    if v not in (None, "none", "default") and not (isinstance(v, str) and v.endswith((".yaml", ".yml"))):
        raise ConfigError(sec.key("file"), v, "'none', 'default' (<state dir>/calibration.yaml) or a "
                                              ".yaml file path (relative to the configuration file)")
    path = None if v in (None, "none") else _path(sec, "file", base_dir, "calibration.yaml")
    lr = sec.q("routing_length", "length", lo=0.0, hi=100.0, lo_open=False) if sec.has("routing_length") else 0.0
    sec.done()
    return CalibrationConfig(file=path, routing_length_m=lr)


def _ros(sec: _Section) -> RosConfig:
    from controller.service.ros.config import parse_ros  # the bridge's own rules (endpoints, names)
    return parse_ros(sec, RosConfig, ConfigError, _flag)


# --------------------------------------------------------------------------- entry points
def _known_keys(data: Any) -> None:
    """A misspelt key is reported (with the nearest known key) before any missing-key error."""
    try:
        check_known_keys(data)
    except KeyProblem as e:
        raise ConfigError(e.key, e.value, e.expected) from None


def parse_config(data: Any, *, base_dir: Path | str = DEFAULT_CONFIG_PATH.parent,
                 source: str = "<memory>") -> Config:
    """Validate a parsed YAML tree into a Config. Raises ConfigError naming the key."""
    _known_keys(data)
    root = _Section("", data)
    cables = _cables("cables", root.raw("cables"))
    joint = _joint(root.sub("joint"), cables)
    limits = _limits(root.sub("limits"))
    if not limits.lift_min_m <= joint.home_lift_m <= limits.lift_max_m:
        raise ConfigError("joint.home_lift", root.data["joint"]["home_lift"],
                          f"a lift inside limits.lift [{limits.lift_min_m*1e3:g} mm, {limits.lift_max_m*1e3:g} mm]")
    if joint.pretension_n <= limits.tension_floor_n or joint.pretension_n >= limits.tension_ceiling_n:
        raise ConfigError("joint.pretension", root.data["joint"]["pretension"],
                          f"a pretension between limits.tension_floor ({limits.tension_floor_n:g} N) "
                          f"and limits.tension_ceiling ({limits.tension_ceiling_n:g} N)")
    for i, c in enumerate(cables):
        if limits.tension_ceiling_n > c.rated_tension_n:
            raise ConfigError("limits.tension_ceiling", root.data["limits"]["tension_ceiling"],
                              f"a ceiling <= cables[{i}].rated_tension ({c.rated_tension_n:g} N)")
        if limits.tension_ceiling_n * c.drum_radius_m > c.motor_torque_nm:
            raise ConfigError("limits.tension_ceiling", root.data["limits"]["tension_ceiling"],
                              f"a ceiling the motor can pull: cables[{i}].motor_torque / drum_radius = "
                              f"{c.motor_torque_nm / c.drum_radius_m:g} N")
    joint = complete_joint(joint, limits)  # solves l0, checks reachability
    home_lengths = cable_vectors(model_from_joint(joint, Payload()).geo, Pose(0.0, 0.0, 0.0, joint.home_lift_m)).lengths
    bus = _bus(root.sub("bus"), Path(base_dir))
    drives = _drives(root.sub("drives"), cables, Path(base_dir), home_lengths)
    daemon = _daemon(root.sub("daemon")) if root.has("daemon") else DaemonConfig()
    control = _control(root.sub("control")) if root.has("control") else ControlConfig()
    trajectory = _trajectory(root.sub("trajectory")) if root.has("trajectory") else TrajectoryConfig()
    interlocks = _interlocks(root.sub("interlocks")) if root.has("interlocks") else InterlocksConfig()
    telemetry = _telemetry(root.sub("telemetry"), Path(base_dir)) if root.has("telemetry") else TelemetryConfig()
    ros = _ros(root.sub("ros")) if root.has("ros") else RosConfig()
    homing = parse_homing(root, lambda sec: _path(sec, "file", Path(base_dir), "homing.yaml"))
    calibration = _calibration(root.sub("calibration"), Path(base_dir)) if root.has("calibration") \
        else CalibrationConfig()
    root.done()
    return Config(joint=joint, limits=limits, bus=bus, drives=drives, source=source,
                  daemon=daemon, control=control, trajectory=trajectory, interlocks=interlocks,
                  telemetry=telemetry, ros=ros, calibration=calibration, homing=homing)


def load_config(path: str | os.PathLike | None = None) -> Config:
    """Load and validate a YAML file (default: config/joint.yaml of the project)."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError("<file>", str(p), f"a readable configuration file ({e.strerror})") from None
    try:
        data = load_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError("<file>", str(p), f"valid YAML ({e})") from None
    except KeyProblem as e:
        raise ConfigError(e.key, e.value, e.expected) from None
    return parse_config(data, base_dir=p.resolve().parent, source=str(p.absolute()))


def load_config_from(cli: str | os.PathLike | None = None) -> Config:
    """The entry points' loader: the file found by controller.config_paths.find_config
    (--config, $CDPS_CONFIG, /etc/cdps/joint.yaml, the packaged default); ``origin`` says which."""
    src = config_paths.find_config(cli)
    return replace(load_config(src.path), origin=src.origin)


def drive_scales(cfg: Config) -> tuple[DriveScale, ...]:
    """The scaling of each drive (counts <-> rest length, per mille <-> torque <-> tension), in
    cable order: the one conversion between the model's cable quantities and a drive's."""
    return tuple(DriveScale(node_id=d.node_id, direction=d.direction, counts_per_rev=d.counts_per_rev,
                            gear_ratio=d.gear_ratio, drum_radius_m=d.drum_radius_m, zero_length_m=d.zero_length_m,
                            rated_torque_nm=d.rated_torque_nm, torque_polarity=d.torque_polarity or 1)
                 for d in cfg.drives.nodes)


def master_settings(cfg: Config) -> MasterSettings:
    """The CiA 402 master's settings (drivers.settings) of a configuration."""
    dr, b = cfg.drives, cfg.bus
    nodes = tuple(DriveNode(cable=d.cable, eds_path=d.eds_path, scale=s, sdo_writes=d.sdo_writes)
                  for d, s in zip(dr.nodes, drive_scales(cfg)))
    return MasterSettings(
        nodes=nodes, master_node_id=dr.master_node_id,
        master_heartbeat_period_s=dr.master_heartbeat_period_s,
        drive_consumer_timeout_s=dr.drive_consumer_timeout_s,
        drive_heartbeat_period_s=dr.drive_heartbeat_period_s,
        drive_heartbeat_timeout_s=dr.drive_heartbeat_timeout_s, boot_timeout_s=dr.boot_timeout_s,
        sdo_timeout_s=dr.sdo_timeout_s, state_timeout_s=dr.state_timeout_s,
        bus=BusSettings(interface=b.interface, channel=b.channel, bitrate_bps=b.bitrate_bps,
                        load_ceiling=b.load_ceiling, trace_dir=b.trace_dir,
                        trace_max_bytes=b.trace_max_bytes, trace_keep=b.trace_keep))
