"""cdpsctl's online commands (controller.cli.online) against the real socket server and the
real dispatcher (controller.service.dispatcher.ControllerDispatcher) wired to a scripted fake controller:
output, --json, exit codes, refusals, unit parsing, plot."""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.cli import offline as cli
from controller.config import load_config
from controller.control import commands as C
from controller.runtime.telemetry import COLUMNS, STATE_CODES
from controller.service.dispatcher import ControllerDispatcher
from controller.service.server import ApiServer

CFG = load_config()
ROOT = Path(__file__).resolve().parent.parent


def pose(r=0.0, p=0.0, y=0.0, lift=0.05):
    return {"roll_rad": r, "pitch_rad": p, "yaw_rad": y, "lift_m": lift}


class _Snap:
    def __init__(self, d):
        self._d = d

    def to_dict(self):
        return copy.deepcopy(self._d)


class FakeController:
    """Scripted like the contract: DISABLED -> pretension -> READY; moves take 0.3 s."""

    MOVE_S = 0.3

    def __init__(self, sim: bool):
        self.sim = sim
        self.submitted = []
        self.d = {"state": "DISABLED", "state_reason": "drives connected", "pretensioned": False,
                  "time_s": 1.0, "pose_planned": pose(), "pose_measured": pose(),
                  "tensions_planned_n": [23.5] * 4, "tensions_measured_n": [23.4, 23.5, 23.6, 23.5],
                  "lengths_planned_m": [0.1447] * 4, "rest_lengths_cmd_m": [0.144] * 4,
                  "move": {"id": 0, "active": False, "result": None, "duration_s": 0.0, "elapsed_s": 0.0,
                           "target": None},
                  "faults": [], "active_fault": None,
                  "drives": [{"node_id": i, "cia402_state": "Switch on disabled", "heartbeat_ok": True,
                              "missed_tpdo_total": 0, "emcy": None} for i in (1, 2, 3, 4)],
                  "cycle": {"rate_hz": 500.0, "count": 10, "misses_total": 0, "consecutive_misses": 0,
                            "lateness_p99_s": 1e-5, "compute_p99_s": 2e-4, "compute_max_s": 3e-4,
                            "realtime": "test"}}
        self._move_t0 = None
        self._target = None

    def _advance(self):
        mv = self.d["move"]
        if mv["active"]:
            el = time.monotonic() - self._move_t0
            mv["elapsed_s"] = min(el, self.MOVE_S)
            if el >= self.MOVE_S:
                mv.update(active=False, result="arrived")
                self.d["state"] = "READY"
                self.d["pose_planned"] = dict(self._target)
                self.d["pose_measured"] = dict(self._target, roll_rad=self._target["roll_rad"] + 1e-5)

    def status(self):
        self._advance()
        return _Snap(self.d)

    def faults(self):
        return tuple(self.d["faults"])

    def submit(self, cmd):
        self.submitted.append(cmd)
        ok = lambda data=None: C.Reply.resolved(C.Result(True, "", data or {}))  # noqa: E731
        no = lambda text: C.Reply.resolved(C.Result(False, text, {}))  # noqa: E731
        self._advance()
        if isinstance(cmd, C.Enable):
            return ok()
        if isinstance(cmd, C.Pretension):
            self.d.update(state="READY", pretensioned=True)
            return ok({"tensions_n": [23.5] * 4, "trims_m": [0.0] * 4, "lift_m": 0.05})
        if isinstance(cmd, C.Move):
            if not self.d["pretensioned"]:
                return no("move refused: not pretensioned: run `cdpsctl pretension`")
            cur = self.d["pose_planned"]
            tgt = {}
            for k in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m"):
                v = getattr(cmd, k)
                tgt[k] = cur[k] if v is None else (cur[k] + v if cmd.relative else v)
            if math.hypot(tgt["roll_rad"], tgt["pitch_rad"]) > CFG.limits.max_tilt_rad:
                return no("move refused: tilt 20.00 deg exceeds limits.max_tilt 18.00 deg at t=0.500 s of the move")
            mv = self.d["move"]
            mv.update(id=mv["id"] + 1, active=True, result=None, duration_s=self.MOVE_S, elapsed_s=0.0,
                      target=tgt)
            self.d["state"] = "MOVING"
            self._move_t0, self._target = time.monotonic(), tgt
            return ok({"move_id": mv["id"], "duration_s": self.MOVE_S, "target": tgt})
        if isinstance(cmd, C.Stop):
            mv = self.d["move"]
            if mv["active"]:
                mv.update(active=False, result="stopped")
                self.d["state"] = "READY"
            return ok()
        if isinstance(cmd, C.Record):
            write_recording(cmd.path, rows=int(cmd.seconds * 500))
            return ok({"path": cmd.path, "rows": int(cmd.seconds * 500)})
        if isinstance(cmd, (C.Disable, C.Reset)):
            self.d.update(state="DISABLED", pretensioned=False, active_fault=None)
            return ok()
        return no("unknown")


def write_recording(path, rows=500):
    names = [n for n, _ in COLUMNS]
    with open(path, "w") as f:
        f.write("# cdps-joint telemetry, format v1\n# units: t_s [s]\n")
        f.write(",".join(names) + "\n")
        for r in range(rows):
            t = r / 500
            row = []
            for n in names:
                if n == "t_s":
                    v = 100.0 + t
                elif n == "state":
                    v = float(STATE_CODES["MOVING"] if 0.2 < t < 0.6 else STATE_CODES["READY"])
                elif "roll" in n:
                    v = math.radians(5) * min(1.0, t)
                elif "lift" in n:
                    v = 0.05
                elif "_rad" in n:
                    v = 0.0
                elif n.endswith("_m"):
                    v = 0.1447 + 0.001 * t
                elif n.endswith("_N"):
                    v = 23.5 + t
                else:
                    v = 0.0
                row.append(repr(v))
            f.write(",".join(row) + "\n")


class FakeSimFaults:
    """The simulator's fault switches as the dispatcher sees them: an injected EMCY faults the
    fake controller."""

    def __init__(self, ctl):
        self.ctl = ctl
        self.calls = []

    def inject(self, fault, drive=None, value=None):
        self.calls.append(("inject", fault, drive, value))
        f = {"time_s": 2.0, "wall_time": time.time(), "class": "hard", "code": "emcy",
             "cause": "EMCY 0x2310", "cable": "2", "drive": drive, "state": "READY",
             "postmortem": "/tmp/pm.csv"}
        self.ctl.d["faults"].append(f)
        self.ctl.d.update(state="FAULT", active_fault=f)
        return "done"

    def clear(self, fault=None, drive=None):
        self.calls.append(("clear", fault, drive))
        return "done"


def _serve(tmp_path, sim):
    ctl = FakeController(sim=sim)
    spool = tmp_path / f"spool-{sim}"
    spool.mkdir()
    ctl.sim_faults = FakeSimFaults(ctl) if sim else None
    d = ControllerDispatcher(ctl, CFG, sim=ctl.sim_faults, sim_faults=("emcy", "snap"), spool_dir=spool)
    srv = ApiServer(tmp_path / f"{'sim' if sim else 'real'}.sock", d)
    srv.start()
    return ctl, srv


@pytest.fixture
def sim(tmp_path):
    ctl, srv = _serve(tmp_path, True)
    yield ctl, str(srv.path)
    srv.close()


@pytest.fixture
def real(tmp_path):
    ctl, srv = _serve(tmp_path, False)
    yield ctl, str(srv.path)
    srv.close()


def run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# ----------------------------------------------------------------------------- status
def test_status_text_and_json(sim, capsys):
    _, sock = sim
    rc, out, _ = run(capsys, "status", "--socket", sock)
    assert rc == 0 and "DISABLED" in out and "pose measured" in out and "23.40" in out
    rc, out, _ = run(capsys, "status", "--socket", sock, "--json")
    st = json.loads(out)
    assert rc == 0
    for k in ("state", "pose_planned", "pose_measured", "tensions_planned_n", "tensions_measured_n", "faults"):
        assert k in st
    assert set(st["pose_measured"]) == {"roll_rad", "pitch_rad", "yaw_rad", "lift_m"}
    assert len(st["tensions_measured_n"]) == 4 and st["mode"] == "sim"


def test_daemon_not_running_says_how_to_start_it(tmp_path, capsys):
    sock = str(tmp_path / "none.sock")
    for cmd in (["status"], ["move", "--roll", "5deg"], ["pretension"], ["sim", "clear"]):
        rc, out, err = run(capsys, *cmd, "--socket", sock)
        assert rc == 3, cmd
        assert "not running" in err and "cdpsd --sim" in err
    rc, out, err = run(capsys, "status", "--socket", sock, "--json")
    assert rc == 3 and json.loads(out)["error"]["code"] == "not_running"


def test_daemon_not_running_through_the_entry_point(tmp_path):
    env = dict(os.environ, CDPS_SOCKET=str(tmp_path / "none.sock"))
    p = subprocess.run([sys.executable, "-m", "controller.cli.offline", "status"], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=60)
    assert p.returncode == 3 and "cdpsd --sim" in p.stderr


# ----------------------------------------------------------------------------- refusals
def test_move_beyond_tilt_limit_exits_nonzero_naming_the_limit(sim, capsys):
    ctl, sock = sim
    rc, out, err = run(capsys, "move", "--roll", "40deg", "--socket", sock)
    # a limit is a refusal (1), the same code as the loop's refusal of the same limit
    assert rc == 1 and "--roll" in err and "limits.max_tilt" in err and "18 deg" in err and "40 deg" in err
    assert "roll_rad" not in err
    assert not any(isinstance(c, C.Move) for c in ctl.submitted)  # never reached the loop


def test_move_before_pretension_says_run_pretension(sim, capsys):
    _, sock = sim
    rc, out, err = run(capsys, "move", "--roll", "5deg", "--socket", sock)
    assert rc == 1 and "refused" in err and "cdpsctl pretension" in err
    rc, out, err = run(capsys, "move", "--roll", "5deg", "--socket", sock, "--json")
    j = json.loads(out)
    assert rc == 1 and j["ok"] is False and j["error"]["code"] == "refused"


def test_relative_move_refused_by_the_loop_names_the_limit(sim, capsys):
    _, sock = sim
    run(capsys, "pretension", "--socket", sock)
    rc, out, err = run(capsys, "move", "--roll", "15deg", "--pitch", "15deg", "--relative", "--socket", sock)
    assert rc == 1 and "limits.max_tilt" in err


@pytest.mark.parametrize("argv", [
    ["move", "--roll", "5"],            # no unit
    ["move", "--roll", "5mm"],          # wrong dimension
    ["move", "--lift", "3deg"],
    ["move", "--roll", "5deg", "--speed", "1.5"],
    ["move", "--roll", "5deg", "--speed", "0"],
    ["record", "--seconds", "-1", "x.csv"],
    ["watch", "--rate", "0"],
    ["watch", "--count", "0"],
    ["faults", "--limit", "5000"],
    ["sim", "inject", "spike", "--value", "x"],
    ["sim"],
])
def test_bad_command_lines_exit_2(sim, capsys, argv):
    ctl, sock = sim
    rc, out, err = run(capsys, *(argv + ["--socket", sock] if argv != ["sim"] else argv))
    assert rc == 2 and "error:" in err
    assert not ctl.submitted


def test_move_without_axis_exits_2(sim, capsys):
    ctl, sock = sim
    rc, out, err = run(capsys, "move", "--speed", "0.5", "--socket", sock)
    assert rc == 2 and "--roll" in err and not ctl.submitted


def test_sim_commands_refused_in_real_mode(real, capsys):
    ctl, sock = real
    rc, out, err = run(capsys, "sim", "inject", "emcy", "--drive", "2", "--socket", sock)
    assert rc == 1 and "cdpsd --sim" in err
    assert not ctl.submitted  # refused by the daemon before the loop
    rc, out, err = run(capsys, "sim", "clear", "--socket", sock, "--json")
    assert rc == 1 and json.loads(out)["error"]["code"] == "unavailable"


# ----------------------------------------------------------------------------- success paths
def test_pretension_then_move_wait_prints_final_pose_and_tensions(sim, capsys):
    ctl, sock = sim
    rc, out, _ = run(capsys, "pretension", "--socket", sock)
    assert rc == 0 and "READY" in out
    rc, out, err = run(capsys, "move", "--roll", "5deg", "--speed", "0.5", "--wait", "--socket", sock)
    assert rc == 0, err
    assert "arrived" in out and "pose measured" in out and "tensions measured" in out
    assert "5.00" in out  # 5 deg printed
    mv = [c for c in ctl.submitted if isinstance(c, C.Move)][-1]
    assert mv.roll_rad == pytest.approx(math.radians(5)) and mv.speed == 0.5 and mv.relative is False
    assert mv.pitch_rad is None and mv.lift_m is None


def test_move_wait_json(sim, capsys):
    _, sock = sim
    run(capsys, "pretension", "--socket", sock)
    rc, out, _ = run(capsys, "move", "--pitch", "-3deg", "--lift", "52mm", "--wait", "--json", "--socket", sock)
    j = json.loads(out.strip().splitlines()[-1])
    assert rc == 0 and j["ok"] and j["result"]["outcome"] == "arrived"
    assert j["result"]["pose_planned"]["pitch_rad"] == pytest.approx(math.radians(-3))
    assert j["result"]["pose_planned"]["lift_m"] == pytest.approx(0.052)


def test_move_stopped_while_waiting_exits_1(sim, capsys):
    ctl, sock = sim
    run(capsys, "pretension", "--socket", sock)
    ctl.MOVE_S = 5.0
    import threading

    from controller.service.client import Client
    threading.Timer(0.3, lambda: Client(sock).call("stop")).start()
    rc, out, err = run(capsys, "move", "--roll", "5deg", "--wait", "--socket", sock)
    assert rc == 1 and "stopped" in out and "not arrived" in err


def test_every_simple_command_and_json(sim, capsys):
    _, sock = sim
    for cmd in ("enable", "pretension", "stop", "disable", "reset"):
        rc, out, _ = run(capsys, cmd, "--socket", sock)
        assert rc == 0 and out.strip(), cmd
        rc, out, _ = run(capsys, cmd, "--socket", sock, "--json")
        assert rc == 0 and json.loads(out)["ok"] is True, cmd


def test_faults_and_sim_inject(sim, capsys):
    _, sock = sim
    rc, out, _ = run(capsys, "faults", "--socket", sock)
    assert rc == 0 and "no faults" in out
    rc, out, _ = run(capsys, "sim", "inject", "emcy", "--drive", "2", "--socket", sock)
    assert rc == 0 and "injected emcy on drive 2" in out
    rc, out, _ = run(capsys, "faults", "--socket", sock)
    assert rc == 0 and "emcy" in out and "cable 2" in out and "drive 2" in out and "hard" in out
    rc, out, _ = run(capsys, "faults", "--socket", sock, "--json")
    assert json.loads(out)["result"]["faults"][0]["class"] == "hard"
    rc, out, _ = run(capsys, "status", "--socket", sock)
    assert "ACTIVE FAULT" in out and "cdpsctl reset" in out
    ctl = sim[0]
    rc, out, _ = run(capsys, "sim", "inject", "snap", "--drive", "3", "--value", "80", "--socket", sock)
    calls = ctl.sim_faults.calls
    assert rc == 0 and calls[-1] == ("inject", "snap", 3, 80.0)
    rc, out, _ = run(capsys, "sim", "clear", "--socket", sock)
    assert rc == 0 and calls[-1] == ("clear", None, None)
    rc, out, err = run(capsys, "sim", "inject", "meteor", "--socket", sock)
    assert rc == 2 and "FAULT" in err and "snap" in err and "args." not in err


def test_watch_prints_live_lines(sim, capsys):
    _, sock = sim
    rc, out, _ = run(capsys, "watch", "--count", "3", "--rate", "50", "--socket", sock)
    assert rc == 0 and len(out.strip().splitlines()) == 3 and "DISABLED" in out
    rc, out, _ = run(capsys, "watch", "--count", "2", "--rate", "50", "--socket", sock, "--json")
    lines = [json.loads(x) for x in out.strip().splitlines()]
    assert len(lines) == 2 and lines[0]["state"] == "DISABLED"


def test_record_resolves_the_path_and_plot_draws_it(sim, capsys, tmp_path, monkeypatch):
    _, sock = sim
    monkeypatch.chdir(tmp_path)
    rc, out, _ = run(capsys, "record", "--seconds", "1", "rec.csv", "--socket", sock)
    assert rc == 0 and str(tmp_path / "rec.csv") in out and (tmp_path / "rec.csv").exists()
    rc, out, _ = run(capsys, "plot", "rec.csv", "--out", "rec.png")
    png = tmp_path / "rec.png"
    assert rc == 0 and png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20000
    rc, out, _ = run(capsys, "plot", "rec.csv", "--out", "rec2.png", "--json")
    assert json.loads(out)["result"]["rows"] == 500
    rc, out, err = run(capsys, "record", "--seconds", "1", "nodir/rec.csv", "--socket", sock)
    assert rc == 2 and "does not exist" in err


def test_plot_refuses_bad_files(tmp_path, capsys):
    rc, _, err = run(capsys, "plot", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "x.png"))
    assert rc == 2 and "no such file" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    rc, _, err = run(capsys, "plot", str(bad), "--out", str(tmp_path / "x.png"))
    assert rc == 2 and "missing columns" in err
    junk = tmp_path / "junk.csv"
    junk.write_bytes(b"t_s\nnot-a-number\n")
    rc, _, err = run(capsys, "plot", str(junk), "--out", str(tmp_path / "x.png"))
    assert rc == 2 and "not a cdpsctl recording" in err
    assert not (tmp_path / "x.png").exists()


def test_move_wait_says_when_the_daemon_goes_away_mid_move(tmp_path, capsys, monkeypatch):
    import threading
    ctl, srv = _serve(tmp_path, True)
    monkeypatch.setattr(ctl, "MOVE_S", 30.0)
    run(capsys, "pretension", "--socket", str(srv.path))
    box = {}
    th = threading.Thread(target=lambda: box.update(rc=cli.main(["move", "--roll", "5deg", "--wait",
                                                                 "--socket", str(srv.path)])))
    th.start()
    time.sleep(1.0)
    srv.close()  # the daemon shuts down mid-move
    th.join(30)
    out, err = capsys.readouterr()
    assert box["rc"] == 1 and "went away during move #1" in err and "Traceback" not in err
    # progress counted from the start of the move, in seconds
    assert "moving" in out and " s " in out


def test_progress_lines_show_state_and_time_while_a_command_runs(sim, capsys):
    from controller.cli.progress import progress_line
    line = progress_line({"state": "PRETENSIONING", "state_reason": "trimming", "drives": [
        {"node_id": 1, "cia402_state": "Operation enabled"}], "tensions_measured_n": [20.0, 21.0, 22.0, 23.0]}, 1.25)
    assert "1.2 s" in line and "PRETENSIONING (trimming)" in line and "1:Operation enabled" in line
    assert "20.00" in line and line.rstrip().endswith("N")
