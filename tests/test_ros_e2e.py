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
import re
import statistics
import struct
import subprocess
import sys
import time

import pytest
import xxhash
from ros_known import KNOWN_HASHES
from ros_rig import ROOT, TS, Peer, decode, events, pretension, start_daemon, stop_process, wait_state, write_config

from controller.service.client import Client, CommandFailed
from controller.service.ros.transport import ATTACHMENT_BYTES, decode_attachment

TOL_RAD = math.radians(0.05)
JT = "trajectory_msgs/msg/JointTrajectory"
HASH = KNOWN_HASHES  # published literals (tests/ros_known.py), not rosbags' computation
JS_KEY = "0/cdps/joint_states/sensor_msgs::msg::dds_::JointState_/" + HASH["sensor_msgs/msg/JointState"]
JT_KEY = "0/cdps/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/" + HASH[JT]
STOP_KEY = "0/cdps/stop/std_msgs::msg::dds_::Empty_/" + HASH["std_msgs/msg/Empty"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("cdpsd-ros")
    sock, log = d / "cdpsd.sock", d / "cdpsd.log"
    p = start_daemon(sock, log, write_config(d), "--ros")
    peer = Peer(7447)
    # the issue's own subscription for joint_states; the other topics beside it
    for key in ("0/cdps/joint_states/**", "0/cdps/cable_states/**", "0/cdps/events/**", "0/diagnostics/**"):
        peer.subscribe(key)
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


def ready(sock) -> dict:
    """The joint pretensioned (READY): what the earlier tests leave; run alone (-k), done here."""
    st = Client(sock).call("status")
    return st if st["state"] == "READY" else pretension(sock)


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
    # the GID rmw_zenoh_cpp derives from the publisher's liveliness token as seen on the network
    # (liveliness_utils.cpp: XXH3-128 of the token, low 64 bits then high, little-endian)
    toks = [str(r.ok.key_expr) for r in peer.session.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
    mp = [t for t in toks if "/MP/" in t and "/%cdps%joint_states/" in t]
    assert len(mp) == 1, toks
    h = xxhash.xxh3_128(mp[0].encode()).intdigest()
    assert atts[0][2] == struct.pack("<QQ", h & (2**64 - 1), h >> 64)
    # the configured 50 Hz: the median period (robust to a loaded host's stalls) within 20 %;
    # the mean rate over the stamps' span never above it (a late period is dropped, not made up
    # in a burst) and at most 20 % below it (a shared host loses periods: 46 Hz seen at load 7)
    med = statistics.median(b - a for a, b in zip(stamps, stamps[1:]))
    mean_hz = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 0.016 <= med <= 0.024, f"median period {med * 1e3:.1f} ms; expected 20 ms (50 Hz)"
    assert 40.0 <= mean_hz <= 51.0, f"{mean_hz:.1f} Hz over the stamps; expected 50 Hz"
    assert len(msgs) >= 0.6 * 3.0 * 50
    # /diagnostics at ros.diagnostics_rate, default 1 Hz (ROS' diagnostic_updater period), not at ros.rate: 2..5 in 3 s
    assert 2 <= len(peer.taken("0/diagnostics/")) <= 5, len(peer.taken("0/diagnostics/"))


def test_the_bridge_is_its_own_process(rig):
    """cdpsd --ros runs the bridge as a child process (its own interpreter: it cannot take the
    loop's GIL or timing), a client of the socket API like cdpsctl."""
    m = re.search(r"ROS 2 bridge started \(pid (\d+)\)", rig["log"].read_text())
    assert m, rig["log"].read_text()[-2000:]
    pid = int(m.group(1))
    assert pid != rig["proc"].pid
    cmdline = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
    assert b"controller.service.ros.bridge" in cmdline and b"--socket" in cmdline
    stat = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    assert int(stat[1]) == rig["proc"].pid  # its parent: cdpsd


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
    # the simulated plant's own pose (its truth, not the controller's estimate) and cdpsctl's
    truth = Client(sock).call("sim_status")["pose"]
    st = cdpsctl_status(sock)
    assert abs(truth["roll_rad"] - math.radians(5.0)) < TOL_RAD, truth
    assert abs(truth["pitch_rad"]) < TOL_RAD and abs(truth["yaw_rad"]) < TOL_RAD, truth
    assert abs(st["pose_measured"]["roll_rad"] - math.radians(5.0)) < TOL_RAD
    js = latest_joint_state(peer)
    assert abs(js.position[0] - math.radians(5.0)) < TOL_RAD
    # cable_states: position = the planned cable length, effort = the measured tension
    cs = decode("sensor_msgs/msg/JointState", peer.taken("0/cdps/cable_states/")[-1][2])
    assert all(abs(a - b) < 1e-9 for a, b in zip(cs.position, st["lengths_planned_m"])), (list(cs.position), st)
    assert all(abs(a - b) < 0.5 for a, b in zip(cs.effort, st["tensions_measured_n"]))  # two reads, READY
    ev = events(peer, "0/cdps/events/")
    assert any(e["event"] == "move" and e["targets"] == {"roll_rad": pytest.approx(math.radians(5.0))} for e in ev)


def test_a_trajectory_of_two_points_visits_both_in_order(rig):
    ready(rig["sock"])
    sock, peer = rig["sock"], rig["peer"]
    p0, p1 = (math.radians(2.0), math.radians(3.0)), (math.radians(-2.0), 0.0)
    peer.clear()
    peer.put(JT_KEY, trajectory(["roll", "pitch"], [(list(p0), 1), (list(p1), 2)]))
    end = time.monotonic() + 20
    while time.monotonic() < end and sum(e["event"] == "move" for e in events(peer, "0/cdps/events/")) < 2:
        time.sleep(0.05)
    moves = [e for e in events(peer, "0/cdps/events/") if e["event"] == "move"]
    assert [e["point"] for e in moves] == [0, 1], events(peer, "0/cdps/events/")
    st = wait_state(sock, {"READY"}, 20)
    time.sleep(0.3)
    truth = Client(sock).call("sim_status")["pose"]
    assert abs(truth["roll_rad"] - p1[0]) < TOL_RAD and abs(truth["pitch_rad"] - p1[1]) < TOL_RAD, truth
    # the joint stopped at point 0 before going on: some joint_states sample sits on it
    js = [decode("sensor_msgs/msg/JointState", p).position for _, _, p, _ in peer.taken("0/cdps/joint_states/")]
    assert min(math.hypot(q[0] - p0[0], q[1] - p0[1]) for q in js) < TOL_RAD
    assert st["state"] == "READY"


def test_a_trajectory_while_another_clients_move_is_in_flight_is_refused(rig):
    """The ownership rule of `cdpsctl move`: another client's move in flight is not replaced."""
    ready(rig["sock"])
    sock, peer = rig["sock"], rig["peer"]
    target = math.radians(-6.0)
    with Client(sock) as c:
        c.call("move", {"roll_rad": target, "pitch_rad": 0.0, "speed": 0.2})
        peer.clear()
        peer.put(JT_KEY, trajectory(["roll"], [([math.radians(6.0)], 1)]))
        end = time.monotonic() + 10
        while time.monotonic() < end and not events(peer, "0/cdps/events/"):
            time.sleep(0.02)
        ev = events(peer, "0/cdps/events/")
        assert ev and ev[0]["event"] == "refused" and "in flight" in ev[0]["message"], ev
    wait_state(sock, {"READY"}, 30)
    time.sleep(0.3)
    assert abs(Client(sock).call("sim_status")["pose"]["roll_rad"] - target) < TOL_RAD


def test_diagnostics_carry_state_drives_and_cycle_statistics(rig):
    ready(rig["sock"])
    st = Client(rig["sock"]).call("status")
    rig["peer"].clear()  # a message published after READY (1 Hz, and on every state change)
    arr = decode("diagnostic_msgs/msg/DiagnosticArray", rig["peer"].wait_for("0/diagnostics/", 1, 5)[-1][2])
    by_name = {s.name: s for s in arr.status}
    ctl = by_name["cdps: controller"]
    vals = {kv.key: kv.value for kv in ctl.values}
    assert ctl.level == 0 and ctl.hardware_id == "cdps_wrist" and vals["state"] == st["state"] == "READY"
    assert {f"cycle.{k}" for k in ("rate_hz", "misses_total", "lateness_p99_s", "compute_p99_s")} <= set(vals)
    assert float(vals["cycle.rate_hz"]) == st["cycle"]["rate_hz"]
    assert vals["faults_recorded"] == str(len(st["faults"]))
    for d in st["drives"]:
        s = by_name[f"cdps: drive {d['node_id']}"]
        dv = {kv.key: kv.value for kv in s.values}
        assert s.hardware_id == f"cia402_node_{d['node_id']}" and dv["cia402_state"] == d["cia402_state"]
        assert s.level == 0 and s.message == d["cia402_state"]
    assert len([n for n in by_name if n.startswith("cdps: drive ")]) == 4
    assert by_name["cdps: ros bridge"].hardware_id == "cdps_ros_bridge"


def _diag_warnings(peer: Peer) -> list[str]:
    out = []
    for _, _, p, _ in peer.taken("0/diagnostics/"):
        for s in decode("diagnostic_msgs/msg/DiagnosticArray", p).status:
            if s.name == "cdps: ros bridge" and s.level == 1:
                out.append(s.message)
    return out


def test_infeasible_trajectory_is_refused_and_reported(rig):
    ready(rig["sock"])
    sock, peer = rig["sock"], rig["peer"]
    before = Client(sock).call("status")
    peer.clear()
    peer.put(JT_KEY, trajectory(["roll", "pitch"], [([math.radians(40.0), 0.0], 1)]))
    end = time.monotonic() + 10
    while time.monotonic() < end and not any(e["event"] == "refused" for e in events(peer, "0/cdps/events/")):
        time.sleep(0.05)
    refused = [e for e in events(peer, "0/cdps/events/") if e["event"] == "refused"]
    assert refused and "limits.max_tilt" in refused[0]["message"], refused
    end = time.monotonic() + 3  # published right after the event: it may still be on its way
    while time.monotonic() < end and not any("limits.max_tilt" in w for w in _diag_warnings(peer)):
        time.sleep(0.02)
    assert any("limits.max_tilt" in w for w in _diag_warnings(peer)), _diag_warnings(peer)
    after = Client(sock).call("status")
    assert after["state"] == "READY" and after["move"].get("id") == before["move"].get("id")
    assert abs(after["pose_planned"]["roll_rad"] - before["pose_planned"]["roll_rad"]) < 1e-9
    # the same refusal `cdpsctl move` gets for the same target (one rule, not a copy of it)
    with pytest.raises(CommandFailed) as e:
        Client(sock).call("move", {"roll_rad": math.radians(40.0), "pitch_rad": 0.0})
    assert refused[0]["code"] == e.value.code and refused[0]["message"] == f"points[0]: {e.value.message}"


@pytest.mark.parametrize("key,payload", [(JT_KEY, b""), (JT_KEY, b"\x00\x01\x00\x00garbage"), (JT_KEY, os.urandom(64)),
                                         (JT_KEY, b"\xff" * 200), (STOP_KEY, b"\x00\x01\x00\x00garbage")],
                         ids=["empty", "cdr-header-then-text", "random", "ff", "stop-key"])
def test_garbage_on_the_command_key_is_rejected_nothing_moves(rig, key, payload):
    sock, peer = rig["sock"], rig["peer"]
    before = Client(sock).call("status")
    peer.clear()
    peer.put(key, payload)
    end = time.monotonic() + 5
    while time.monotonic() < end and not events(peer, "0/cdps/events/"):
        time.sleep(0.02)
    ev = events(peer, "0/cdps/events/")
    assert ev and ev[0]["event"] == "refused" and ev[0]["field"] in ("payload", "joint_names", "points"), ev
    assert ev[0]["source"] == ("stop" if key == STOP_KEY else "joint_trajectory")
    # and a diagnostic: the bridge's status on /diagnostics turns WARN naming the refusal
    end = time.monotonic() + 3
    while time.monotonic() < end and not _diag_warnings(peer):
        time.sleep(0.02)
    assert any("refused" in w and ev[0]["message"][:40] in w for w in _diag_warnings(peer)), _diag_warnings(peer)
    time.sleep(0.3)
    after = Client(sock).call("status")
    assert after["state"] == before["state"] and after["move"].get("id") == before["move"].get("id")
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
    ready(rig["sock"])
    sock, peer = rig["sock"], rig["peer"]
    start = Client(sock).call("status")["pose_measured"]["roll_rad"]
    target = math.radians(12.0) if start < 0 else math.radians(-12.0)  # a move of 12 deg or more
    peer.clear()
    peer.put(JT_KEY, trajectory(["roll"], [([target], 3)]))
    wait_state(sock, {"MOVING"}, 10)
    time.sleep(0.2)
    peer.put(STOP_KEY, bytes(TS.serialize_cdr(TS.types["std_msgs/msg/Empty"](), "std_msgs/msg/Empty")))
    wait_state(sock, {"READY"}, 20)
    time.sleep(0.3)
    roll = Client(sock).call("sim_status")["pose"]["roll_rad"]
    assert abs(roll - target) > math.radians(1.0), "the stop must end the move before its target"
    assert abs(roll - start) > math.radians(0.1), "the move had started"
    assert any(e["event"] == "stopped" for e in events(peer, "0/cdps/events/"))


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


def test_a_postmortem_converts_to_mcap_that_reads_back(rig, tmp_path):
    """Last (it faults the daemon): a snapped cable's post-mortem, converted by `cdpsctl mcap`,
    reads back with mcap-ros2-support's decoder; its last joint state is the fault's pose."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    pm_dir = rig["log"].parent / "postmortem"
    before = set(pm_dir.glob("postmortem-*.csv")) if pm_dir.exists() else set()
    ready(rig["sock"])  # the cable must carry tension to snap
    with Client(rig["sock"]) as c:
        assert c.call("sim_inject", {"fault": "snap", "drive": 2})
    wait_state(rig["sock"], {"FAULT"}, 10)
    end = time.monotonic() + 15
    while time.monotonic() < end and not set(pm_dir.glob("postmortem-*.csv")) - before:
        time.sleep(0.1)
    (pm,) = set(pm_dir.glob("postmortem-*.csv")) - before
    time.sleep(0.5)  # the writer renames into place when complete; give a slow host its moment
    out = tmp_path / "pm.mcap"
    r = subprocess.run([sys.executable, "-m", "controller.cli.offline", "mcap", str(pm), "--out", str(out), "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["result"]["rows"]
    with open(out, "rb") as f:
        msgs = [(c.topic, m) for _, c, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    js = [m for t, m in msgs if t == "/cdps/joint_states"]
    cs = [m for t, m in msgs if t == "/cdps/cable_states"]
    assert len(js) == len(cs) == rows > 100 and list(js[-1].name) == ["roll", "pitch", "yaw", "lift"]
    assert min(m.effort[1] for m in cs[-50:]) < 1.0  # cable 2's measured tension fell: the snap
    with Client(rig["sock"]) as c:
        c.call("sim_clear", {})
