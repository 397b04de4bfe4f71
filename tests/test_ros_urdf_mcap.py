"""The URDF (parsed by yourdfpy, an independent parser; limits equal to the configuration;
forward kinematics against docs/model.md's closed form) and MCAP recordings (read back with the
mcap library and mcap-ros2-support's ROS 2 decoder, not with our own reader)."""

from __future__ import annotations

import math
import subprocess
import sys
from array import array

import numpy as np
import pytest
import yourdfpy
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from ros_rig import ROOT

from controller.cli.plots import plot_recording
from controller.runtime.telemetry import COLUMNS, Snapshot, write_csv
from controller.service.ros.mcap_io import McapError, csv_to_mcap, field_name, read_mcap
from controller.service.ros.messages import JOINT_NAMES
from controller.service.ros.urdf import urdf_xml


@pytest.fixture(scope="module")
def robot(tmp_path_factory, cfg):
    path = tmp_path_factory.mktemp("urdf") / "cdps_wrist.urdf"
    out = subprocess.run([sys.executable, "-m", "controller.cli.offline", "urdf"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == urdf_xml(cfg)
    path.write_text(out.stdout)
    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


def test_urdf_joints_and_limits_equal_the_configuration(robot, cfg):
    lim, tr = cfg.limits, cfg.trajectory
    assert robot.actuated_joint_names == ["roll", "pitch", "lift", "yaw"]
    assert set(robot.actuated_joint_names) == set(JOINT_NAMES)  # those of joint_states: RViz moves them
    j = robot.joint_map
    assert (j["roll"].type, j["pitch"].type, j["yaw"].type, j["lift"].type) == \
        ("revolute", "revolute", "revolute", "prismatic")
    assert list(j["roll"].axis) == [1, 0, 0] and list(j["pitch"].axis) == [0, 1, 0]
    assert list(j["yaw"].axis) == [0, 0, 1] and list(j["lift"].axis) == [0, 0, 1]
    for name in ("roll", "pitch"):
        assert j[name].limit.lower == pytest.approx(-lim.max_tilt_rad, abs=1e-9)
        assert j[name].limit.upper == pytest.approx(lim.max_tilt_rad, abs=1e-9)
    assert (j["yaw"].limit.lower, j["yaw"].limit.upper) == pytest.approx((lim.yaw_min_rad, lim.yaw_max_rad), abs=1e-9)
    assert (j["lift"].limit.lower, j["lift"].limit.upper) == pytest.approx((lim.lift_min_m, lim.lift_max_m), abs=1e-12)
    assert j["roll"].limit.velocity == pytest.approx(tr.roll.velocity, rel=1e-8)
    assert j["lift"].limit.velocity == pytest.approx(tr.lift.velocity, rel=1e-8)
    assert robot.link_map["upper_platform"].inertial.mass == pytest.approx(cfg.joint.platform_mass_kg)


def test_urdf_forward_kinematics_matches_model_closed_form(robot, cfg):
    a, d2, q, p, d1 = math.radians(5.0), cfg.joint.home_lift_m, cfg.joint.q_m, cfg.joint.p_m, cfg.joint.d1_m
    robot.update_cfg({"roll": a, "pitch": 0.0, "lift": d2, "yaw": 0.0})
    q2 = robot.get_transform("hole_Q2", "base_link")[:3, 3]
    # docs/model.md: o = d2 n, n = Rx(roll) e_z; Q2 = o + R (q, 0, 0)
    assert np.allclose(q2, [q, -d2 * math.sin(a), d2 * math.cos(a)], atol=1e-12)
    assert np.allclose(robot.get_transform("hole_P1", "base_link")[:3, 3], [0.0, -p, -d1], atol=1e-12)


def _csv(path, rows=50):
    data = []
    for k, (name, _) in enumerate(COLUMNS):
        if name == "t_s":
            data.append(array("d", [100.0 + 0.002 * i for i in range(rows)]))
        else:
            data.append(array("d", [k + 0.001 * i for i in range(rows)]))
    write_csv(str(path), Snapshot(data), title="recording")
    return data


def test_mcap_reads_back_with_the_ros2_decoder(tmp_path):
    src, out = tmp_path / "rec.csv", tmp_path / "rec.mcap"
    data = _csv(src)
    assert csv_to_mcap(str(src), str(out)) == 50
    names = [n for n, _ in COLUMNS]
    seen: dict[str, list] = {}
    with open(out, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == "ros2"
        for schema, channel, message, msg in r.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            seen.setdefault(channel.topic, []).append((schema.name, message.log_time, msg))
    assert set(seen) == {"/cdps/joint_states", "/cdps/cable_states", "/cdps/telemetry"}
    js = seen["/cdps/joint_states"]
    assert len(js) == 50 and js[0][0] == "sensor_msgs/msg/JointState"
    assert list(js[7][2].name) == ["roll", "pitch", "yaw", "lift"]
    assert list(js[7][2].position) == [data[names.index(f"measured_{a}")][7]
                                       for a in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")]
    cs = seen["/cdps/cable_states"][3][2]
    assert list(cs.effort) == [data[names.index(f"tension_meas_{k}_N")][3] for k in (1, 2, 3, 4)]
    tm = seen["/cdps/telemetry"][9][2]
    assert all(getattr(tm, field_name(n)) == data[i][9] for i, n in enumerate(names))
    times = [t for _, t, _ in js]
    assert all(b - a == pytest.approx(2_000_000, abs=2) for a, b in zip(times, times[1:]))


def test_read_mcap_round_trip_and_plot(tmp_path):
    src, out, png = tmp_path / "rec.csv", tmp_path / "rec.mcap", tmp_path / "rec.png"
    data = _csv(src, rows=20)
    csv_to_mcap(str(src), str(out))
    meta, cols = read_mcap(str(out))
    for i, (n, _) in enumerate(COLUMNS):
        assert cols[n] == list(data[i])
    info = plot_recording(str(out), str(png))
    assert info["rows"] == 20 and png.stat().st_size > 10_000


def test_not_an_mcap_is_refused_naming_the_file(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    with pytest.raises(McapError, match="bad.mcap"):
        read_mcap(str(bad))
    out = subprocess.run([sys.executable, "-m", "controller.cli.offline", "mcap", str(tmp_path / "none.csv"), "--out",
                          str(tmp_path / "x.mcap")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no such file" in out.stderr
