"""End to end: `cdpsd --sim` as a subprocess, driven through its real Unix-socket API.

One daemon serves the whole module (tests run in file order and build on each other's state:
DISABLED -> enable -> pretension -> moves -> fault -> reset); the last tests stop it with
SIGTERM and restart it (after SIGTERM and after SIGKILL) to check it comes up DISABLED.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from controller.config import load_config
from controller.service.client import Client, CommandFailed, DaemonNotRunning

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config()
TOL_RAD = math.radians(0.05)


def e2e_config(directory: Path) -> Path:
    """config/joint.yaml with absolute paths, post-mortems under ``directory`` and a deadline
    miss limit raised to 50: these tests exercise the API, and a shared, loaded CI host must not
    turn a burst of late cycles into a (correct, but here irrelevant) soft fault."""
    data = yaml.safe_load((ROOT / "config" / "joint.yaml").read_text())
    data["drives"]["units"]["eds"] = str(ROOT / "config" / data["drives"]["units"]["eds"])
    data["telemetry"]["postmortem_dir"] = str(directory / "postmortem")
    data["control"]["deadline_miss_limit"] = 50
    data["control"]["max_stall"] = "150 ms"   # a loaded host's 20-30 ms hiccups (a 250 ms SIGSTOP still trips it)
    path = directory / "joint-e2e.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def start_daemon(sock: Path, log: Path, config: Path | None = None, extra: tuple[str, ...] = ()) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("CDPS_SOCKET", None)
    config = config or e2e_config(sock.parent)
    f = open(log, "ab")
    p = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--socket", str(sock),
                          "--config", str(config), *extra], stdout=f, stderr=f, cwd=ROOT, env=env)
    f.close()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if p.poll() is not None:
            raise AssertionError(f"cdpsd exited {p.returncode} during start-up:\n{log.read_text()[-3000:]}")
        try:
            with Client(sock, timeout_s=2) as c:
                st = c.call("status")
                if st["state"] == "FAULT" or (st["state"] == "DISABLED" and st["pose_measured"]):
                    return p
        except (DaemonNotRunning, CommandFailed, OSError):
            pass
        except Exception:
            pass
        time.sleep(0.1)
    p.kill()
    raise AssertionError(f"cdpsd did not come up:\n{log.read_text()[-3000:]}")


def stop_daemon(p: subprocess.Popen, sig=signal.SIGTERM, timeout_s: float = 15) -> int:
    if p.poll() is None:
        p.send_signal(sig)
    return p.wait(timeout_s)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = tmp_path_factory.mktemp("cdpsd")
    sock, log = d / "cdpsd.sock", d / "cdpsd.log"
    p = start_daemon(sock, log)
    box = {"proc": p, "sock": sock, "log": log, "dir": d}
    yield box
    if box["proc"].poll() is None:
        stop_daemon(box["proc"])


@pytest.fixture
def c(daemon):
    with Client(daemon["sock"], timeout_s=30) as cl:
        yield cl


def status(c) -> dict:
    return c.call("status")


def wait_move(c, move_id, timeout_s=15.0) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        st = status(c)
        mv = st["move"]
        if (mv["id"] == move_id and not mv["active"]) or st["state"] == "FAULT":
            return st
        time.sleep(0.02)
    raise AssertionError(f"move {move_id} did not end: {st['move']}")


def refused(c, cmd, args=None) -> CommandFailed:
    with pytest.raises(CommandFailed) as ei:
        c.call(cmd, args or {})
    return ei.value


# ----------------------------------------------------------------------------- start-up
def test_comes_up_disabled_and_status_has_the_contract_fields(c):
    st = status(c)
    assert st["state"] == "DISABLED" and st["pretensioned"] is False
    assert st["mode"] == "sim"
    for key in ("pose_planned", "pose_measured"):
        assert set(st[key]) >= {"roll_rad", "pitch_rad", "yaw_rad", "lift_m"}
    assert len(st["tensions_planned_n"]) == 4 and len(st["tensions_measured_n"]) == 4
    assert isinstance(st["faults"], list) and st["faults"] == []
    assert all(d["cia402_state"] != "Operation enabled" for d in st["drives"])
    # defence in depth: cdpsd gave every drive its 0x607D / 0x6072 limits, read back (issue 13)
    assert all(d["drive_limits"] and d["torque_ff"] for d in st["drives"])
    assert st["plausibility"]["torque_sign_confirmed"] == [True] * 4
    # the simulated joint hangs at home with the pretension in every cable
    for t in st["tensions_measured_n"]:
        assert t == pytest.approx(CFG.joint.pretension_n, abs=1.0)
    info = c.call("info")
    assert info["protocol"] == 1 and info["mode"] == "sim" and info["cables"] == ["1", "2", "3", "4"]


def test_bad_input_changes_nothing(c, daemon):
    before = status(c)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(str(daemon["sock"]))
    f = s.makefile("rb")
    bad = [b"hello\n", b"\xff\xfe\n", b"{}\n", b'{"v":1,"cmd":"move","args":{"roll_rad":1e308}}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":"5deg"}}\n', b'{"v":1,"cmd":"enable","args":{"now":1}}\n',
           b'{"v":1,"cmd":"move","args":{"yaw_rad":1.0}}\n', b'{"v":1,"cmd":"selfdestruct"}\n',
           b'{"v":1,"cmd":"record","args":{"seconds":1,"path":"/etc/passwd"}}\n',
           b'{"v":1,"cmd":"fetch","args":{"token":"../../etc/shadow"}}\n']
    for line in bad:
        s.sendall(line)
        r = json.loads(f.readline())
        assert r["ok"] is False and r["error"]["message"], line
    s.sendall(b'{"v":1,"cmd":"status","pad":"' + b"x" * 70000 + b'"}\n')
    r = json.loads(f.readline())
    assert r["error"]["code"] == "too_large"
    s.close()
    after = status(c)
    assert after["state"] == before["state"] == "DISABLED"
    assert after["move"]["id"] == before["move"]["id"]
    assert after["faults"] == [] and after["pose_planned"] == before["pose_planned"]
    assert all(d["cia402_state"] != "Operation enabled" for d in after["drives"])


def test_move_before_pretension_is_refused_and_says_how(c):
    e = refused(c, "move", {"roll_rad": math.radians(5)})
    assert e.code == "refused" and "cdpsctl pretension" in e.message
    assert status(c)["state"] == "DISABLED"


def test_sim_commands_are_validated(c):
    e = refused(c, "sim_inject", {"fault": "meteor"})
    assert e.code == "invalid" and e.field == "args.fault" and "heartbeat_stop" in e.message


def test_enable_holds_but_motion_still_needs_pretension(c):
    c.call("enable")
    end = time.monotonic() + 1.0  # the snapshot is published at control.status_rate
    while time.monotonic() < end:
        st = status(c)
        if all(d["cia402_state"] == "Operation enabled" for d in st["drives"]):
            break
        time.sleep(0.01)
    assert all(d["cia402_state"] == "Operation enabled" for d in st["drives"]), st["drives"]
    assert st["state"] == "HOLDING" and not st["pretensioned"]   # enabled, holding, not pretensioned
    e = refused(c, "move", {"roll_rad": math.radians(5)})
    assert "cdpsctl pretension" in e.message


def test_pretension_reaches_ready_with_measured_tensions(c):
    res = c.call("pretension")
    assert len(res["tensions_n"]) == 4
    st = status(c)
    assert st["state"] == "READY" and st["pretensioned"] is True
    tol = CFG.interlocks.pretension_tolerance_n
    for t in st["tensions_measured_n"]:
        assert abs(t - CFG.joint.pretension_n) <= tol + 0.5


# ----------------------------------------------------------------------------- refusals
def test_tilt_limit_refusals_name_the_limit(c):
    before = status(c)
    e = refused(c, "move", {"roll_rad": math.radians(40)})
    assert e.code == "invalid" and "tilt limit" in e.message and "limits.max_tilt" in e.message
    e = refused(c, "move", {"roll_rad": math.radians(15), "pitch_rad": math.radians(15)})
    assert "limits.max_tilt" in e.message
    # relative: each increment is in range, but the target leaves the tilt limit (the loop checks)
    e = refused(c, "move", {"roll_rad": math.radians(14), "pitch_rad": math.radians(14), "relative": True})
    assert e.code == "refused" and "tilt" in e.message and "max_tilt" in e.message
    # inside every per-axis range, but cable 2 would go slack along the way: the planned-move check
    e = refused(c, "move", {"roll_rad": math.radians(17), "yaw_rad": math.radians(40), "lift_m": 0.070})
    assert e.code == "refused" and "cable" in e.message and "tension" in e.message, e.message
    assert "floor" in e.message and " at t=" in e.message, e.message
    e = refused(c, "move", {"lift_m": 0.080})
    assert e.field == "args.lift_m" and "limits.lift" in e.message
    e = refused(c, "move", {"roll_rad": 0.01, "speed": 0})
    assert e.field == "args.speed"
    after = status(c)
    assert after["state"] == "READY" and after["move"]["id"] == before["move"]["id"]
    assert after["pose_planned"] == pytest.approx(before["pose_planned"])


# ----------------------------------------------------------------------------- motion
def test_move_5deg_roll_lands_within_0_05deg_by_measured_pose(c):
    res = c.call("move", {"roll_rad": math.radians(5)})
    assert res["duration_s"] > 0
    st = wait_move(c, res["move_id"])
    assert st["move"]["result"] == "arrived" and st["state"] == "READY"
    time.sleep(0.3)  # settle
    pm = status(c)["pose_measured"]
    assert abs(pm["roll_rad"] - math.radians(5)) < TOL_RAD, math.degrees(pm["roll_rad"])
    assert abs(pm["pitch_rad"]) < TOL_RAD and abs(pm["yaw_rad"]) < TOL_RAD
    st = status(c)
    for t in st["tensions_measured_n"]:
        assert CFG.limits.tension_floor_n < t < CFG.limits.tension_ceiling_n


def test_stop_mid_move_halts_short_of_the_target(c):
    res = c.call("move", {"roll_rad": math.radians(-5), "speed": 0.5})
    assert res["duration_s"] > 0.6
    time.sleep(res["duration_s"] * 0.35)
    c.call("stop")
    st = wait_move(c, res["move_id"])
    assert st["move"]["result"] == "stopped" and st["state"] == "READY"
    time.sleep(0.3)
    a = status(c)["pose_measured"]["roll_rad"]
    time.sleep(0.3)
    b = status(c)["pose_measured"]["roll_rad"]
    assert math.radians(-4.5) < a < math.radians(4.5)  # neither start nor target
    assert abs(a - b) < math.radians(0.02)              # at rest


def test_record_then_fetch_returns_the_csv_with_units(c, daemon):
    res = c.call("record", {"seconds": 1.0})
    assert res["rows"] == int(CFG.control.rate_hz * 1.0) and res["bytes"] > 10000
    data, off = b"", 0
    while True:
        ch = c.call("fetch", {"token": res["token"], "offset": off, "length": 20000})
        data += ch["data"].encode("latin-1")
        off = ch["next_offset"]
        if ch["eof"]:
            break
    assert len(data) == res["bytes"]
    text = data.decode()
    assert "# units:" in text and "tension_meas_1_N" in text
    rows = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    assert len(rows) == res["rows"] + 1  # + the column names
    e = refused(c, "fetch", {"token": res["token"]})  # removed after the last chunk
    assert e.code == "refused" and e.field == "args.token"
    e = refused(c, "fetch", {"token": "../cdpsd.sock"})
    assert e.code == "invalid"


def test_cdpsctl_record_and_plot_through_the_daemon(daemon, tmp_path):
    env = dict(os.environ)
    env.pop("CDPS_SOCKET", None)
    csv, png = tmp_path / "rec.csv", tmp_path / "rec.png"
    p = subprocess.run([sys.executable, "-m", "controller.cli.offline", "record", "--seconds", "2", str(csv),
                        "--socket", str(daemon["sock"])], capture_output=True, text=True, cwd=ROOT, env=env,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert "recorded 1000 cycles" in p.stdout and csv.exists()
    p = subprocess.run([sys.executable, "-m", "controller.cli.offline", "plot", str(csv), "--out", str(png)],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_many_clients_and_a_stuck_one_do_not_disturb_the_daemon(c, daemon):
    socks = []
    for _ in range(CFG.daemon.max_clients + 3):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(daemon["sock"]))
        socks.append(s)
    socks[0].sendall(b'{"v":1,"cmd":"st')  # half a request, never finished
    time.sleep(0.3)
    for s in socks:
        s.close()
    time.sleep(0.2)
    st = status(c)
    assert st["state"] == "READY" and st["active_fault"] is None and st["faults"] == []


def test_client_disconnecting_mid_command_changes_nothing_else(c, daemon):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(daemon["sock"]))
    s.sendall(b'{"v":1,"id":1,"cmd":"move","args":{"roll_rad":0.05}}\n')
    s.close()  # gone before the reply
    end = time.monotonic() + 10
    while time.monotonic() < end:
        st = status(c)
        if st["move"]["target"] and abs(st["move"]["target"]["roll_rad"] - 0.05) < 1e-9 and not st["move"]["active"]:
            break
        time.sleep(0.02)
    assert st["move"]["result"] == "arrived" and st["state"] == "READY"  # the accepted move completes
    assert st["active_fault"] is None and st["faults"] == []


def test_injected_fault_holds_until_reset(c):
    c.call("sim_inject", {"fault": "emcy", "drive": 2})
    end = time.monotonic() + 5
    while status(c)["state"] != "FAULT" and time.monotonic() < end:
        time.sleep(0.02)
    st = status(c)
    assert st["state"] == "FAULT"
    af = st["active_fault"]
    assert af["class"] == "hard" and af["drive"] == 2 and af["cause"]
    c.call("sim_clear")
    time.sleep(0.5)
    assert status(c)["state"] == "FAULT"  # never clears itself
    e = refused(c, "move", {"roll_rad": 0.01})
    assert e.code == "refused"
    faults = c.call("faults")["faults"]
    assert faults and faults[-1]["drive"] == 2 and "time_s" in faults[-1] and "class" in faults[-1]


def test_one_reset_then_pretension_recovers(c):
    assert status(c)["state"] == "FAULT"
    c.call("reset")
    time.sleep(0.3)
    assert status(c)["state"] == "DISABLED"
    c.call("pretension")
    assert status(c)["state"] == "READY"


# ----------------------------------------------------------------------------- stop, restart
def test_sigterm_exits_0_and_removes_the_socket(daemon):
    with Client(daemon["sock"]) as c:
        if c.call("status")["state"] == "READY":  # moving when signalled
            assert c.call("move", {"roll_rad": math.radians(3), "speed": 0.3})["move_id"]
            time.sleep(0.1)
    rc = stop_daemon(daemon["proc"])
    assert rc == 0, daemon["log"].read_text()[-2000:]
    assert not daemon["sock"].exists()
    with pytest.raises(DaemonNotRunning) as ei:
        Client(daemon["sock"]).call("status")
    assert "cdpsd --sim" in str(ei.value)


def test_restarted_daemon_comes_up_disabled_after_sigterm_and_after_sigkill(daemon):
    assert daemon["proc"].poll() is not None  # the previous daemon has ended
    p = start_daemon(daemon["sock"], daemon["log"])
    daemon["proc"] = p
    with Client(daemon["sock"]) as c:
        st = c.call("status")
        assert st["state"] == "DISABLED" and not st["pretensioned"]
        assert all(d["cia402_state"] != "Operation enabled" for d in st["drives"])
        c.call("pretension")
        assert c.call("status")["state"] == "READY"
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    assert daemon["sock"].exists()  # stale socket left behind by SIGKILL
    p = start_daemon(daemon["sock"], daemon["log"])
    daemon["proc"] = p
    with Client(daemon["sock"]) as c:
        st = c.call("status")
        assert st["state"] == "DISABLED" and not st["pretensioned"]
        e = refused(c, "move", {"roll_rad": 0.01})
        assert "cdpsctl pretension" in e.message


def test_second_daemon_on_the_same_socket_is_refused(daemon):
    log = daemon["dir"] / "second.log"
    with open(log, "wb") as f:
        p = subprocess.run([sys.executable, "-m", "controller.daemon", "--sim", "--socket", str(daemon["sock"])],
                           stdout=f, stderr=f, cwd=ROOT, timeout=60)
    assert p.returncode != 0
    assert "already listening" in log.read_text()
    with Client(daemon["sock"]) as c:
        assert c.call("status")["state"] == "DISABLED"
    assert stop_daemon(daemon["proc"]) == 0


def test_sigint_during_start_up_exits_0(tmp_path):
    sock, log = tmp_path / "s.sock", tmp_path / "s.log"
    with open(log, "wb") as f:
        p = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--socket", str(sock)],
                             stdout=f, stderr=f, cwd=ROOT)
    end = time.monotonic() + 30
    while not sock.exists() and time.monotonic() < end and p.poll() is None:
        time.sleep(0.01)
    assert sock.exists(), log.read_text()[-2000:]
    p.send_signal(signal.SIGINT)  # handlers are installed before the socket is bound
    assert p.wait(20) == 0, log.read_text()[-2000:]
    assert not sock.exists()
