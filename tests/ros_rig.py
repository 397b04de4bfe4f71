"""Helpers of the ROS 2 bridge tests: a `cdpsd --sim` subprocess (optionally `--ros`), and a
plain Zenoh peer on loopback that decodes what the bridge publishes with rosbags.

Only 127.0.0.1 is ever used; every wait is bounded.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml
import zenoh
from rosbags.typesys import Stores, get_typestore

from controller.service.client import Client, CommandFailed, DaemonNotRunning

ROOT = Path(__file__).resolve().parent.parent
TS = get_typestore(Stores.ROS2_JAZZY)   # the decoder side: rosbags, independent of the bridge's objects


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_config(directory: Path, ros: dict | None = None) -> Path:
    """config/joint.yaml with absolute paths, post-mortems in ``directory``, a tolerant
    deadline-miss limit and stall bound (a loaded CI host's 20-30 ms hiccups must not fault the
    bridge tests: they exercise the bridge, not the loop's timing) and ``ros`` merged."""
    data = yaml.safe_load((ROOT / "config" / "joint.yaml").read_text())
    data["drives"]["units"]["eds"] = str(ROOT / "config" / data["drives"]["units"]["eds"])
    data["telemetry"]["postmortem_dir"] = str(directory / "postmortem")
    data["control"]["deadline_miss_limit"] = 50
    data["control"]["max_stall"] = "150 ms"
    data["ros"].update(ros or {})
    path = directory / "joint-ros.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def start_daemon(sock: Path, log: Path, config: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("CDPS_SOCKET", None)
    f = open(log, "ab")
    p = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--socket", str(sock),
                          "--config", str(config), *extra], stdout=f, stderr=f, cwd=ROOT, env=env)
    f.close()
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline:
        if p.poll() is not None:
            raise AssertionError(f"cdpsd exited {p.returncode} during start-up:\n{log.read_text()[-3000:]}")
        try:
            with Client(sock, timeout_s=2) as c:
                st = c.call("status")
                if st["state"] == "FAULT" or (st["state"] == "DISABLED" and st["pose_measured"]):
                    return p
        except (DaemonNotRunning, CommandFailed, OSError, Exception):
            pass
        time.sleep(0.1)
    p.kill()
    raise AssertionError(f"cdpsd did not come up:\n{log.read_text()[-3000:]}")


def stop_process(p: subprocess.Popen, timeout_s: float = 15.0) -> int:
    if p.poll() is None:
        p.terminate()
    try:
        return p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.wait(5)


def pretension(sock: Path) -> dict:
    with Client(sock, timeout_s=90) as c:
        c.call("pretension", timeout_s=90)
        return c.call("status")


class Peer:
    """A plain Zenoh peer dialling the bridge on loopback; collects samples per key."""

    def __init__(self, port: int):
        cfg = zenoh.Config()
        cfg.insert_json5("mode", json.dumps("peer"))
        cfg.insert_json5("listen/endpoints", "[]")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(cfg)
        self.lock = threading.Lock()
        self.samples: list[tuple[float, str, bytes, bytes | None]] = []
        self._subs = []

    def subscribe(self, key: str) -> None:
        def cb(s: zenoh.Sample) -> None:
            att = s.attachment.to_bytes() if s.attachment is not None else None
            with self.lock:
                self.samples.append((time.time(), str(s.key_expr), s.payload.to_bytes(), att))
        self._subs.append(self.session.declare_subscriber(key, cb))

    def clear(self) -> None:
        with self.lock:
            self.samples.clear()

    def taken(self, prefix: str) -> list[tuple[float, str, bytes, bytes | None]]:
        with self.lock:
            return [s for s in self.samples if s[1].startswith(prefix)]

    def wait_for(self, prefix: str, n: int, timeout_s: float = 10.0) -> list:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            got = self.taken(prefix)
            if len(got) >= n:
                return got
            time.sleep(0.02)
        raise AssertionError(f"{len(self.taken(prefix))} samples on {prefix!r} within {timeout_s} s; wanted {n}")

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def tokens(self, key: str = "@ros2_lv/**", timeout_s: float = 3.0) -> list[str]:
        out = []
        for r in self.session.liveliness().get(key, timeout=timeout_s):
            if r.ok is not None:
                out.append(str(r.ok.key_expr))
        return out

    def close(self) -> None:
        self.session.close()


def decode(ros_type: str, payload: bytes):
    return TS.deserialize_cdr(payload, ros_type)


def events(peer: Peer, ns_key_prefix: str) -> list[dict]:
    return [json.loads(decode("std_msgs/msg/String", p).data) for _, _, p, _ in peer.taken(ns_key_prefix)]


def wait_state(sock: Path, states: set[str], timeout_s: float = 20.0) -> dict:
    end = time.monotonic() + timeout_s
    with Client(sock, timeout_s=5) as c:
        while time.monotonic() < end:
            st = c.call("status")
            if st["state"] in states:
                return st
            time.sleep(0.05)
    raise AssertionError(f"state not in {states} within {timeout_s} s: {st['state']}")
