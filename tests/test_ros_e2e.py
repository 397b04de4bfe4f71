"""`cdpsd --sim --ros` end to end (three processes: cdpsd, the bridge it starts, and this test
as a plain Zenoh peer on tcp/127.0.0.1:7447, the default endpoint). The peer decodes what it
receives with rosbags' own CDR decoder and checks it against `cdpsctl status --json`.

Tests run in file order on one daemon: at rest (DISABLED), then pretension, moves by
JointTrajectory, refusals, garbage, stop.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import time

import pytest
from ros_rig import ROOT, TS, Peer, decode, events, pretension, start_daemon, stop_process, wait_state, write_config

from controller.service.client import Client
from controller.service.ros.transport import ATTACHMENT_BYTES, decode_attachment

TOL_RAD = math.radians(0.05)
JT = "trajectory_msgs/msg/JointTrajectory"
HASH = {t: TS.hash_rihs01(t) for t in ("sensor_msgs/msg/JointState", JT, "std_msgs/msg/Empty")}
JS_KEY = "0/cdps/joint_states/sensor_msgs::msg::dds_::JointState_/" + HASH["sensor_msgs/msg/JointState"]
JT_KEY = "0/cdps/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/" + HASH[JT]
STOP_KEY = "0/cdps/stop/std_msgs::msg::dds_::Empty_/" + HASH["std_msgs/msg/Empty"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("cdpsd-ros")
    sock, log = d / "cdpsd.sock", d / "cdpsd.log"
    p = start_daemon(sock, log, write_config(d), "--ros")
    peer = Peer(7447)
    peer.subscribe("0/cdps/**")
    peer.subscribe("0/diagnostics/**")
    try:
        peer.wait_for("0/cdps/joint_states/", 5, timeout_s=20)
        yield {"sock": sock, "log": log, "proc": p, "peer": peer}
    finally:
        peer.close()
        rc = stop_process(p)
        assert rc == 0, log.read_text()[-3000:]
        assert "ROS 2 bridge stopped" in log.read_text()


def trajectory(names, points) -> bytes:
    """A JointTrajectory built with rosbags' message classes (not the bridge's builder)."""
    t = TS.types
    P, D, H, T = (t["trajectory_msgs/msg/JointTrajectoryPoint"], t["builtin_interfaces/msg/Duration"],
                  t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"])
    import numpy as np
    e = np.array([], dtype=np.float64)
    pts = [P(positions=np.array(pos, dtype=np.float64), velocities=e, accelerations=e, effort=e,
             time_from_start=D(sec=int(s), nanosec=0)) for pos, s in points]
    msg = t[JT](header=H(stamp=T(sec=0, nanosec=0), frame_id=""), joint_names=list(names), points=pts)
    return bytes(TS.serialize_cdr(msg, JT))


def cdpsctl_status(sock) -> dict:
    env = dict(os.environ, CDPS_SOCKET=str(sock))
    out = subprocess.run([sys.executable, "-m", "controller.cli.offline", "status", "--json"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def latest_joint_state(peer: Peer):
    return decode("sensor_msgs/msg/JointState", peer.taken("0/cdps/joint_states/")[-1][2])


def test_joint_states_names_key_attachment_stamps_and_rate(rig):
    peer = rig["peer"]
    peer.clear()
    time.sleep(3.0)
    got = peer.taken("0/cdps/joint_states/")
    assert got and {k for _, k, _, _ in got} == {JS_KEY}
    msgs = [decode("sensor_msgs/msg/JointState", p) for _, _, p, _ in got]
    assert all(list(m.name) == ["roll", "pitch", "yaw", "lift"] for m in msgs)
    assert all(len(m.position) == 4 and len(m.velocity) == 4 for m in msgs)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "stamps must increase"
    assert all(abs(s - rx) < 1.0 for s, (rx, _, _, _) in zip(stamps, got)), "stamps are wall-clock times"
    # rmw_zenoh's attachment: 33 bytes, sequence numbers consecutive, source timestamp = the stamp
    atts = [decode_attachment(a) for _, _, _, a in got]
    assert all(len(a) == ATTACHMENT_BYTES for _, _, _, a in got)
    seqs = [s for s, _, _ in atts]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert len({g for _, _, g in atts}) == 1
    # the configured 50 Hz: the median period (robust to a loaded host's stalls) within 20 %
    med = statistics.median(b - a for a, b in zip(stamps, stamps[1:]))
    assert 0.016 <= med <= 0.024, f"median period {med * 1e3:.1f} ms; expected 20 ms (50 Hz)"
    assert len(msgs) >= 0.6 * 3.0 * 50


def test_positions_equal_cdpsctl_status(rig):
    st = cdpsctl_status(rig["sock"])
    m = latest_joint_state(rig["peer"])
    pm = st["pose_measured"]
    want = [pm["roll_rad"], pm["pitch_rad"], pm["yaw_rad"], pm["lift_m"]]
    assert st["state"] == "DISABLED"  # at rest: the two reads see the same pose
    assert all(abs(a - b) < 1e-6 for a, b in zip(m.position, want)), (list(m.position), want)
    cs = decode("sensor_msgs/msg/JointState", rig["peer"].taken("0/cdps/cable_states/")[-1][2])
    assert list(cs.name) == ["cable_1", "cable_2", "cable_3", "cable_4"]
    assert all(abs(a - b) < 1e-6 for a, b in zip(cs.effort, st["tensions_measured_n"]))


def test_liveliness_tokens_make_the_node_and_topics_discoverable(rig):
    toks = rig["peer"].tokens("@ros2_lv/0/**")
    nodes = [t for t in toks if "/NN/" in t]
    assert len(nodes) == 1 and nodes[0].endswith("/NN/%/%cdps/cdps_bridge")
    assert any("/MP/%/%cdps/cdps_bridge/%cdps%joint_states/sensor_msgs::msg::dds_::JointState_/"
               + HASH["sensor_msgs/msg/JointState"] in t for t in toks)
    assert any("/MS/%/%cdps/cdps_bridge/%cdps%joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/"
               in t for t in toks)
    assert any("%diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/" in t for t in toks)


def test_trajectory_one_point_roll_5deg_moves_the_joint_there(rig):
    sock, peer = rig["sock"], rig["peer"]
    st = pretension(sock)
    assert st["state"] == "READY"
    peer.clear()
    peer.put(JT_KEY, trajectory(["roll"], [([math.radians(5.0)], 1)]))
    wait_state(sock, {"MOVING"}, 10)
    st = wait_state(sock, {"READY"}, 20)
    # planned velocity during the move: positive roll rate within trajectory.roll.velocity (30 deg/s)
    vroll = [decode("sensor_msgs/msg/JointState", p).velocity[0] for _, _, p, _ in peer.taken("0/cdps/joint_states/")]
    assert max(vroll) > math.radians(1.0) and max(vroll) <= math.radians(30.0) * 1.001 and min(vroll) > -1e-6
    time.sleep(0.3)
    st = Client(sock).call("status")
    assert abs(st["pose_measured"]["roll_rad"] - math.radians(5.0)) < TOL_RAD
    js = latest_joint_state(peer)
    assert abs(js.position[0] - math.radians(5.0)) < TOL_RAD
    ev = events(peer, "0/cdps/events/")
    assert any(e["event"] == "move" and e["targets"] == {"roll_rad": pytest.approx(math.radians(5.0))} for e in ev)


def _diag_warnings(peer: Peer) -> list[str]:
    out = []
    for _, _, p, _ in peer.taken("0/diagnostics/"):
        for s in decode("diagnostic_msgs/msg/DiagnosticArray", p).status:
            if s.name == "cdps: ros bridge" and s.level == 1:
                out.append(s.message)
    return out


def test_infeasible_trajectory_is_refused_and_reported(rig):
    sock, peer = rig["sock"], rig["peer"]
    before = Client(sock).call("status")
    peer.clear()
    peer.put(JT_KEY, trajectory(["roll", "pitch"], [([math.radians(40.0), 0.0], 1)]))
    end = time.monotonic() + 10
    while time.monotonic() < end and not any(e["event"] == "refused" for e in events(peer, "0/cdps/events/")):
        time.sleep(0.05)
    refused = [e for e in events(peer, "0/cdps/events/") if e["event"] == "refused"]
    assert refused and "limits.max_tilt" in refused[0]["message"], refused
    assert any("limits.max_tilt" in w for w in _diag_warnings(peer))
    after = Client(sock).call("status")
    assert after["state"] == "READY" and after["move"].get("id") == before["move"].get("id")
    assert abs(after["pose_planned"]["roll_rad"] - before["pose_planned"]["roll_rad"]) < 1e-9


@pytest.mark.parametrize("payload", [b"", b"\x00\x01\x00\x00garbage", os.urandom(64), b"\xff" * 200])
def test_garbage_on_the_command_key_is_rejected_nothing_moves(rig, payload):
    sock, peer = rig["sock"], rig["peer"]
    before = Client(sock).call("status")
    peer.clear()
    peer.put(JT_KEY, payload)
    end = time.monotonic() + 5
    while time.monotonic() < end and not events(peer, "0/cdps/events/"):
        time.sleep(0.02)
    ev = events(peer, "0/cdps/events/")
    assert ev and ev[0]["event"] == "refused" and ev[0]["field"] in ("payload", "joint_names", "points"), ev
    time.sleep(0.3)
    after = Client(sock).call("status")
    assert after["state"] == "READY" and after["move"].get("id") == before["move"].get("id")
    assert after["pose_planned"] == before["pose_planned"]


def test_wrong_type_on_the_command_name_is_rejected(rig):
    peer = rig["peer"]
    peer.clear()
    peer.put("0/cdps/joint_trajectory/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
             bytes(TS.serialize_cdr(TS.types["std_msgs/msg/String"](data="roll 5"), "std_msgs/msg/String")))
    time.sleep(1.0)
    ev = events(peer, "0/cdps/events/")
    assert ev and ev[0]["code"] == "wrong_type" and JT in ev[0]["message"]


def test_unknown_joint_name_is_refused_naming_it(rig):
    peer = rig["peer"]
    peer.clear()
    peer.put(JT_KEY, trajectory(["elbow"], [([0.1], 1)]))
    time.sleep(1.0)
    ev = events(peer, "0/cdps/events/")
    assert ev and ev[0]["field"] == "joint_names[0]" and "elbow" in ev[0]["message"]


def test_stop_ends_a_move_early(rig):
    sock, peer = rig["sock"], rig["peer"]
    peer.put(JT_KEY, trajectory(["roll"], [([math.radians(-12.0)], 3)]))
    wait_state(sock, {"MOVING"}, 10)
    time.sleep(0.2)
    peer.put(STOP_KEY, bytes(TS.serialize_cdr(TS.types["std_msgs/msg/Empty"](), "std_msgs/msg/Empty")))
    st = wait_state(sock, {"READY"}, 20)
    assert st["pose_measured"]["roll_rad"] > math.radians(-11.0), "the stop must end the move before its target"


def test_a_subscriber_vanishing_does_not_stop_the_bridge(rig):
    from ros_rig import Peer as P2
    other = P2(7447)
    other.subscribe("0/cdps/joint_states/**")
    other.wait_for("0/cdps/joint_states/", 3, timeout_s=10)
    other.close()
    peer = rig["peer"]
    peer.clear()
    peer.wait_for("0/cdps/joint_states/", 25, timeout_s=10)


def test_record_format_mcap_reads_back_and_plots(rig, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out, png = tmp_path / "move.mcap", tmp_path / "move.png"
    env = dict(os.environ, CDPS_SOCKET=str(rig["sock"]))
    r = subprocess.run([sys.executable, "-m", "controller.cli.offline", "record", "--seconds", "1", "--format", "mcap",
                        str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    st = Client(rig["sock"]).call("status")
    with open(out, "rb") as f:
        msgs = [(c.topic, m) for _, c, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    js = [m for t, m in msgs if t == "/cdps/joint_states"]
    assert 400 <= len(js) <= 520  # 1 s of the 500 Hz loop
    assert list(js[-1].name) == ["roll", "pitch", "yaw", "lift"]
    assert abs(js[-1].position[0] - st["pose_measured"]["roll_rad"]) < math.radians(0.05)
    r = subprocess.run([sys.executable, "-m", "controller.cli.offline", "plot", str(out), "--out", str(png)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 10_000
