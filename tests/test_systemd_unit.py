"""The systemd integration: the unit template (systemd-analyze verify where available, else its
keys parsed and asserted), the sysusers.d file, and sd_notify over a real AF_UNIX datagram
socket (READY=1, STOPPING=1, a watchdog that pings only while the loop's cycle counter moves)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.service import sdnotify

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "config" / "cdpsd@.service"
SYSUSERS = ROOT / "config" / "cdps-sysusers.conf"


def _unit() -> dict[str, dict[str, list[str]]]:
    """section -> key -> values (systemd keys repeat; configparser cannot hold that)."""
    out: dict[str, dict[str, list[str]]] = {}
    sec = None
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            sec = out.setdefault(line.strip("[]"), {})
            continue
        k, _, v = line.partition("=")
        sec.setdefault(k, []).append(v)
    return out


def test_unit_keys():
    u = _unit()
    s = u["Service"]
    assert s["Type"] == ["notify"] and s["NotifyAccess"] == ["main"]
    assert s["WatchdogSec"] and s["WatchdogSec"][0].endswith("s")
    for k in ("ProtectKernelModules", "ProtectClock", "RestrictNamespaces", "NoNewPrivileges"):
        assert s[k] == ["yes"], k
    assert s["SystemCallFilter"] == ["@system-service"]
    assert s["UMask"] == ["0007"]
    assert s["IPAddressDeny"] == ["any"]
    assert s["DevicePolicy"] == ["closed"] and s["DeviceAllow"] == ["/dev/cpu_dma_latency rw"]
    assert set(s["RestrictAddressFamilies"][0].split()) == {"AF_UNIX", "AF_CAN"}  # CAN + API + sd_notify
    assert s["RestrictRealtime"] == ["no"]                                       # SCHED_FIFO stays possible
    assert "CAP_SYS_NICE" in s["AmbientCapabilities"][0] and "CAP_IPC_LOCK" in s["AmbientCapabilities"][0]
    assert s["StateDirectory"] == ["cdps"] and s["User"] == ["cdps"]
    # the CAN interface is the template instance, never a hard-coded can0
    after = " ".join(u["Unit"]["After"])
    assert "can0" not in UNIT.read_text().split("[Unit]")[1].split("[Service]")[0].replace("cdpsd@can0", "")
    assert "sys-subsystem-net-devices-%i.device" in after
    assert "--channel %i" in s["ExecStart"][0]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed (keys asserted above)")
def test_systemd_analyze_verify_clean(tmp_path):
    """verify prints every unknown key or bad value as a warning (exit 0): clean means no output.
    ExecStart must name an existing program: the test venv's cdpsd stands in for /opt/cdps-joint."""
    cdpsd = Path(sys.executable).parent / "cdpsd"
    assert cdpsd.exists()
    text = UNIT.read_text().replace("/opt/cdps-joint/bin/cdpsd", str(cdpsd))
    (tmp_path / "cdpsd@.service").write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(tmp_path / "cdpsd@can0.service")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout + r.stderr == "", r.stdout + r.stderr
    # the check is real: a misspelt key is reported
    (tmp_path / "cdpsd@.service").write_text(text.replace("ProtectClock=", "ProtectClok="))
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(tmp_path / "cdpsd@can0.service")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert "ProtectClok" in r.stdout + r.stderr


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers not installed")
def test_sysusers_creates_the_cdps_user(tmp_path):
    (tmp_path / "etc").mkdir()
    r = subprocess.run(["systemd-sysusers", f"--root={tmp_path}", str(SYSUSERS)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    user = [line for line in (tmp_path / "etc/passwd").read_text().splitlines() if line.startswith("cdps:")]
    assert len(user) == 1 and user[0].split(":")[5] == "/var/lib/cdps"
    assert any(line.startswith("cdps:") for line in (tmp_path / "etc/group").read_text().splitlines())


def test_sysusers_file_parses():
    rows = [line.split() for line in SYSUSERS.read_text().splitlines() if line and not line.startswith("#")]
    assert rows[0][:2] == ["u", "cdps"]


# ------------------------------------------------------------------ sd_notify
@pytest.fixture()
def notify_socket(tmp_path):
    path = tmp_path / "notify.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(2.0)
    yield s, {"NOTIFY_SOCKET": str(path)}
    s.close()


def test_notify_sends_a_datagram(notify_socket):
    s, env = notify_socket
    assert sdnotify.notify("READY=1\nSTATUS=x", env=env)
    assert s.recv(4096) == b"READY=1\nSTATUS=x"


def test_notify_abstract_namespace():
    name = f"cdps-test-{os.getpid()}-{time.monotonic_ns()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    s.settimeout(2.0)
    try:
        assert sdnotify.notify("STOPPING=1", env={"NOTIFY_SOCKET": "@" + name})
        assert s.recv(100) == b"STOPPING=1"
    finally:
        s.close()


def test_no_socket_is_a_no_op():
    assert sdnotify.notify("READY=1", env={}) is False
    assert sdnotify.ready(lambda: 0, env={}) is None


def test_watchdog_period():
    pid = os.getpid()
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "5000000"}) == 5.0
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(pid)}) == 5.0
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": str(pid + 1)}) is None
    assert sdnotify.watchdog_period_s({}) is None
    assert sdnotify.watchdog_period_s({"WATCHDOG_USEC": "junk"}) is None


def test_watchdog_pings_only_while_the_counter_advances(notify_socket):
    s, env = notify_socket
    count = [0]
    wd = sdnotify.Watchdog(lambda: count[0], 1.0, env=env)  # ticked by hand: no timing
    count[0] = 7
    assert wd.tick() is True
    assert s.recv(100) == b"WATCHDOG=1"
    assert wd.tick() is False            # loop stalled: no ping
    assert wd.tick() is False
    count[0] = 8
    assert wd.tick() is True
    assert s.recv(100) == b"WATCHDOG=1"
    s.setblocking(False)
    with pytest.raises(BlockingIOError):
        s.recv(100)                      # exactly two pings were sent
    assert (wd.pings, wd.skipped) == (2, 2)


def test_ready_starts_a_loop_fed_watchdog_thread(notify_socket):
    s, env = notify_socket
    env = dict(env, WATCHDOG_USEC="100000")      # 0.1 s: pinged every 0.05 s
    count = [0]
    wd = sdnotify.ready(lambda: count[0], env=env)
    assert wd is not None
    assert s.recv(4096).startswith(b"READY=1\n")
    for i in range(1, 4):
        count[0] = i
        assert s.recv(100) == b"WATCHDOG=1"
    time.sleep(0.1)                              # the ping counted after its send
    pings = wd.pings
    assert pings == 3
    time.sleep(0.3)                              # counter frozen: the thread skips
    assert wd.pings == pings and wd.skipped >= 2
    sdnotify.stopping(wd, env=env)
    s.settimeout(2.0)
    assert s.recv(100) == b"STOPPING=1"
    assert not wd._thread.is_alive()


def test_daemon_notifies_ready_watchdog_and_stopping(tmp_path, notify_socket):
    """cdpsd --sim under a fake systemd: READY=1 once the drives are connected, WATCHDOG=1 while
    the loop cycles, STOPPING=1 on SIGTERM, exit 0."""
    import signal
    s, env = notify_socket
    env = dict(os.environ, **env, WATCHDOG_USEC="2000000", WATCHDOG_PID="", STATE_DIRECTORY=str(tmp_path / "state"))
    env.pop("CDPS_CONFIG", None)
    p = subprocess.Popen([sys.executable, "-c", "from controller.daemon import main; main()", "--sim",
                          "--socket", str(tmp_path / "d.sock")], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        s.settimeout(60.0)
        first = s.recv(4096).decode()
        assert first.startswith("READY=1"), first
        s.settimeout(5.0)
        assert s.recv(100) == b"WATCHDOG=1"      # every 1 s while the loop cycles
        p.send_signal(signal.SIGTERM)
        msgs = []
        while b"STOPPING=1" not in msgs:
            msgs.append(s.recv(100))
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, out
    assert "configuration " in out and "(packaged default)" in out  # the log says which file
