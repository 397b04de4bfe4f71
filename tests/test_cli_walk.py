"""A scripted walk through every cdpsctl command with good and bad input, as a user types it
(the installed entry point's module in a subprocess), offline and against a real `cdpsd --sim`:
each step asserts the exit code of the one contract (0 ok, 1 refused/failed, 2 bad input,
3 daemon not running), that no traceback is printed, and with --json that every line of stdout
is a JSON object, an error being {"ok": false, "error": {"code", "message"}}."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from unit_text import unitless

from controller.service.client import Client, ClientError

ROOT = Path(__file__).resolve().parent.parent


def _env(sock: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("CDPS_CONFIG",)}
    env["CDPS_SOCKET"] = str(sock)
    env["STATE_DIRECTORY"] = str(sock.parent / "state")   # post-mortems, calibration: the test's own
    return env


def cli(env, *argv, timeout=90):
    p = subprocess.run([sys.executable, "-m", "controller.cli.offline", *argv], capture_output=True, text=True,
                       env=env, cwd=env.get("_CWD", ROOT), timeout=timeout)
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout, (argv, p.stderr)
    if "--help" not in argv and argv[:1] not in (("urdf",), ("completion",)):
        # the units rule (tests/unit_text.py) on every text a person reads: stdout unless it is JSON
        bad = unitless(p.stderr if "--json" in argv else p.stdout + p.stderr)
        assert not bad, (argv, bad)
    return p


def step(env, rc, *argv, json_too=True):
    """Run argv (and argv + --json): exit code ``rc`` both times; JSON output parses."""
    p = cli(env, *argv)
    assert p.returncode == rc, (argv, p.returncode, p.stdout, p.stderr)
    if rc != 0 and "NOT FEASIBLE" not in p.stdout:  # ik's verdict is its answer (stdout), exit 1
        assert p.stderr.startswith(("cdpsctl", "usage:")) and "error:" in p.stderr, (argv, p.stderr)
    if not json_too:
        return p, None
    pj = cli(env, *argv, "--json")
    assert pj.returncode == rc, (argv, "--json", pj.returncode, pj.stdout, pj.stderr)
    objs = [json.loads(line) for line in pj.stdout.splitlines() if line.strip()]
    assert objs, (argv, "no JSON on stdout", pj.stderr)
    if rc != 0:
        err = objs[-1]
        assert err["ok"] is False and {"code", "message"} <= set(err["error"]), (argv, err)
        assert "args." not in err["error"]["message"] and "_rad" not in err["error"]["message"], err
    return p, objs


# ----------------------------------------------------------------------------- offline
OFFLINE = [
    (0, ["ik", "--roll", "5deg"]),
    (0, ["ik", "--roll", "-3deg", "--pitch", "2deg", "--lift", "52mm", "--payload", "0.2kg"]),
    (1, ["ik", "--roll", "30deg"]),                    # beyond limits.max_tilt: infeasible
    (2, ["ik", "--roll", "5"]),                        # no unit
    (2, ["ik", "--roll", "5mm"]),                      # wrong dimension
    (2, ["ik", "--roll", "1e300deg"]),                 # beyond the model's range (was a math domain error)
    (2, ["ik", "--payload", "-1kg"]),
    (2, ["ik", "--lift", "0mm"]),
    (2, ["ik", "--bogus"]),
    (0, ["fk", "--lengths", "144.7mm,144.7mm,144.7mm,144.7mm"]),
    (2, ["fk", "--lengths", "1mm"]),
    (2, ["fk"]),
    (0, ["workspace", "--grid", "5"]),
    (2, ["workspace", "--grid", "3"]),
    (2, ["workspace", "--grid", "5", "--plot", "x.txt"]),
    (2, ["workspace", "--grid", "5", "--plot", "/nonexistent/ws.png"]),
    (2, ["workspace", "--yaw", "1e300deg"]),
    (2, ["plot", "missing.csv", "--out", "x.png"]),
    (2, ["plot", "missing.csv", "--out", "x.txt"]),
    (2, ["mcap", "missing.csv", "--out", "x.mcap"]),
    (2, ["calibrate", "--poses", "3"]),
    (2, ["calibrate", "--plan", "missing.yaml"]),
    (2, ["calibrate", "--show", "--revert"]),
    (2, ["calibrate", "--config", "missing.yaml"]),
    (3, ["calibrate", "--poses", "4"]),                # good input, no daemon
    (2, ["nonsense"]),
    (2, []),
]


@pytest.mark.parametrize("rc,argv", OFFLINE, ids=[" ".join(a) or "(none)" for _, a in OFFLINE])
def test_offline_walk(rc, argv, tmp_path):
    env = _env(tmp_path / "none.sock")
    env["_CWD"] = str(tmp_path)
    step(env, rc, *argv)


def test_offline_good_plot_and_urdf(tmp_path):
    env = _env(tmp_path / "none.sock")
    env["_CWD"] = str(tmp_path)
    p, objs = step(env, 0, "workspace", "--grid", "5", "--plot", str(tmp_path / "ws.png"))
    assert (tmp_path / "ws.png").stat().st_size > 1000 and objs[0]["ok"] is True
    p, _ = step(env, 0, "urdf", json_too=False)
    assert "<robot" in p.stdout


def test_help_of_every_command_has_ranges_exit_codes_and_option_help(tmp_path):
    env = _env(tmp_path / "none.sock")
    from controller.cli.offline import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name, parser in sub.choices.items():
        p = cli(env, name, "--help") if name != "sim" else cli(env, "sim", "inject", "--help")
        assert p.returncode == 0 and "exit codes:" in p.stdout, name
        for act in parser._actions:
            assert act.help, (name, act.dest)  # help text for every option
    p = cli(env, "move", "--help")
    p.stdout = " ".join(p.stdout.split())  # argparse wraps lines
    assert "18 deg (limits.max_tilt)" in p.stdout and "-45..45 deg" in p.stdout and "30..70 mm" in p.stdout
    assert "$CDPS_SOCKET" in p.stdout


# ----------------------------------------------------------------------------- online
def _config_with(tmp_path, name: str = "joint.yaml", **sections) -> Path:
    """The packaged configuration with ``sections`` ({key: value} per top-level section) changed."""
    import yaml

    from controller.config import DEFAULT_CONFIG_PATH
    raw = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    raw["drives"]["units"]["eds"] = str(DEFAULT_CONFIG_PATH.parent / raw["drives"]["units"]["eds"])
    for sec, keys in sections.items():
        raw[sec].update(keys)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    sock = d / "cdpsd.sock"
    env = _env(sock)
    log = open(d / "cdpsd.log", "w")
    # without real-time settings (as on a desktop): cdpsd --sim's desktop timing bounds then hold on a
    # loaded test host whatever this process may do (as root, SCHED_FIFO would keep the 20 ms max_stall)
    cfg = _config_with(d, "desktop.yaml", control={"realtime": {"sched_fifo_priority": 0, "lock_memory": False,
                                                                "cpus": [], "cpu_wakeup_latency": "off"}})
    proc = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--config", str(cfg), "--socket",
                             str(sock)],
                            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    end = time.monotonic() + 60
    state = None
    while time.monotonic() < end and state != "DISABLED":
        time.sleep(0.2)
        try:
            with Client(sock, timeout_s=2) as c:
                state = c.call("status")["state"]
        except ClientError:
            pass
        assert proc.poll() is None, (d / "cdpsd.log").read_text()
    assert state == "DISABLED", (d / "cdpsd.log").read_text()
    env["_CWD"] = str(d)
    yield env, d, sock
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    log.close()


def test_online_walk(daemon):
    env, d, sock = daemon
    _, objs = step(env, 0, "info")
    info = objs[0]["result"]
    assert os.path.isabs(info["config"]) and info["config_origin"] and info["mode"] == "sim"
    assert info["rate_hz"] > 0 and info["nodes"] == [1, 2, 3, 4] and info["version"]
    p, _ = step(env, 0, "info", json_too=False)
    assert "limits       tilt <= 18 deg" in p.stdout and "Hz" in p.stdout
    step(env, 0, "status")
    step(env, 0, "faults")
    step(env, 0, "watch", "--count", "2", "--rate", "20")
    step(env, 1, "move", "--roll", "5deg")                     # not pretensioned
    p, _ = step(env, 0, "pretension", json_too=False)
    assert "pretensioning:" in p.stdout and "READY" in p.stdout   # says what it does while doing it
    step(env, 0, "pretension", "--json", json_too=False)
    # the same limit, the same exit code, whether the schema or the loop finds it
    p, objs = step(env, 1, "move", "--roll", "40deg")
    assert "limits.max_tilt" in p.stderr and "18 deg" in p.stderr and "40 deg" in p.stderr
    assert "args." not in p.stderr and "roll_rad" not in p.stderr
    assert objs[-1]["error"]["code"] == "refused" and objs[-1]["error"]["option"] == "--roll"
    p, _ = step(env, 1, "move", "--roll", "0.7rad", json_too=False)
    assert "0.3142 rad" in p.stderr  # the limit in the unit the user wrote
    p, _ = step(env, 0, "move", "--roll", "10deg", "--wait", json_too=False)
    assert "arrived" in p.stdout
    p, _ = step(env, 1, "move", "--roll", "10deg", "--relative", "--wait")
    assert "limits.max_tilt" in p.stderr
    step(env, 2, "move", "--roll", "5")
    step(env, 2, "move", "--roll", "5deg", "--speed", "150%")
    step(env, 2, "move", "--speed", "50%")                      # no axis
    p, objs = step(env, 0, "move", "--roll", "0deg", "--speed", "50%", "--wait")
    assert objs[-1]["result"]["outcome"] == "arrived"
    # a stopped move: `stop` says it was stopped and where it ended (deg, mm); so does the log
    for target, as_json in ((10.0, False), (-10.0, True)):
        start = math.degrees(json.loads(cli(env, "status", "--json").stdout)["pose_planned"]["roll_rad"])
        p, _ = step(env, 0, "move", "--roll", f"{target:g}deg", "--speed", "10%", json_too=False)
        mid = int(re.search(r"move #(\d+) started", p.stdout).group(1))
        p = cli(env, "stop", *(["--json"] if as_json else []))
        assert p.returncode == 0, p.stderr
        if as_json:
            res = json.loads(p.stdout)["result"]
            assert res["move"]["id"] == mid and res["move"]["result"] == "stopped" and not res["move"]["active"]
            roll = math.degrees(res["pose_planned"]["roll_rad"])
        else:
            m = re.search(rf"move #{mid} stopped at roll (-?[\d.]+) deg, pitch -?[\d.]+ deg, yaw -?[\d.]+ deg, "
                          rf"lift [\d.]+ mm after [\d.]+ s; state READY", p.stdout)
            assert m, p.stdout
            roll = float(m.group(1))
        # on the way, short of the target (a move at 10 % speed takes seconds)
        assert min(start, target) < roll < max(start, target) and abs(roll - target) > 0.5, (start, roll)
        log = (d / "cdpsd.log").read_text()
        assert f"move {mid} stopped at roll " in log and f"move {mid} arrived" not in log, log[-2000:]
    # record
    out = d / "rec.csv"
    p, _ = step(env, 0, "record", "--seconds", "3", str(out), json_too=False)
    from controller.runtime.telemetry import read_csv
    _, cols = read_csv(str(out))
    span = cols["t_s"][-1] - cols["t_s"][0]
    # the last 3 s of cycles: 3 s x rate rows; late cycles (a loaded host) only lengthen the span
    assert len(cols["t_s"]) == pytest.approx(3.0 * info["rate_hz"], abs=1), len(cols["t_s"])
    assert span >= 3.0 - 2.0 / info["rate_hz"], span
    step(env, 0, "record", "--seconds", "500ms", str(d / "rec2.csv"))
    step(env, 2, "record", "--seconds", "0", str(out))
    step(env, 1, "record", "--seconds", "1000", str(out))       # beyond telemetry.ring
    step(env, 2, "record", "--seconds", "1", "/nonexistent/x.csv")
    step(env, 0, "plot", str(out), "--out", str(d / "rec.png"))
    step(env, 2, "plot", str(out), "--out", str(d / "rec.txt"))
    # sim faults
    for bad in ("nan", "inf", "-inf", "30", "x"):
        step(env, 2, "sim", "inject", "spike", "--value", bad)
    step(env, 2, "sim", "inject", "nosuchfault")
    step(env, 2, "sim", "inject", "snap", "--drive", "500")
    step(env, 0, "sim", "inject", "snap", "--drive", "2", json_too=False)
    time.sleep(0.5)
    p, _ = step(env, 0, "status", json_too=False)
    assert "FAULT" in p.stdout
    # in FAULT: refused, nothing moves (from DISABLED or READY calibrate runs, pretensioning the
    # joint itself inside its calibration session: tests/test_calibration_e2e.py)
    p, objs = step(env, 1, "calibrate", "--poses", "4")
    assert "refused in FAULT" in p.stderr and "cdpsctl reset" in p.stderr, p.stderr
    assert objs[-1]["error"]["code"] == "refused"
    step(env, 0, "sim", "clear")
    p, _ = step(env, 0, "reset", json_too=False)
    assert "reset:" in p.stdout
    for cmd in ("enable", "stop", "disable"):
        step(env, 0, cmd)
    # socket errors
    p, _ = step(env, 2, "status", "--socket", str(out))          # a regular file
    assert "regular file" in p.stderr and "stale" not in p.stderr
    p, _ = step(env, 2, "status", "--socket", str(d))            # a directory
    assert "directory" in p.stderr
    step(env, 3, "status", "--socket", str(d / "none.sock"))
    step(env, 2, "status", "--timeout", "0")
    step(env, 0, "status", "--timeout", "5s")
    # the daemon's log follows the units rule too (its messages, after "time LEVEL logger:")
    log = [line.split(": ", 1)[-1] for line in (d / "cdpsd.log").read_text().splitlines()]
    assert len(log) > 20 and not unitless("\n".join(log)), unitless("\n".join(log))
    assert not [line for line in log if "drive None" in line or "node None" in line]


# ----------------------------------------------------------------------------- daemon edges
def test_cdpsd_does_not_create_directories_outside_its_runtime_dir(tmp_path):
    target = tmp_path / "nonexistent-dir" / "x.sock"
    p = subprocess.run([sys.executable, "-m", "controller.daemon", "--sim", "--socket", str(target)],
                       capture_output=True, text=True, timeout=60, env=_env(tmp_path / "unused.sock") | {"CDPS_SOCKET": ""})
    assert p.returncode == 2 and "does not exist" in p.stderr and "--socket" in p.stderr
    assert not target.parent.exists()


def test_error_codes_map_to_one_exit_code_table():
    from controller.service import api
    from controller.service.codes import EXIT_FOR_CODE, exit_code_for
    assert set(api.ERROR_CODES) <= set(EXIT_FOR_CODE)  # every API code has its exit code
    assert exit_code_for({"code": "invalid"}) == 2
    assert exit_code_for({"code": "invalid", "limit": "limits.max_tilt"}) == 1
    assert exit_code_for({"code": "refused"}) == 1 and exit_code_for({"code": "not_running"}) == 3
    assert exit_code_for({"code": "something new"}) == 1


def test_sim_desktop_timing_is_looser_and_strict_keeps_the_hardware_bounds():
    from controller.config import load_config
    from controller.daemon import SIM_TIMING, realtime_grantable, sim_config
    cfg = load_config()
    loose, strict = sim_config(cfg), sim_config(cfg, desktop_timing=False)
    assert loose.control.deadline_miss_limit == SIM_TIMING["deadline_miss_limit"] == 0 < cfg.control.deadline_miss_limit
    assert loose.control.max_stall_s >= 1.0 > cfg.control.max_stall_s or realtime_grantable(cfg)
    assert loose.drives.drive_consumer_timeout_s == 2.0 > cfg.drives.drive_consumer_timeout_s
    assert loose.drives.drive_heartbeat_timeout_s > loose.drives.drive_heartbeat_period_s
    assert loose.drives.drive_consumer_timeout_s > loose.drives.master_heartbeat_period_s
    assert strict.control == cfg.control and strict.drives == cfg.drives and strict.interlocks == cfg.interlocks


def test_idle_sim_without_realtime_under_cpu_load_stays_out_of_fault(tmp_path):
    """cdpsd --sim with every real-time setting off (an ordinary desktop) and a CPU hog beside
    it, idle for 30 s: no FAULT (before: deadline misses faulted it within seconds)."""
    import yaml

    from controller.config import DEFAULT_CONFIG_PATH
    raw = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    raw["control"]["realtime"] = {"sched_fifo_priority": 0, "lock_memory": False, "cpus": [],
                                  "cpu_wakeup_latency": "off"}
    raw["drives"]["units"]["eds"] = str(DEFAULT_CONFIG_PATH.parent / raw["drives"]["units"]["eds"])
    cfgp = tmp_path / "desktop.yaml"
    cfgp.write_text(yaml.safe_dump(raw))
    sock = tmp_path / "d.sock"
    log = open(tmp_path / "cdpsd.log", "w")
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    d = subprocess.Popen([sys.executable, "-m", "controller.daemon", "--sim", "--config", str(cfgp), "--socket",
                          str(sock)], stdout=log, stderr=subprocess.STDOUT, env=_env(sock), cwd=ROOT)
    try:
        end, states = time.monotonic() + 90, []
        t_disabled = None
        while time.monotonic() < end:
            time.sleep(0.5)
            try:
                with Client(sock, timeout_s=5) as c:
                    st = c.call("status")
            except ClientError:
                continue
            states.append(st["state"])
            assert st["state"] != "FAULT", (st.get("active_fault"), (tmp_path / "cdpsd.log").read_text()[-3000:])
            if st["state"] == "DISABLED" and t_disabled is None:
                t_disabled = time.monotonic()
            if t_disabled is not None and time.monotonic() - t_disabled > 30:
                break
        assert t_disabled is not None and time.monotonic() - t_disabled > 30, states[-5:]
    finally:
        hog.kill()
        d.send_signal(signal.SIGTERM)
        d.wait(timeout=30)
        log.close()
    text = (tmp_path / "cdpsd.log").read_text()
    assert "real time: no real-time settings" in text and "desktop timing bounds" in text
    assert "control.deadline_miss_limit off (misses counted)" in text


# ----------------------------------------------------------------------------- calibrate, offline
def test_calibrate_show_revert_plan_and_apply_follow_the_contract(tmp_path):
    env = _env(tmp_path / "none.sock")
    env["_CWD"] = str(tmp_path)
    cal = tmp_path / "state" / "calibration.yaml"
    p, objs = step(env, 0, "calibrate", "--show")
    assert "no calibration file" in p.stdout
    assert objs == [{"ok": True, "result": {"calibration": None, "file": str(cal)}}]
    # a file that is no calibration: refused naming the key, and nothing is changed
    cal.parent.mkdir()
    cal.write_text("format: something else\n")
    p, objs = step(env, 2, "calibrate", "--show")
    assert "calibration.file" in p.stderr and objs[-1]["error"]["option"] == "--show"
    p, objs = step(env, 2, "calibrate", "--poses", "4")   # cdpsd would refuse it too: said before connecting
    assert "calibration.file" in p.stderr and "--revert" in p.stderr and cal.exists()
    p, _ = step(env, 0, "calibrate", "--revert", json_too=False)
    assert "removed" in p.stdout and not cal.exists() and cal.with_name("calibration.yaml.reverted").exists()
    # a plan without a lift, a pose without a unit
    plan = tmp_path / "plan.yaml"
    for text in ("- {roll: 5 deg}\n", "- {roll: 5, lift: 48 mm}\n", "[]\n"):
        plan.write_text(text)
        p, objs = step(env, 2, "calibrate", "--plan", str(plan))
        assert "--plan" in p.stderr and objs[-1]["error"]["option"] == "--plan"
    # --apply where the configuration has no calibration file: refused before any motion
    cfg = _config_with(tmp_path, calibration={"file": "none"})
    p, objs = step(env, 2, "calibrate", "--apply", "--config", str(cfg))
    assert "calibration.file" in p.stderr and objs[-1]["error"]["option"] == "--apply"


def test_units_check_fails_when_a_unit_is_removed(tmp_path):
    """The units check is live: every unit of real outputs (ik's table, a status), removed one
    at a time, is found missing."""
    import re

    from controller.cli.text import format_status
    env = _env(tmp_path / "none.sock")
    outputs = [cli(env, "ik", "--roll", "5deg").stdout, cli(env, "fk", "--lengths", "144.7mm,144.7mm,144.7mm,144.7mm").stdout,
               format_status({"state": "READY", "state_reason": "move 3 stopped", "pose_planned": {
                   "roll_rad": 0.1, "pitch_rad": 0.0, "yaw_rad": 0.0, "lift_m": 0.05}, "tensions_measured_n": [23.5] * 4,
                   "move": {"id": 3, "active": False, "result": "stopped", "elapsed_s": 1.2, "planned_s": 3.0},
                   "cycle": {"rate_hz": 500.0, "misses_total": 2, "lateness_p99_s": 1e-5, "compute_p99_s": 2e-4}})]
    n = 0
    for out in outputs:
        assert not unitless(out), out
        for m in re.finditer(r"(?<=[\d ])(deg|mm|N|N\*m|Hz|us|s|nm)\b", out):
            cut = out[:m.start()] + out[m.end():]
            assert unitless(cut), ("not caught", m.group(0), cut)
            n += 1
    assert n > 25, n   # units of real outputs, each found missing when removed
