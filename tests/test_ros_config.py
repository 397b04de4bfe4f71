"""ros.* configuration (validated at load, errors name the key and the allowed range) and the
bridge's validation of JointTrajectory messages (pure)."""

from __future__ import annotations

import math

import pytest

from controller.config import ConfigError, RosConfig
from controller.service.ros.messages import CommandError, Messages, validate_trajectory


def test_defaults_are_off_and_loopback(cfg):
    assert cfg.ros == RosConfig(enabled=False, domain_id=0, namespace="/cdps", mode="rmw_zenoh",
                                endpoints=("tcp/127.0.0.1:7447",), connect=(), rate_hz=50.0)


def test_a_missing_ros_section_is_the_defaults(raw_config, parse):
    del raw_config["ros"]
    assert parse(raw_config).ros == RosConfig()


@pytest.mark.parametrize("key,value,needle", [
    ("rate", "0 Hz", "ros.rate"), ("rate", "501 Hz", "<= 500"), ("rate", 50, "ros.rate"),
    ("domain_id", -1, ">= 0"), ("domain_id", 233, "<= 232"), ("domain_id", 1.5, "an integer"),
    ("mode", "zenoh", "rmw_zenoh, ros2dds"), ("namespace", "cdps", "ros.namespace"),
    ("namespace", "/cdps/", "ros.namespace"), ("endpoints", [], "at least one"),
    ("endpoints", ["tcp/127.0.0.1:0"], "port 1..65535"), ("endpoints", ["http/x:80"], "ros.endpoints[0]"),
    ("connect", ["tcp/127.0.0.1"], "ros.connect[0]"), ("enabled", "yes", "true or false"),
    ("listen", [], "unknown"), ("diagnostics_rate", "0 Hz", "ros.diagnostics_rate"),
    ("diagnostics_rate", "60 Hz", "<= ros.rate (50 Hz)"), ("diagnostics_rate", 5, "ros.diagnostics_rate"),
])
def test_bad_values_name_the_key(raw_config, parse, key, value, needle):
    raw_config["ros"][key] = value
    with pytest.raises(ConfigError) as e:
        parse(raw_config)
    assert needle in str(e.value) and e.value.key.startswith("ros.")


def test_units_parse(raw_config, parse):
    raw_config["ros"].update(rate="0.1 kHz", domain_id=7, mode="ros2dds", namespace="/arm/wrist",
                             endpoints="tcp/[::1]:7448", connect=["tcp/127.0.0.1:7447"])
    r = parse(raw_config).ros
    assert (r.rate_hz, r.domain_id, r.mode, r.namespace, r.endpoints, r.connect) == \
        (100.0, 7, "ros2dds", "/arm/wrist", ("tcp/[::1]:7448",), ("tcp/127.0.0.1:7447",))
    assert r.diagnostics_rate_hz == 1.0                  # ROS' diagnostic_updater period by default
    raw_config["ros"].update(rate="0.5 Hz", diagnostics_rate="0.5 Hz")
    assert parse(raw_config).ros.diagnostics_rate_hz == 0.5  # = ros.rate: allowed
    del raw_config["ros"]["diagnostics_rate"]
    assert parse(raw_config).ros.diagnostics_rate_hz == 0.5  # the default never above ros.rate


M = Messages()


def test_trajectory_round_trip_through_cdr():
    data = M.build_trajectory(["yaw", "roll"], [([0.1, -0.05], 0.0), ([0.2, 0.0], 1.5)])
    pts = M.decode_trajectory(data)
    assert [p.targets for p in pts] == [{"yaw": 0.1, "roll": -0.05}, {"yaw": 0.2, "roll": 0.0}]
    assert [p.time_from_start_s for p in pts] == [0.0, 1.5]


@pytest.mark.parametrize("names,points,field", [
    ([], [([], 0)], "joint_names"),
    (["roll", "roll"], [([0, 0], 0)], "joint_names"),
    (["wrist"], [([0], 0)], "joint_names[0]"),
    (["roll"], [], "points"),
    (["roll"], [([0.0], 0)] * 65, "points"),
    (["roll", "lift"], [([0.0], 0)], "points[0].positions"),
    (["roll"], [([math.nan], 0)], "points[0].positions[0]"),
    (["roll"], [([0.1], 2.0), ([0.2], 1.0)], "points[1].time_from_start"),
])
def test_invalid_trajectories_are_refused_naming_the_field(names, points, field):
    with pytest.raises(CommandError) as e:
        validate_trajectory(names, points)
    assert e.value.field == field and field.split("[")[0] in e.value.message


def test_garbage_cdr_is_a_command_error():
    with pytest.raises(CommandError) as e:
        M.decode_trajectory(b"\x00\x01\x00\x00\xff\xff\xff\xff")
    assert e.value.code == "bad_payload"
