"""HIL tests of the controller (issue 4): the daemon ``cdpsd --config`` on the real kernel's vcan
against the simulated drives in their own process (``python -m drivers.sim``), the test talking
JSON to the daemon's socket (``controller.service.client.Client``; no cdpsctl processes).

One sim and one daemon for the whole module (started concurrently: ~15 s of imports each in the
emulated guest); the tests run in file order on that one joint:
boot -> DISABLED, move before pretension refused, bad input changes nothing, enable holds,
pretension -> READY (measured tensions, also from the drives' TPDO torques), every refusal in
READY changes nothing (RPDO targets constant), 5 deg roll lands within 0.05 deg by forward
kinematics on the positions and torques the drives REPORT on the bus (TPDO1, rest length x
(1 + T/EA)), stop mid-move halts between start and target, a move in FAULT is refused.

The bus is recorded by a raw socket in this process (CLOCK_MONOTONIC, shared by all processes
of the kernel); each test's frames go to ``<trace root>/test_controller_hil/<test>/bus.log``
(candump -l format), the whole run to ``.../test_controller_hil/bus.log`` with the daemon and
sim logs. Figures (landing error, tensions, stop position, timings) go to
``out/hil-controller/results.json``.
"""

from __future__ import annotations

import json
import math
import re
import socket
import tempfile
import time
from pathlib import Path

import pytest

from controller.config import drive_scales, load_config, model_from_joint
from controller.model.kinematics import forward_kinematics
from controller.service.client import CommandFailed
from drivers.sim.truth import load_truth

from .conftest import IN_GUEST, REPO_ROOT, TIME_SCALE
from .rig import (
    PLANT_TIME_SCALE,
    TRACE_ROOT,
    BusRecorder,
    Daemon,
    SimProcess,
    rpdo_frames,
    tpdo_feedback,
    tpdo_timeout_cycles,
    wait_for,
    write_candump,
    write_config,
)

OUT = REPO_ROOT / "out" / "hil-controller"
MODULE_TRACE = TRACE_ROOT / "test_controller_hil"

RATE_HZ = 25.0 if IN_GUEST else 100.0      # the guest is emulated (15-30x slower, 5x more when the
                                           # host is shared): 25 Hz wall = 500 Hz in plant time (rig.PLANT_TIME_SCALE)      # the guest is emulated (15-30x slower)
HB_SCALE = 5.0 if IN_GUEST else 1.0        # heartbeat periods/timeouts stretched in the guest
CONFIG_PATH = write_config(
    OUT / "joint-hil-controller.yaml", rate_hz=RATE_HZ, hb_scale=HB_SCALE,
    tpdo_timeout_cycles=tpdo_timeout_cycles(RATE_HZ),
    # no deadline-miss tests here: 25 consecutive misses at 50 Hz happened once in the guest (run 2)
    miss_limit=250 if IN_GUEST else 10,
    pretension_timeout_s=10.0 * min(TIME_SCALE, 3.0), postmortem_dir=OUT / "postmortem",
    # the planned-move check runs ~1 sample per cycle in the guest (each sample ~20x slower than
    # WORK_MAX_FRACTION): coarser samples keep the move replies inside the daemon's fixed 10 s deadline
    # the emulated guest stalls for 100+ ms at times while the setpoint stream goes on: the
    # following-error interlock (1 mm on a host) tripped at 1.06 mm there mid-move
    overrides={"trajectory.check_step": "40 ms", "trajectory.stability_step": "200 ms",
               "interlocks.following_error": "4 mm"} if IN_GUEST else None)
CFG = load_config(CONFIG_PATH)
MODEL = model_from_joint(CFG.joint)
NODE_IDS = tuple(n.node_id for n in CFG.drives.nodes)
SCALES = {s.node_id: s for s in drive_scales(CFG)}
EA = MODEL.axial_rigidity_n
CMD_S = 10.0 * TIME_SCALE                  # reply timeout of ordinary commands
TOL_RAD = math.radians(0.05)               # the landing tolerance
PRETENSION_N = CFG.joint.pretension_n
PRETENSION_TOL_N = CFG.interlocks.pretension_tolerance_n
# one per mille of rated torque at the drum: the resolution of a reported tension (0.21 N)
TENSION_LSB_N = max(s.tension_from_permille(1) for s in SCALES.values())
ENABLED_CW = 0x0F                          # controlword bits of "enable operation"
# the servo's settling after a load step (plant seconds): 20 integral times of its PI velocity
# loop (the sim's truth = the configuration)
SETTLE_S = 20 * max(d.servo.integral_time_s for d in load_truth(CONFIG_PATH).drives)
RESULTS: dict = {"guest": IN_GUEST, "rate_hz": RATE_HZ, "time_scale": TIME_SCALE,
                 "plant_time_scale": PLANT_TIME_SCALE}


# ----------------------------------------------------------------------------- the rig
class Rig:
    def __init__(self, bus: BusRecorder, sim: SimProcess, daemon: Daemon) -> None:
        self.bus, self.sim, self.daemon = bus, sim, daemon

    def status(self) -> dict:
        return self.daemon.status()

    def refused(self, cmd: str, args: dict | None = None) -> CommandFailed:
        with pytest.raises(CommandFailed) as ei:
            self.daemon.call(cmd, args or {})
        return ei.value

    def wait_move_end(self, move_id: int, timeout_s: float) -> dict:
        return wait_for(lambda: (s := self.status())["move"]["id"] == move_id and not s["move"]["active"] and s,
                        timeout_s, f"end of move {move_id}")


@pytest.fixture(scope="module")
def rig(can_channel: str):
    MODULE_TRACE.mkdir(parents=True, exist_ok=True)
    OUT.mkdir(parents=True, exist_ok=True)
    bus = BusRecorder(can_channel)
    sock = Path(tempfile.mkdtemp(prefix="cdps-hil-ctl-")) / "cdpsd.sock"
    t0 = time.monotonic()
    sim = SimProcess(CONFIG_PATH, MODULE_TRACE)
    daemon = Daemon(CONFIG_PATH, sock, MODULE_TRACE)   # concurrently: the boot-up wait covers the sim
    try:
        sim.wait_ready()
        RESULTS["sim_ready_s"] = time.monotonic() - t0
        line = daemon.wait_ready()
        RESULTS["daemon_ready_s"] = time.monotonic() - t0
        assert "start-up fault" not in line, f"daemon start-up fault: {line}\n{daemon.proc.tail()}"
        yield Rig(bus, sim, daemon)
    finally:
        try:
            RESULTS["sim_plant"] = sim.plant()     # its CPU load and time dilation, for the README
        except Exception as exc:                   # the sim died: say so, keep the teardown going
            RESULTS["sim_plant"] = repr(exc)
        RESULTS["daemon_exit"] = daemon.stop()
        RESULTS["sim_exit"] = sim.stop()
        bus.close()
        write_candump(bus.frames, MODULE_TRACE / "bus.log", can_channel, bus.wall_offset)
        RESULTS.update(frames=len(bus.frames), kernel_drops=bus.dropped, module_s=time.monotonic() - t0)
        (OUT / "results.json").write_text(json.dumps(RESULTS, indent=1, default=str))


@pytest.fixture(autouse=True)
def bus_trace(rig: Rig, hil_trace_dir: Path, can_channel: str):
    """Each test's frames as candump .log in its trace directory."""
    mark = rig.bus.mark()
    yield
    write_candump(rig.bus.since(mark), hil_trace_dir / "bus.log", can_channel, rig.bus.wall_offset)


# ----------------------------------------------------------------------------- helpers
def reported(frames) -> dict[int, tuple[float, float, int]]:
    """The last TPDO1 of each drive in ``frames``: node -> (rest length m, tension N, statusword)."""
    last = {}
    for fb in tpdo_feedback(frames, NODE_IDS):
        last[fb.node_id] = fb
    assert set(last) == set(NODE_IDS), f"TPDOs of drives {sorted(last)} only, expected {NODE_IDS}"
    return {n: (SCALES[n].length_from_counts(fb.counts), SCALES[n].tension_from_permille(fb.permille),
                fb.statusword) for n, fb in last.items()}


def fk_from_bus(frames):
    """Pose by forward kinematics of the drives' REPORTED positions and torques: geometric length
    = rest length (0x6064 counts) x (1 + T/EA), T from the torque actual 0x6077."""
    rep = reported(frames)
    lengths = [rep[n][0] * (1.0 + rep[n][1] / EA[i]) for i, n in enumerate(NODE_IDS)]
    res = forward_kinematics(MODEL.geo, lengths)
    return res.pose, rep, res.residual_m


def recent(rig: Rig, seconds: float):
    return rig.bus.after(time.monotonic() - seconds)


def settled_fk(rig: Rig, timeout_s: float, tol_rad: float = math.radians(0.01)):
    """FK of the reported positions once two readings 0.25 s apart agree (the joint at rest)."""
    window = max(0.2, 4.0 / RATE_HZ)

    def once():
        time.sleep(0.25)
        return fk_from_bus(recent(rig, window))[0]
    prev = once()
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        cur = once()
        if all(abs(a - b) < tol_rad for a, b in zip(cur[:3], prev[:3])) and abs(cur[3] - prev[3]) < 5e-6:
            return fk_from_bus(recent(rig, window))
        prev = cur
    raise AssertionError(f"the reported positions did not settle within {timeout_s:.0f} s: {prev}")


def enable_frames(frames) -> list:
    return [r for r in rpdo_frames(frames, NODE_IDS) if r[2] & ENABLED_CW == ENABLED_CW and not r[2] & 0x80]


def assert_pose_close(a: dict, b: dict, what: str) -> None:
    for k in ("roll_rad", "pitch_rad", "yaw_rad"):
        assert abs(a[k] - b[k]) < TOL_RAD, f"{what}: {k} {math.degrees(a[k]):.4f} vs {math.degrees(b[k]):.4f} deg"
    assert abs(a["lift_m"] - b["lift_m"]) < 5e-5, f"{what}: lift {a['lift_m'] * 1e3:.4f} vs {b['lift_m'] * 1e3:.4f} mm"


# ----------------------------------------------------------------------------- the tests
def test_boots_disabled_holding_nothing(rig: Rig) -> None:
    st = rig.status()
    assert st["state"] == "DISABLED" and st["pretensioned"] is False, st["state_reason"]
    assert st["faults"] == [] and st["active_fault"] is None
    assert all(d["cia402_state"] != "Operation enabled" for d in st["drives"]), st["drives"]
    assert all(d["heartbeat_ok"] for d in st["drives"]), st["drives"]
    assert not enable_frames(rig.bus.frames), "the daemon enabled a drive before being asked"
    # the joint hangs at home with the pretension: reported by the drives and by the status
    _, rep, _ = fk_from_bus(recent(rig, 1.0))
    for n, (_, t, _) in rep.items():
        assert abs(t - PRETENSION_N) < PRETENSION_TOL_N, f"drive {n}: {t:.2f} N at boot"
    info = rig.daemon.call("info")
    assert info["protocol"] == 1 and info["mode"] != "sim", info
    RESULTS["boot"] = {"tensions_reported_n": [rep[n][1] for n in NODE_IDS], "info_mode": info["mode"]}


def test_move_before_pretension_is_refused_and_says_how(rig: Rig) -> None:
    before = rig.status()
    e = rig.refused("move", {"roll_rad": math.radians(5)})
    assert e.code == "refused" and "not pretensioned" in e.message and "cdpsctl pretension" in e.message, e
    after = rig.status()
    assert after["state"] == "DISABLED" and after["move"]["id"] == before["move"]["id"]
    RESULTS.setdefault("refusals", {})["not_pretensioned"] = e.message


def test_bad_input_changes_nothing(rig: Rig) -> None:
    before = rig.status()
    mark = rig.bus.mark()
    bad = [b"hello\n", b"\xff\xfe\n", b"{}\n", b'{"v":2,"cmd":"status"}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":NaN}}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":1e308}}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":"5deg"}}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":0.05,"speed":1.5}}\n',
           b'{"v":1,"cmd":"move","args":{"roll_rad":0.05,"roll_rad":0.06}}\n',
           b'{"v":1,"cmd":"move","args":{}}\n',
           b'{"v":1,"cmd":"enable","args":{"now":1}}\n', b'{"v":1,"cmd":"selfdestruct"}\n',
           b'{"v":1,"cmd":"pretension","args":{"tension_n":100}}\n']
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(CMD_S)
    s.connect(str(rig.daemon.sock))
    f = s.makefile("rb")
    msgs = {}
    for line in bad:
        s.sendall(line)
        r = json.loads(f.readline())
        assert r["ok"] is False and r["error"]["message"], (line, r)
        msgs[line.decode("latin-1").strip()] = r["error"]
    s.sendall(b'{"v":1,"cmd":"status","pad":"' + b"x" * 70000 + b'"}\n')
    assert json.loads(f.readline())["error"]["code"] == "too_large"
    s.close()
    speed = msgs['{"v":1,"cmd":"move","args":{"roll_rad":0.05,"speed":1.5}}']
    assert speed["field"] == "args.speed" and "1" in speed["message"], speed
    e = msgs['{"v":1,"cmd":"move","args":{"roll_rad":"5deg"}}']
    assert e["field"] == "args.roll_rad", e
    after = rig.status()
    assert after["state"] == before["state"] == "DISABLED" and not after["pretensioned"]
    assert after["move"]["id"] == before["move"]["id"] and after["faults"] == []
    assert after["pose_planned"] == before["pose_planned"]
    assert all(d["cia402_state"] != "Operation enabled" for d in after["drives"])
    assert rig.daemon.call("info")["protocol"] == 1      # still serving
    assert not enable_frames(rig.bus.since(mark)), "bad input enabled a drive"
    RESULTS["bad_input"] = {k: v.get("message") for k, v in list(msgs.items())[:8]}


def test_enable_holds_position_but_motion_still_needs_pretension(rig: Rig) -> None:
    rig.daemon.call("enable", timeout_s=CMD_S)
    st = wait_for(lambda: (s := rig.status()) and all(d["cia402_state"] == "Operation enabled"
                                                       for d in s["drives"]) and s, 5 * TIME_SCALE, "drives enabled")
    assert st["state"] == "HOLDING" and not st["pretensioned"]
    # enabled drives are sent their own actual positions (hold): RPDO target == TPDO position
    # once the enable transient has decayed (the dynamic plant: the drum yields while the servo's
    # integrator takes the load over), within SETTLE_S of plant time x the time dilation
    def on_target():
        frames = recent(rig, max(0.3, 5.0 / RATE_HZ))
        rp = {r[1]: r for r in enable_frames(frames)}
        fb = {f.node_id: f for f in tpdo_feedback(frames, NODE_IDS)}
        if set(rp) != set(NODE_IDS) or set(fb) != set(NODE_IDS):
            return None
        off = {n: rp[n][3] - fb[n].counts for n in NODE_IDS}
        return off if all(abs(v) <= 2 for v in off.values()) else None
    t0 = time.monotonic()
    try:
        off = wait_for(on_target, PLANT_TIME_SCALE * SETTLE_S + 2.0 * TIME_SCALE, "RPDO targets on the TPDO positions")
    finally:
        RESULTS["enable_settle_s"] = time.monotonic() - t0
    assert all(abs(v) <= 2 for v in off.values()), off
    e = rig.refused("move", {"roll_rad": math.radians(5)})
    assert e.code == "refused" and "cdpsctl pretension" in e.message, e


def test_pretension_reaches_ready_with_measured_tensions(rig: Rig) -> None:
    t0 = time.monotonic()
    res = rig.daemon.call("pretension", timeout_s=CMD_S * 3)
    took = time.monotonic() - t0
    st = wait_for(lambda: (s := rig.status())["state"] == "READY" and s, 5 * TIME_SCALE, "READY")
    assert st["pretensioned"] is True
    assert len(res["tensions_n"]) == 4
    for i, t in enumerate(res["tensions_n"]):
        assert abs(t - PRETENSION_N) <= PRETENSION_TOL_N, f"cable {i + 1}: {t:.2f} N in the reply"
    for i, t in enumerate(st["tensions_measured_n"]):
        assert abs(t - PRETENSION_N) <= PRETENSION_TOL_N + TENSION_LSB_N, f"cable {i + 1}: {t:.2f} N measured"
    # the same, independently, from the torques the drives report on the bus
    pose, rep, _ = settled_fk(rig, 5 * TIME_SCALE)
    tens = [rep[n][1] for n in NODE_IDS]
    for n, t in zip(NODE_IDS, tens):
        assert abs(t - PRETENSION_N) <= PRETENSION_TOL_N + TENSION_LSB_N, f"drive {n}: {t:.2f} N on the bus"
    assert abs(pose.roll_rad) < TOL_RAD and abs(pose.pitch_rad) < TOL_RAD and abs(pose.yaw_rad) < TOL_RAD, pose
    RESULTS["pretension"] = {"seconds": took, "reply": res, "tensions_status_n": st["tensions_measured_n"],
                             "tensions_bus_n": tens, "pose_bus": pose._asdict()}


def test_every_refusal_names_its_limit_and_changes_nothing(rig: Rig) -> None:
    before = rig.status()
    assert before["state"] == "READY"
    mark = rig.bus.mark()
    msgs = {}
    # `cdpsctl move --roll 40deg`: the schema names the tilt limit
    e = rig.refused("move", {"roll_rad": math.radians(40)})
    assert e.code == "invalid" and "tilt limit" in e.message and "limits.max_tilt" in e.message, e
    assert "18" in e.message, e
    msgs["roll_40deg"] = e.message
    e = rig.refused("move", {"roll_rad": math.radians(15), "pitch_rad": math.radians(15)})
    assert "limits.max_tilt" in e.message, e
    # relative increments each in range, the target beyond the tilt limit: the loop refuses
    e = rig.refused("move", {"roll_rad": math.radians(14), "pitch_rad": math.radians(14), "relative": True})
    assert e.code == "refused" and "tilt" in e.message and "limits.max_tilt" in e.message, e
    assert re.search(r"\d+\.\d+ deg", e.message), e
    msgs["relative_tilt"] = e.message
    # inside every per-axis range, but a cable leaves [floor, ceiling] along the planned move
    t0 = time.monotonic()
    e = rig.refused("move", {"roll_rad": math.radians(17), "yaw_rad": math.radians(40), "lift_m": 0.070})
    RESULTS["tension_refusal_reply_s"] = time.monotonic() - t0
    assert e.code == "refused", e
    m = re.search(r"cable ([1-4]) tension (-?\d+\.\d+) N (below|above) limits\.tension_(floor|ceiling) "
                  r"(\d+\.\d+) N.* at t=(\d+\.\d+) s", e.message)
    assert m, f"the tension refusal must name cable, value, limit and time: {e.message!r}"
    assert (m.group(3), m.group(4)) in (("below", "floor"), ("above", "ceiling")), e.message
    msgs["tension"] = e.message
    e = rig.refused("move", {"lift_m": 0.080})
    assert e.field == "args.lift_m" and "limits.lift" in e.message, e
    e = rig.refused("move", {"roll_rad": 0.01, "speed": 1.5})
    assert e.field == "args.speed", e
    msgs["speed"] = e.message
    e = rig.refused("reset")
    assert e.code == "refused", e
    time.sleep(0.3)
    after = rig.status()
    assert after["state"] == "READY" and after["pretensioned"] and after["faults"] == []
    assert after["move"]["id"] == before["move"]["id"]
    assert after["pose_planned"] == pytest.approx(before["pose_planned"], abs=1e-12)
    # nothing moved: the RPDO targets stayed where they were
    rp = rpdo_frames(rig.bus.since(mark), NODE_IDS)
    assert len(rp) >= 4 * 3, f"only {len(rp)} RPDOs during the refusals"
    for n in NODE_IDS:
        targets = {r[3] for r in rp if r[1] == n}
        assert max(targets) - min(targets) <= 1, f"drive {n}: targets moved {min(targets)}..{max(targets)}"
    RESULTS.setdefault("refusals", {}).update(msgs)


def test_move_5deg_roll_lands_within_0_05deg_by_reported_positions(rig: Rig) -> None:
    target = math.radians(5.0)
    t0 = time.monotonic()
    res = rig.daemon.call("move", {"roll_rad": target}, timeout_s=CMD_S)
    t_reply = time.monotonic() - t0
    assert res["duration_s"] > 0 and res["target"]["roll_rad"] == pytest.approx(target)
    st = rig.wait_move_end(res["move_id"], res["duration_s"] + 10 * TIME_SCALE)
    assert st["move"]["result"] == "arrived" and st["state"] == "READY", st["move"]
    pose, rep, resid = settled_fk(rig, 5 * TIME_SCALE)
    err = pose.roll_rad - target
    RESULTS["move_5deg"] = {"reply_s": t_reply, "duration_s": res["duration_s"], "total_s": time.monotonic() - t0,
                            "roll_bus_deg": math.degrees(pose.roll_rad), "landing_error_deg": math.degrees(err),
                            "pitch_bus_deg": math.degrees(pose.pitch_rad), "yaw_bus_deg": math.degrees(pose.yaw_rad),
                            "lift_bus_mm": pose.lift_m * 1e3, "fk_residual_m": resid,
                            "tensions_bus_n": [rep[n][1] for n in NODE_IDS]}
    assert abs(err) < TOL_RAD, f"landed at {math.degrees(pose.roll_rad):.4f} deg (error {math.degrees(err):.4f})"
    assert abs(pose.pitch_rad) < TOL_RAD and abs(pose.yaw_rad) < TOL_RAD, pose
    assert abs(pose.lift_m - res["target"]["lift_m"]) < 5e-5, (pose.lift_m, res["target"])
    for n in NODE_IDS:
        assert CFG.limits.tension_floor_n < rep[n][1] < CFG.limits.tension_ceiling_n, rep
    # the status snapshot: pose_measured (the daemon's own FK) close to pose_planned and to ours
    st = rig.status()
    assert st["pose_measured"] is not None
    assert_pose_close(st["pose_measured"], st["pose_planned"], "pose_measured vs pose_planned")
    assert_pose_close(st["pose_measured"], pose._asdict(), "pose_measured vs FK of the bus")
    RESULTS["move_5deg"].update(status_measured=st["pose_measured"], status_planned=st["pose_planned"])


def test_stop_mid_move_halts_between_start_and_target(rig: Rig) -> None:
    start = rig.status()["pose_planned"]["roll_rad"]
    target = math.radians(-5.0)
    assert start == pytest.approx(math.radians(5.0), abs=1e-9)
    t0 = time.monotonic()
    res = rig.daemon.call("move", {"roll_rad": target, "speed": 0.25}, timeout_s=CMD_S)
    RESULTS["stop_move_reply_s"] = time.monotonic() - t0
    assert res["duration_s"] > 1.0, res
    # stop once the planned roll has covered a third of the way
    trigger = start + (target - start) / 3.0
    st = wait_for(lambda: (s := rig.status())["pose_planned"]["roll_rad"] <= trigger and s,
                  res["duration_s"] + 5 * TIME_SCALE, "a third of the way", every_s=0.02)
    assert st["state"] == "MOVING" and st["move"]["id"] == res["move_id"] and st["move"]["active"], st["move"]
    t_stop = time.monotonic()
    rig.daemon.call("stop", timeout_s=CMD_S)
    st = rig.wait_move_end(res["move_id"], 10 * TIME_SCALE)
    assert st["move"]["result"] == "stopped" and st["state"] == "READY", st["move"]
    pose, rep, _ = settled_fk(rig, 5 * TIME_SCALE)
    roll = pose.roll_rad
    margin = math.radians(0.5)
    RESULTS["stop"] = {"start_deg": math.degrees(start), "target_deg": math.degrees(target),
                       "trigger_deg": math.degrees(trigger), "stopped_bus_deg": math.degrees(roll),
                       "stop_to_end_s": time.monotonic() - t_stop, "move_duration_s": res["duration_s"]}
    assert target + margin < roll < start - margin, f"stopped at {math.degrees(roll):.3f} deg: not between"
    st = rig.status()
    assert_pose_close(st["pose_measured"], pose._asdict(), "pose_measured vs FK of the bus (stopped)")
    assert_pose_close(st["pose_measured"], st["pose_planned"], "pose_measured vs pose_planned (stopped)")
    assert not st["move"]["active"] and st["state"] == "READY"


def test_move_in_fault_is_refused_until_reset(rig: Rig) -> None:
    n0 = len(rig.status()["faults"])
    rig.sim.command("inject snap 2")
    st = wait_for(lambda: (s := rig.status())["state"] == "FAULT" and s, 5 * TIME_SCALE, "FAULT after a snap")
    assert len(st["faults"]) > n0 and st["active_fault"]["code"] == "tension_low", st["active_fault"]
    e = rig.refused("move", {"roll_rad": 0.0})
    assert e.code == "refused" and "FAULT" in e.message and "cdpsctl reset" in e.message, e
    RESULTS.setdefault("refusals", {})["fault"] = e.message
    e = rig.refused("pretension")
    assert "FAULT" in e.message, e
    st2 = rig.status()
    assert st2["state"] == "FAULT" and st2["active_fault"] == st["active_fault"]  # never clears itself
    rig.sim.command("clear")
    rig.daemon.call("reset", timeout_s=CMD_S)
    st = wait_for(lambda: (s := rig.status())["state"] == "DISABLED" and s, 5 * TIME_SCALE, "DISABLED after reset")
    assert not st["pretensioned"] and st["active_fault"] is None
    e = rig.refused("move", {"roll_rad": 0.0})
    assert "cdpsctl pretension" in e.message, e
