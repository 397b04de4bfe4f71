"""The issue's "Done when" of the ROS 2 bridge, measured by hand: `cdpsd --sim --ros` and a plain
Zenoh peer on tcp/127.0.0.1:<port> (default 7447) subscribing to `<domain>/cdps/joint_states/**`.

Prints the key, the names, the rate over N seconds (message count and stamps), the stamp spacing
(median, min, max, standard deviation), the stamp-to-arrival lag, whether the rmw_zenoh
attachment's sequence numbers are consecutive; then pretensions the joint, publishes a
JointTrajectory with one point at roll 5 deg on the trajectory key and reports the landing error
by the simulator's own pose (`sim_status`) and by the controller's (`status`). --json prints one
line. The decoding is rosbags' (its CDR and ROS 2 Jazzy definitions), the published types'
hashes are rosbags' too (tests/test_ros_keys.py pins them to the published literals).
Usage: tools/ros_check [--seconds 5] [--port 7447] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
import zenoh
from rosbags.typesys import Stores, get_typestore

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from controller.service.client import Client  # noqa: E402
from controller.service.ros.transport import decode_attachment  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
JS, JT = "sensor_msgs/msg/JointState", "trajectory_msgs/msg/JointTrajectory"


def _config(d: Path, port: int) -> Path:
    data = yaml.safe_load((ROOT / "config" / "joint.yaml").read_text())
    data["drives"]["units"]["eds"] = str(ROOT / "config" / data["drives"]["units"]["eds"])
    data["telemetry"]["postmortem_dir"] = str(d / "postmortem")
    data["control"]["deadline_miss_limit"] = 50      # a shared host's late cycles are not the subject
    data["control"]["max_stall"] = "150 ms"
    data["ros"]["endpoints"] = [f"tcp/127.0.0.1:{port}"]
    p = d / "joint.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _wait(sock: Path, states: set[str], timeout_s: float) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with Client(sock, timeout_s=2) as c:
                st = c.call("status")
            if st["state"] in states:
                return st
        except Exception:
            pass
        time.sleep(0.05)
    raise SystemExit(f"cdpsd: state not in {sorted(states)} within {timeout_s:g} s")


def _trajectory_roll(roll_rad: float) -> bytes:
    t = TS.types
    e = np.array([], dtype=np.float64)
    pt = t["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=np.array([roll_rad]), velocities=e, accelerations=e, effort=e,
        time_from_start=t["builtin_interfaces/msg/Duration"](sec=1, nanosec=0))
    hdr = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    return bytes(TS.serialize_cdr(t[JT](header=hdr, joint_names=["roll"], points=[pt]), JT))


def measure(seconds: float, port: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="ros-check-") as tmp:
        d = Path(tmp)
        cfg, sock, log = _config(d, port), d / "cdpsd.sock", d / "cdpsd.log"
        with open(log, "wb") as f:
            p = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--ros", "--socket", str(sock),
                                  "--config", str(cfg)], stdout=f, stderr=f, cwd=ROOT)
        session = None
        try:
            _wait(sock, {"DISABLED"}, 40)
            zc = zenoh.Config()
            zc.insert_json5("mode", '"peer"')
            zc.insert_json5("listen/endpoints", "[]")
            zc.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
            zc.insert_json5("scouting/multicast/enabled", "false")
            session = zenoh.open(zc)
            lock, got = threading.Lock(), []

            def cb(s: zenoh.Sample) -> None:
                att = s.attachment.to_bytes() if s.attachment is not None else None
                with lock:
                    got.append((time.time(), str(s.key_expr), s.payload.to_bytes(), att))
            sub = session.declare_subscriber("0/cdps/joint_states/**", cb)  # noqa: F841 (kept alive)
            time.sleep(2.0)                      # discovery and the first samples
            with lock:
                got.clear()
            time.sleep(seconds)
            with lock:
                window = list(got)
            if len(window) < 3:
                raise SystemExit(f"{len(window)} joint_states samples in {seconds:g} s:\n{log.read_text()[-2000:]}")
            msgs = [TS.deserialize_cdr(b, JS) for _, _, b, _ in window]
            stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]
            dt = [b - a for a, b in zip(stamps, stamps[1:])]
            seqs = [decode_attachment(a)[0] for _, _, _, a in window if a is not None]
            out = {
                "keys": sorted({k for _, k, _, _ in window}),
                "names": sorted({",".join(m.name) for m in msgs}),
                "samples": len(msgs), "window_s": seconds,
                "rate_hz": len(msgs) / seconds, "rate_from_stamps_hz": (len(stamps) - 1) / (stamps[-1] - stamps[0]),
                "stamp_spacing_median_ms": statistics.median(dt) * 1e3, "stamp_spacing_min_ms": min(dt) * 1e3,
                "stamp_spacing_max_ms": max(dt) * 1e3, "stamp_spacing_sd_ms": statistics.pstdev(dt) * 1e3,
                "stamp_to_arrival_median_ms": statistics.median(r - s for (r, _, _, _), s in zip(window, stamps)) * 1e3,
                "attachments": len(seqs), "sequence_consecutive": seqs == list(range(seqs[0], seqs[0] + len(seqs))),
            }
            with Client(sock, timeout_s=90) as c:
                c.call("pretension", timeout_s=90)
            target = math.radians(5.0)
            key = ("0/cdps/joint_trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/" + TS.hash_rihs01(JT))
            session.put(key, _trajectory_roll(target))
            _wait(sock, {"MOVING"}, 10)
            st = _wait(sock, {"READY"}, 20)
            time.sleep(0.5)
            with Client(sock) as c:
                truth, st = c.call("sim_status")["pose"], c.call("status")
            out.update({"landing_error_truth_deg": math.degrees(truth["roll_rad"] - target),
                        "landing_error_status_deg": math.degrees(st["pose_measured"]["roll_rad"] - target),
                        "truth_pitch_deg": math.degrees(truth["pitch_rad"]),
                        "truth_yaw_deg": math.degrees(truth["yaw_rad"])})
            return out
        finally:
            if session is not None:
                session.close()
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/ros_check", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="measuring window (s)")
    ap.add_argument("--port", type=int, default=7447, help="the bridge's loopback Zenoh port")
    ap.add_argument("--json", action="store_true", help="one JSON line")
    a = ap.parse_args(argv)
    r = measure(a.seconds, a.port)
    if a.json:
        print(json.dumps(r))
        return 0
    print(f"key: {', '.join(r['keys'])}\nnames: {'; '.join(r['names'])}")
    print(f"{r['samples']} samples in {r['window_s']:g} s: {r['rate_hz']:.2f} Hz "
          f"({r['rate_from_stamps_hz']:.2f} Hz over the stamps)")
    print(f"stamp spacing: median {r['stamp_spacing_median_ms']:.2f} ms, min {r['stamp_spacing_min_ms']:.2f}, "
          f"max {r['stamp_spacing_max_ms']:.2f}, sd {r['stamp_spacing_sd_ms']:.2f} ms; stamp to arrival "
          f"{r['stamp_to_arrival_median_ms']:.2f} ms (median)")
    print(f"attachments: {r['attachments']}, sequence numbers consecutive: {r['sequence_consecutive']}")
    print(f"roll 5 deg landing error: {r['landing_error_truth_deg']:+.4f} deg (simulator's own pose), "
          f"{r['landing_error_status_deg']:+.4f} deg (cdpsd status); pitch {r['truth_pitch_deg']:+.2e} deg, "
          f"yaw {r['truth_yaw_deg']:+.2e} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
