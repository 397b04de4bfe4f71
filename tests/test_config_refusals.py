"""Every refusal of the configuration loader, fed as a bad file: the error names the key and
the allowed range (or form), and a misspelling is reported as such before a missing key."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

from controller import config_yaml
from controller.config import DEFAULT_CONFIG_PATH, ConfigError, load_config
from controller.config_paths import packaged

BASE = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
EDS = str(packaged("drive_cia402.eds"))
_DEL = object()


def _set(tree, path: str, value):
    """Set (or delete with _DEL) the value at a dotted path with [i] list indices."""
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    node = tree
    for p in parts[:-1]:
        node = node[int(p[1:-1])] if p.startswith("[") else node[p]
    last = parts[-1]
    key = int(last[1:-1]) if last.startswith("[") else last
    if value is _DEL:
        del node[key]
    else:
        node[key] = value


def _file(tmp_path: Path, edits) -> Path:
    tree = copy.deepcopy(BASE)
    tree["drives"]["units"]["eds"] = EDS  # the file lives in tmp_path: the EDS by absolute path
    for path, value in edits:
        _set(tree, path, value)
    p = tmp_path / "joint.yaml"
    p.write_text(yaml.safe_dump(tree, sort_keys=False))
    return p


def _refusal(tmp_path, edits) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        load_config(_file(tmp_path, edits))
    return e.value


FOUR = [{"name": str(i), "base_hole": "P1", "platform_hole": "Q1", "drum_radius": "10 mm",
         "motor_torque": "2.12 N*m", "rated_tension": "300 N", "axial_rigidity": "4700 N"} for i in (1, 2, 3, 4)]

# (id, edits, key named by the error, text of the allowed range / form)
CASES = [
    ("section-not-mapping", [("joint.platform", 5)], "joint.platform", "a mapping of keys"),
    ("missing-key", [("limits.max_condition", _DEL)], "limits.max_condition", "present (missing)"),
    ("unknown-key", [("limits.colour", "red")], "limits.colour", "unknown"),
    ("wrong-unit", [("joint.lower_shaft", "50 N")], "joint.lower_shaft", "a length with a unit"),
    ("bare-number", [("joint.lower_shaft", 50)], "joint.lower_shaft", "no unit"),
    ("cables-not-4", [("cables", BASE["cables"][:3])], "cables", "exactly 4 cables"),
    ("cable-name-type", [("cables[0].name", [1])], "cables[0].name", "a cable name string"),
    ("cable-names-duplicate", [("cables[1].name", "1")], "cables", "4 distinct cable names"),
    ("cable-pairings", [("cables", FOUR)], "cables[*].base_hole/platform_hole", "exactly once"),
    ("hole-name", [("cables[0].base_hole", "P3")], "cables[0].base_hole", "one of P1, P2"),
    ("drum-radius-range", [("cables[0].drum_radius", "2 m")], "cables[0].drum_radius", "<= 1"),
    ("base-hole-radius-zero", [("joint.base_hole_radius", "0 mm")], "joint.base_hole_radius", "> 0 m"),
    ("platform-hole-radius-zero", [("joint.platform_hole_radius", "0 mm")], "joint.platform_hole_radius", "> 0 m"),
    ("free-length-range", [("joint.spring.free_length", "3 m")], "joint.spring.free_length", "<= 2"),
    ("platform-mass-negative", [("joint.platform.mass", "-1 kg")], "joint.platform.mass", ">= 0"),
    ("gravity-shape", [("joint.gravity", ["0 m/s^2", "-9.81 m/s^2"])], "joint.gravity", "a list of 3"),
    ("gravity-magnitude", [("joint.gravity", ["0 m/s^2", "0 m/s^2", "-200 m/s^2"])], "joint.gravity", "<= 100 m/s^2"),
    ("range-shape", [("limits.lift", ["30 mm"])], "limits.lift", "[min, max]"),
    ("range-order", [("limits.lift", ["70 mm", "30 mm"])], "limits.lift", "min < max"),
    ("ceiling-below-floor", [("limits.tension_ceiling", "4 N")], "limits.tension_ceiling", "above limits.tension_floor (5 N)"),
    ("max-tilt-range", [("limits.max_tilt", "50 deg")], "limits.max_tilt", "<= 0.698"),
    ("yaw-beyond-85", [("limits.yaw", ["-45 deg", "88 deg"])], "limits.yaw", "inside (-85 deg, 85 deg)"),
    ("lift-not-positive", [("limits.lift", ["-1 mm", "70 mm"]), ("joint.home_lift", "50 mm")], "limits.lift[0]", "a positive lift"),
    ("max-condition", [("limits.max_condition", 1)], "limits.max_condition", "> 1"),
    ("planning-margin", [("limits.planning_margin", "80 N")], "limits.planning_margin", "half the tension window (72.5 N)"),
    ("home-lift-outside", [("joint.home_lift", "80 mm")], "joint.home_lift", "inside limits.lift [30 mm, 70 mm]"),
    ("pretension-outside", [("joint.pretension", "200 N")], "joint.pretension", "between limits.tension_floor (5 N) and limits.tension_ceiling (150 N)"),
    ("ceiling-above-rated", [("cables[2].rated_tension", "100 N")], "limits.tension_ceiling", "<= cables[2].rated_tension (100 N)"),
    ("ceiling-above-motor", [("cables[1].motor_torque", "1 N*m")], "limits.tension_ceiling", "motor_torque / drum_radius = 100 N"),
    ("bus-interface", [("bus.interface", "pcan")], "bus.interface", "one of socketcan, virtual"),
    ("bitrate-range", [("bus.bitrate", "2 Mbit/s")], "bus.bitrate", "<= 1e+06"),
    ("load-ceiling-range", [("bus.load_ceiling", "120 %")], "bus.load_ceiling", "<= 1"),
    ("trace-form", [("bus.trace", 5)], "bus.trace", "'none', 'default'"),
    ("trace-max-size", [("bus.trace_max_size", "1 kB")], "bus.trace_max_size", ">= 10000"),
    ("trace-keep", [("bus.trace_keep", 0)], "bus.trace_keep", "[1, 10000]"),
    ("master-node-id", [("drives.master_node_id", 128)], "drives.master_node_id", "<= 127"),
    ("timeout-range", [("drives.sdo_timeout", "2 min")], "drives.sdo_timeout", "a time with a unit"),
    ("consumer-not-after-master-hb", [("drives.drive_consumer_timeout", "100 ms")], "drives.drive_consumer_timeout",
     "longer than drives.master_heartbeat_period"),
    ("hb-timeout-not-after-period", [("drives.drive_heartbeat_timeout", "50 ms")], "drives.drive_heartbeat_timeout",
     "longer than drives.drive_heartbeat_period"),
    ("heartbeat-whole-ms", [("drives.drive_heartbeat_period", "50.5 ms")], "drives.drive_heartbeat_period",
     "whole number of milliseconds, <= 65535 ms"),
    ("timeout-above-60s", [("drives.boot_timeout", "61 s")], "drives.boot_timeout", "<= 60"),
    ("eds-missing", [("drives.units.eds", "nosuch.eds")], "drives.units.eds", "an existing EDS file"),
    ("counts-per-rev-integer", [("drives.units.counts_per_rev", 1.5)], "drives.units.counts_per_rev", "an integer"),
    ("gear-ratio-range", [("drives.units.gear_ratio", 0)], "drives.units.gear_ratio", "> 0"),
    ("zero-length-range", [("drives.units.zero_length", "20 m")], "drives.units.zero_length", "<= 10"),
    ("nodes-not-4", [("drives.nodes", BASE["drives"]["nodes"][:2])], "drives.nodes", "exactly 4 drives, in cable order"),
    ("node-order", [("drives.nodes[0].cable", "2")], "drives.nodes[0].cable", "cable '1' (drives are listed in cable order)"),
    ("node-direction", [("drives.nodes[1].direction", 2)], "drives.nodes[1].direction", "1 or -1"),
    ("node-id-range", [("drives.nodes[2].node_id", 0)], "drives.nodes[2].node_id", ">= 1"),
    ("node-ids-duplicate", [("drives.nodes[3].node_id", 1)], "drives.nodes[*].node_id", "4 distinct node ids"),
    ("node-id-is-master", [("drives.nodes[3].node_id", 100)], "drives.nodes[*].node_id", "none equal to drives.master_node_id"),
    ("node-units-not-mapping", [("drives.nodes[0].units", 2)], "drives.nodes[0].units", "a mapping of drives.units keys"),
    ("node-units-bad-value", [("drives.nodes[0].units", {"gear_ratio": -2})], "drives.nodes[0].units.gear_ratio", "> 0"),
    ("node-units-unknown", [("drives.nodes[0].units", {"colour": "red"})], "drives.nodes[0].units.colour", "unknown"),
    ("max-clients", [("daemon.max_clients", 0)], "daemon.max_clients", ">= 1"),
    ("max-message", [("daemon.max_message", 100)], "daemon.max_message", ">= 1024"),
    ("idle-timeout", [("daemon.idle_timeout", "0.5 s")], "daemon.idle_timeout", ">= 1"),
    ("socket-empty", [("daemon.socket", "")], "daemon.socket", "a non-empty string"),
    ("rate-range", [("control.rate", "5 kHz")], "control.rate", "<= 2000"),
    ("deadline-miss-limit", [("control.deadline_miss_limit", 0)], "control.deadline_miss_limit", ">= 1"),
    ("ros-rate-range", [("ros.rate", "600 Hz")], "ros.rate", "<= 500"),
    ("ros-diagnostics-rate", [("ros.diagnostics_rate", "60 Hz")], "ros.diagnostics_rate", "<= ros.rate (50 Hz)"),
    ("ros-domain-range", [("ros.domain_id", 233)], "ros.domain_id", "<= 232"),
    ("ros-mode", [("ros.mode", "dds")], "ros.mode", "rmw_zenoh, ros2dds"),
    ("ros-namespace", [("ros.namespace", "cdps")], "ros.namespace", "a ROS namespace"),
    ("ros-endpoint", [("ros.endpoints", ["tcp/127.0.0.1:70000"])], "ros.endpoints[0]", "port 1..65535"),
    ("ros-enabled", [("ros.enabled", "maybe")], "ros.enabled", "true or false"),
    ("max-stall-range", [("control.max_stall", "2 s")], "control.max_stall", "<= 1"),
    ("max-stall-two-periods", [("control.max_stall", "1 ms")], "control.max_stall", "at least two cycle periods (4 ms)"),
    ("command-queue", [("control.command_queue", 2000)], "control.command_queue", "<= 1024"),
    ("busy-wait-vs-period", [("control.rate", "1000 Hz"), ("control.status_rate", "50 Hz"), ("control.busy_wait", "1 ms")],
     "control.busy_wait", "shorter than the cycle period 1000 us"),
    ("status-rate-above-rate", [("control.status_rate", "600 Hz")], "control.status_rate", "<= 500"),
    ("fifo-priority", [("control.realtime.sched_fifo_priority", 100)], "control.realtime.sched_fifo_priority", "<= 99"),
    ("lock-memory-flag", [("control.realtime.lock_memory", "maybe")], "control.realtime.lock_memory", "true or false"),
    ("cpus-list", [("control.realtime.cpus", [-1])], "control.realtime.cpus", "CPU numbers (0..1023)"),
    ("wakeup-latency", [("control.realtime.cpu_wakeup_latency", "1 s")], "control.realtime.cpu_wakeup_latency",
     "<= 0.01 (SI), or off"),
    ("trajectory-velocity", [("trajectory.roll.velocity", "0 deg/s")], "trajectory.roll.velocity", "> 0"),
    ("stability-step-order", [("trajectory.stability_step", "5 ms")], "trajectory.stability_step", ">= trajectory.check_step"),
    ("auto-lift-flag", [("trajectory.auto_lift", 1)], "trajectory.auto_lift", "true or false"),
    ("pretension-timeout", [("interlocks.pretension_timeout", "700 s")], "interlocks.pretension_timeout", "<= 600"),
    ("pretension-max-trim", [("interlocks.pretension_max_trim", "6 cm")], "interlocks.pretension_max_trim", "<= 0.05"),
    ("tpdo-timeout-cycles", [("interlocks.tpdo_timeout_cycles", 0)], "interlocks.tpdo_timeout_cycles", ">= 1"),
    ("tension-samples-low", [("interlocks.tension_samples", 0)], "interlocks.tension_samples", ">= 1"),
    ("tension-samples-high", [("interlocks.tension_samples", 101)], "interlocks.tension_samples", "<= 100"),
    ("tension-samples-integer", [("interlocks.tension_samples", 2.5)], "interlocks.tension_samples", "integer"),
    ("fk-residual", [("interlocks.fk_residual", "2 cm")], "interlocks.fk_residual", "<= 0.01"),
    ("homing-file", [("homing.file", "homing.txt")], "homing.file", "'none', 'default'"),
    ("homing-trust", [("homing.trust_zero_length", "yes")], "homing.trust_zero_length", "true or false"),
    ("homing-speed", [("homing.speed", "100 mm/s")], "homing.speed", "<= 0.05"),
    ("homing-speed-unit", [("homing.speed", "2 mm")], "homing.speed", "mm/s"),
    ("homing-contact", [("homing.contact_tension", "0 N")], "homing.contact_tension", "> 0"),
    ("homing-tolerance", [("homing.tolerance", "20 N")], "homing.tolerance", "<= 10"),
    ("homing-sweep-tension", [("homing.sweep_tension", "-1 N")], "homing.sweep_tension", "> 0"),
    ("homing-sweep-speed", [("homing.sweep_speed", "0 mm/s")], "homing.sweep_speed", "> 0"),
    ("homing-settle", [("homing.settle", "120 s")], "homing.settle", "<= 60"),
    ("homing-max-travel", [("homing.max_travel", "2 m")], "homing.max_travel", "<= 1"),
    ("homing-timeout", [("homing.timeout", "0 s")], "homing.timeout", "> 0"),
    ("plausibility-warn", [("interlocks.plausibility_warn", "0 N")], "interlocks.plausibility_warn", "> 0"),
    ("plausibility-fault-unit", [("interlocks.plausibility_fault", "2 mm")], "interlocks.plausibility_fault",
     "a force with a unit"),
    ("plausibility-order", [("interlocks.plausibility_warn", "3 N"), ("interlocks.plausibility_fault", "1 N")],
     "interlocks.plausibility_fault", ">= interlocks.plausibility_warn"),
    ("ring-range", [("telemetry.ring", "2 h")], "telemetry.ring", "a time with a unit"),
    ("postmortem-longer-than-ring", [("telemetry.postmortem", "70 s")], "telemetry.postmortem", "<= 60"),
    ("postmortem-dir-form", [("telemetry.postmortem_dir", "")], "telemetry.postmortem_dir", "'default' (the state directory)"),
    ("postmortem-keep", [("telemetry.postmortem_keep", 1.5)], "telemetry.postmortem_keep", "[1, 10000]"),
    ("postmortem-format", [("telemetry.postmortem_format", "bag")], "telemetry.postmortem_format", "one of csv, mcap"),
    ("routing-length", [("calibration.routing_length", "-5 mm")], "calibration.routing_length", ">= 0"),
]


@pytest.mark.parametrize("edits,key,allowed", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_refusal_names_key_and_range(tmp_path, edits, key, allowed):
    e = _refusal(tmp_path, edits)
    assert e.key == key, str(e)
    assert allowed in str(e), str(e)
    assert f"'{key}'" in str(e)


def test_the_base_file_of_these_cases_loads(tmp_path):
    """The refusals above come from their edit, not from the way the file is written."""
    cfg = load_config(_file(tmp_path, []))
    assert cfg.drives.nodes[0].eds_path == EDS


# ---------------------------------------------------------------- YAML-level checks
def test_duplicate_key_names_key_and_both_lines(tmp_path):
    text = DEFAULT_CONFIG_PATH.read_text()
    lines = text.splitlines()
    i = next(n for n, line in enumerate(lines) if line.strip().startswith("max_tilt:"))
    lines.insert(i + 1, "  max_tilt: 40 deg")
    p = tmp_path / "joint.yaml"
    p.write_text("\n".join(lines).replace("eds: drive_cia402.eds", f"eds: {EDS}") + "\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == "limits.max_tilt"
    assert f"lines {i + 1} and {i + 2}" in str(e.value)
    assert "duplicate" in str(e.value)


def test_duplicate_key_inside_a_list_item(tmp_path):
    with pytest.raises(config_yaml.KeyProblem) as e:
        config_yaml.load_yaml("a:\n  - {x: 1, y: 2}\n  - {x: 1, x: 3}\n")
    assert e.value.key == "a[1].x" and "lines 3 and 3" in str(e.value)


@pytest.mark.parametrize("typo,known", [("max_tlt", "max_tilt"), ("tension_flor", "tension_floor")])
def test_misspelt_key_reported_before_missing(tmp_path, typo, known):
    tree = copy.deepcopy(BASE)
    tree["drives"]["units"]["eds"] = EDS
    tree["limits"][typo] = tree["limits"].pop(known)
    tree["joint"].pop("pretension")  # a missing key in an earlier section must not win
    p = tmp_path / "joint.yaml"
    p.write_text(yaml.safe_dump(tree))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == f"limits.{typo}"
    assert f"did you mean {known}?" in str(e.value)


def test_unknown_key_far_from_any_still_refused_with_hint_list(tmp_path):
    e = _refusal(tmp_path, [("interlocks.zzz", 1)])
    assert e.key == "interlocks.zzz" and "known keys:" in str(e)


def test_bare_off_means_off(tmp_path):
    """YAML 1.1 reads a bare `off` as false; the comments say `off`: both spellings work."""
    for spelling in ("off", '"off"'):
        p = _file(tmp_path, [])
        text = p.read_text().replace("cpu_wakeup_latency: 0 us", f"cpu_wakeup_latency: {spelling}")
        assert f"cpu_wakeup_latency: {spelling}" in text
        p.write_text(text)
        assert load_config(p).control.realtime.cpu_wakeup_latency_s is None
    assert load_config(_file(tmp_path, [])).control.realtime.cpu_wakeup_latency_s == 0.0


def test_known_keys_table_matches_what_the_readers_read():
    """config_yaml.KNOWN_KEYS (the misspelling check) equals the keys the section readers read
    on the full default file (plus the optional per-node units mapping)."""
    import controller.config as C
    read: dict[str, set] = {}
    orig = C._Section.raw

    def spy(self, k):
        read.setdefault(config_yaml._pattern(self.path), set()).add(k)
        return orig(self, k)

    tree = copy.deepcopy(BASE)
    tree["drives"]["nodes"][0]["units"] = {"gear_ratio": 2}
    C._Section.raw = spy
    try:
        C.parse_config(tree, base_dir=DEFAULT_CONFIG_PATH.parent)
    finally:
        C._Section.raw = orig
    read.setdefault("", set()).update(tree)  # root sections are read by has()/sub()
    assert {k: frozenset(v) for k, v in read.items()} == dict(config_yaml.KNOWN_KEYS)
