"""Issue 11 through the socket API of `cdpsd --sim` (a subprocess): stops at random times of
full-speed moves to the tilt limit stay inside the workspace and a move home is accepted
afterwards; a 250 ms SIGSTOP of the daemon ends in a fault naming the stall; nine idle clients
do not lock `cdpsctl stop` out; a second client's move is refused without --replace."""

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_daemon_e2e import ROOT, start_daemon, stop_daemon, wait_move

from controller.config import load_config
from controller.service.client import Client, CommandFailed

CFG = load_config()


@pytest.fixture
def daemon(tmp_path):
    sock, log = tmp_path / "cdpsd.sock", tmp_path / "cdpsd.log"
    p = start_daemon(sock, log)
    yield {"proc": p, "sock": sock, "log": log}
    if p.poll() is None:
        if p.returncode is None:
            os.kill(p.pid, signal.SIGCONT)
        stop_daemon(p)


def _pretension(c):
    c.call("pretension", {}, timeout_s=60)
    assert c.call("status")["state"] == "READY"


def test_stops_at_random_times_stay_inside_and_home_is_accepted(daemon):
    lim = CFG.limits.max_tilt_rad
    rng = random.Random(5)
    with Client(daemon["sock"], timeout_s=30) as c:
        _pretension(c)
        worst = 0.0
        for _ in range(8):
            ang = rng.uniform(0, 2 * math.pi)
            try:
                res = c.call("move", {"roll_rad": 0.999999 * lim * math.cos(ang), "pitch_rad": 0.999999 * lim * math.sin(ang)})
            except CommandFailed as e:            # refused by the tension window: fine, not moved
                assert e.code == "refused", e
                continue
            time.sleep(rng.uniform(0.0, res["duration_s"]))
            c.call("stop")
            end = time.monotonic() + 10
            while time.monotonic() < end:
                st = c.call("status")
                pp = st["pose_planned"]
                worst = max(worst, math.hypot(pp["roll_rad"], pp["pitch_rad"]))
                if not st["move"]["active"] and st["state"] == "READY":
                    break
                time.sleep(0.005)
            assert st["state"] == "READY", st["state_reason"]
            home = c.call("move", {"roll_rad": 0.0, "pitch_rad": 0.0, "yaw_rad": 0.0})
            wait_move(c, home["move_id"])
        assert worst <= lim + 1e-9


def test_sigstop_250ms_is_a_stall_fault(daemon):
    with Client(daemon["sock"], timeout_s=30) as c:
        _pretension(c)
        os.kill(daemon["proc"].pid, signal.SIGSTOP)
        time.sleep(0.25)
        os.kill(daemon["proc"].pid, signal.SIGCONT)
        end = time.monotonic() + 5
        while time.monotonic() < end:
            st = c.call("status")
            if st["state"] == "FAULT":
                break
            time.sleep(0.02)
        assert st["state"] == "FAULT"
        codes = [f["code"] for f in c.call("faults")["faults"]]
        assert codes and codes[0] == "stall", codes
        assert "control.max_stall" in c.call("faults")["faults"][0]["cause"]


def test_nine_idle_clients_do_not_stop_cdpsctl_stop(daemon):
    idle = []
    try:
        for _ in range(9):
            cl = Client(daemon["sock"], timeout_s=5)
            cl.connect()
            idle.append(cl)
        time.sleep(0.3)
        env = dict(os.environ, CDPS_SOCKET=str(daemon["sock"]))
        r = subprocess.run([str(Path(sys.executable).parent / "cdpsctl"), "stop"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, (r.stdout, r.stderr)
        assert "nothing moving" in r.stdout, r.stdout
    finally:
        for cl in idle:
            cl.close()


def test_a_second_clients_move_is_refused_without_replace(daemon):
    with Client(daemon["sock"], timeout_s=30) as a, Client(daemon["sock"], timeout_s=30) as b:
        _pretension(a)
        mv = a.call("move", {"roll_rad": math.radians(-10), "speed": 0.2})
        with pytest.raises(CommandFailed) as ei:
            b.call("move", {"pitch_rad": math.radians(-5)})
        assert f"move {mv['move_id']} of client" in ei.value.error["message"]
        assert "--replace" in ei.value.error["message"]
        took = b.call("move", {"pitch_rad": math.radians(-5), "replace": True})
        assert took["move_id"] > mv["move_id"]
        b.call("stop")
