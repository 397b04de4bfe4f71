"""The bridge in this test's process (RosBridge) against a `cdpsd --sim` subprocess: it survives
the daemon restarting, reports the outage on /diagnostics, and the ros2dds key layout; plus
`cdpsd` without --ros listens on nothing. Loopback only, random free ports."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest
from ros_known import KNOWN_HASHES
from ros_rig import Peer, decode, events, free_port, start_daemon, stop_process, write_config

from controller.config import RosConfig
from controller.service.ros.bridge import RosBridge


def run_bridge(ros: RosConfig, sock):
    b = RosBridge(ros, sock).start()
    stop = threading.Event()
    th = threading.Thread(target=b.run, args=(stop,), daemon=True)
    th.start()

    def close():
        stop.set()
        th.join(5)
        b.close()
    return b, close


def controller_levels(peer: Peer) -> list[int]:
    out = []
    for _, _, p, _ in peer.taken("0/diagnostics/"):
        for s in decode("diagnostic_msgs/msg/DiagnosticArray", p).status:
            if s.name == "cdps: controller":
                out.append(int(s.level))
    return out


def test_bridge_survives_the_daemon_restarting(tmp_path):
    sock, log, cfgp = tmp_path / "cdpsd.sock", tmp_path / "cdpsd.log", write_config(tmp_path)
    port = free_port()
    p = start_daemon(sock, log, cfgp)
    b, close = run_bridge(RosConfig(endpoints=(f"tcp/127.0.0.1:{port}",)), sock)
    peer = Peer(port)
    try:
        peer.subscribe("0/cdps/joint_states/**")
        peer.subscribe("0/diagnostics/**")
        peer.wait_for("0/cdps/joint_states/", 10, timeout_s=20)
        assert stop_process(p) == 0
        peer.clear()
        end = time.monotonic() + 10
        while time.monotonic() < end and 3 not in controller_levels(peer):  # STALE: no daemon
            time.sleep(0.05)
        assert 3 in controller_levels(peer)
        n = len(peer.taken("0/cdps/joint_states/"))
        time.sleep(0.5)
        assert len(peer.taken("0/cdps/joint_states/")) <= n + 1, "no joint states without a daemon"
        p = start_daemon(sock, log, cfgp)
        peer.clear()
        got = peer.wait_for("0/cdps/joint_states/", 10, timeout_s=20)
        m = decode("sensor_msgs/msg/JointState", got[-1][2])
        assert list(m.name) == ["roll", "pitch", "yaw", "lift"] and abs(m.position[3] - 0.05) < 1e-3
        assert b.counters["status_errors"] > 0
    finally:
        peer.close()
        close()
        stop_process(p)


def test_ros2dds_layout_keys_tokens_and_refusal(tmp_path):
    sock, log, cfgp = tmp_path / "cdpsd.sock", tmp_path / "cdpsd.log", write_config(tmp_path)
    port = free_port()
    p = start_daemon(sock, log, cfgp)
    # rates other than the defaults: ros.rate sets the joint_states period, ros.diagnostics_rate /diagnostics'
    b, close = run_bridge(RosConfig(mode="ros2dds", endpoints=(f"tcp/127.0.0.1:{port}",), rate_hz=20.0,
                                    diagnostics_rate_hz=5.0), sock)
    peer = Peer(port)
    try:
        peer.subscribe("cdps/**")
        peer.subscribe("diagnostics")
        peer.wait_for("cdps/joint_states", 2, timeout_s=20)
        peer.clear()
        got = peer.wait_for("cdps/joint_states", 31, timeout_s=20)
        stamps = [(lambda t: t.sec + t.nanosec * 1e-9)(decode("sensor_msgs/msg/JointState", p).header.stamp)
                  for _, k, p, _ in got if k == "cdps/joint_states"]
        hz = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        assert 16.0 <= hz <= 20.5, f"{hz:.1f} Hz over the stamps; ros.rate is 20 Hz"
        diag = [(lambda t: t.sec + t.nanosec * 1e-9)(decode("diagnostic_msgs/msg/DiagnosticArray", p).header.stamp)
                for _, k, p, _ in peer.taken("diagnostics")]
        diag = [t for t in diag if stamps[0] <= t <= stamps[-1]]   # the same 1.5 s window, state unchanged
        assert len(diag) >= 5, f"{len(diag)} /diagnostics in 1.5 s; ros.diagnostics_rate is 5 Hz"
        dhz = (len(diag) - 1) / (diag[-1] - diag[0])
        assert 4.0 <= dhz <= 5.5, f"/diagnostics at {dhz:.1f} Hz ({len(diag)} in the window); ros.diagnostics_rate is 5 Hz"
        assert {k for _, k, _, _ in got} == {"cdps/joint_states"}   # no type, no hash in the key
        assert all(a is None for _, _, _, a in got)                  # no rmw attachment
        assert list(decode("sensor_msgs/msg/JointState", got[-1][2]).name) == ["roll", "pitch", "yaw", "lift"]
        toks = peer.tokens("@/*/@ros2_lv/**")   # what a zenoh-bridge-ros2dds 1.x subscribes to
        zid = b.transport.zid
        hjs, hjt = KNOWN_HASHES["sensor_msgs/msg/JointState"], KNOWN_HASHES["trajectory_msgs/msg/JointTrajectory"]
        assert (f"@/{zid}/@ros2_lv/MP/cdps\u00a7joint_states/sensor_msgs\u00a7msg\u00a7JointState/"
                f":1:0:0,10:typehash={hjs};") in toks, toks
        assert (f"@/{zid}/@ros2_lv/MS/cdps\u00a7joint_trajectory/trajectory_msgs\u00a7msg\u00a7JointTrajectory/"
                f":1:0:0,10:typehash={hjt};") in toks, toks
        assert not any("/NN/" in t for t in toks)
        assert not peer.tokens("@ros2_lv/**")  # nothing in rmw_zenoh's space in this mode
        peer.put("cdps/joint_trajectory", b"\x00\x01\x00\x00\x05")
        end = time.monotonic() + 5
        while time.monotonic() < end and not events(peer, "cdps/events"):
            time.sleep(0.02)
        ev = events(peer, "cdps/events")
        assert ev and ev[0]["event"] == "refused" and ev[0]["field"] == "payload"
    finally:
        peer.close()
        close()
        stop_process(p)


def inet_sockets(pid: int) -> list[str]:
    """The TCP/UDP (IPv4/IPv6) sockets held by process ``pid`` and its children, as
    '<proto> <local address> <state>' lines of /proc/net (none: no network endpoint at all)."""
    pids = [pid] + [int(c) for c in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    inodes = set()
    for q in pids:
        for fd in os.listdir(f"/proc/{q}/fd"):
            try:
                link = os.readlink(f"/proc/{q}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in open(f"/proc/net/{proto}").read().splitlines()[1:]:
            f = line.split()
            if f[9] in inodes:
                out.append(f"{proto} {f[1]} {f[3]}")
    return out


def test_no_network_listener_unless_enabled(tmp_path):
    port = free_port()
    sock, log = tmp_path / "cdpsd.sock", tmp_path / "cdpsd.log"
    cfgp = write_config(tmp_path, {"endpoints": [f"tcp/127.0.0.1:{port}"]})
    p = start_daemon(sock, log, cfgp)
    try:
        time.sleep(1.0)
        with socket.socket() as s, pytest.raises(ConnectionRefusedError):
            s.connect(("127.0.0.1", port))
        assert "ROS 2 bridge" not in log.read_text()
        assert inet_sockets(p.pid) == []  # no TCP or UDP socket at all, on any port
    finally:
        stop_process(p)
    # ros.enabled: true in the file starts the bridge without --ros
    cfgp = write_config(tmp_path, {"enabled": True, "endpoints": [f"tcp/127.0.0.1:{port}"]})
    p = start_daemon(sock, log, cfgp)
    try:
        end = time.monotonic() + 15
        while time.monotonic() < end:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                time.sleep(0.1)
        else:
            raise AssertionError("ros.enabled: true did not start the bridge:\n" + log.read_text()[-2000:])
        # the oracle of the check above sees the bridge's listener (state 0A = LISTEN), on loopback only
        listening = [x for x in inet_sockets(p.pid) if x.startswith("tcp") and x.endswith(" 0A")]
        assert listening == [f"tcp 0100007F:{port:04X} 0A"], inet_sockets(p.pid)
    finally:
        assert stop_process(p) == 0
