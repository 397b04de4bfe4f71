"""HIL tests of commissioning (issue 13): the daemon ``cdpsd --config`` on the real kernel's vcan
against simulated drives started with a drive profile (``python -m drivers.sim --profile F``):

(i)   a fixed PDO mapping equal to the wanted one: commissioned without a PDO write;
(ii)  a fixed mapping that differs (no target position, no torque actual): refused at start-up,
      the daemon's error listing every difference on every node;
(iii) no 0x60C2: the cycle period goes to 0x1006;
(iv)  no 0x60B2: no torque feed-forward on those drives (6-byte RPDOs on the bus);
(v)   mixed directions (1/-1/1/-1) with CiA 402 torque signs, nodes 2 and 4 wired the other way
      round (profile torque_reversed): commissioned with drives.nodes[i].torque_polarity -1 on
      them, refused naming cable 2 ("torque polarity?") without it;
(vi)  a drive that reboots (its counter restarts, a 28 mm encoder offset): homed by fixture,
      pretension and the 5 deg roll, then drive 2 reboots: re-commissioned by the running daemon
      (operational again, its drive limits held), not homed; `reset` brings the daemon back to
      DISABLED without a restart, pretension still refused (not homed); after a restart (the
      reboot marked the homing file invalid): pretension refused;
the daemon runs as with real drives (homing.trust_zero_length false: it starts not homed and is
homed with ``home --fixture``, the simulated joint powering on at home under the pretension);
each commissioned case followed by pretension and a 5 deg roll that must land within 0.05 deg
by the simulator's OWN pose (its plant's ``status`` line), not by the master's account. Plus error
frames written on vcan by a raw socket reaching the master as named events, bus-off as a fault.

One sim + one daemon per case (started concurrently). Figures go to
``out/hil-commissioning/results.json``; logs and bus traces under the trace root.
"""
from __future__ import annotations

import json
import math
import re
import socket
import struct
import tempfile
import time
from pathlib import Path

import pytest
import yaml

from .conftest import IN_GUEST, REPO_ROOT, TIME_SCALE
from .rig import (
    GUEST_SCHED_ALLOWANCE_S,
    TRACE_ROOT,
    BusRecorder,
    Daemon,
    SimProcess,
    tpdo_timeout_cycles,
    wait_for,
    write_config,
)

OUT = REPO_ROOT / "out" / "hil-commissioning"
MODULE_TRACE = TRACE_ROOT / "test_commissioning_hil"
RATE_HZ = 25.0 if IN_GUEST else 100.0      # the guest is emulated (15-30x slower, 5x more when the
                                           # host is shared): 25 Hz wall = 500 Hz in plant time (rig.PLANT_TIME_SCALE)
HB_SCALE = 5.0 if IN_GUEST else 1.0


def _hb_timeout_extra() -> float:
    """Factor on the (scaled) drive heartbeat timeout so that it covers one heartbeat period
    plus the scheduling allowance of both ends in the guest: the sim may send a heartbeat up to
    S late and the daemon's loop read it up to S late (timeout >= period + 2 S; the configured
    4 periods, 1 s there, are below 0.25 + 2 x 0.5 s: once declared lost at exactly 1 s)."""
    if not IN_GUEST:
        return 1.0
    from controller.config import load_config
    d = load_config(REPO_ROOT / "config" / "joint.yaml").drives
    need = HB_SCALE * d.drive_heartbeat_period_s + 2 * GUEST_SCHED_ALLOWANCE_S
    return max(1.0, need / (HB_SCALE * d.drive_heartbeat_timeout_s))
CMD_S = 10.0 * TIME_SCALE
TOL_DEG = 0.05
NODE_IDS = (1, 2, 3, 4)
RESULTS: dict = {"guest": IN_GUEST, "rate_hz": RATE_HZ}

PROFILES = {
    "fixed_equal": {"name": "fixed-equal", "rpdo": {"mapping": [0x6040, 0x607A, 0x60B2], "fixed": True},
                    "tpdo": {"mapping": [0x6041, 0x6064, 0x6077], "fixed": True}},
    "fixed_differs": {"name": "fixed-differs", "rpdo": {"mapping": [0x6040, 0x60B2], "fixed": True},
                      "tpdo": {"mapping": [0x6041, 0x6064], "fixed": True}},
    "no_60c2": {"name": "no-60C2", "absent": [0x60C2]},
    "no_60b2": {"name": "no-60B2", "absent": [0x60B2]},
    "loses_zero": {"name": "loses-zero", "encoder_offset": 30000, "lose_zero_on_power_cycle": True},
    "reversed_24": {"name": "torque-reversed-2-4", "torque_reversed": [2, 4]},
}


def _config() -> Path:
    return write_config(
        OUT / "joint-hil-commissioning.yaml", rate_hz=RATE_HZ, hb_scale=HB_SCALE, trust_zero=False,
        hb_timeout_extra=_hb_timeout_extra(),
        tpdo_timeout_cycles=tpdo_timeout_cycles(RATE_HZ), miss_limit=250 if IN_GUEST else 10,
        pretension_timeout_s=10.0 * min(TIME_SCALE, 3.0), postmortem_dir=OUT / "postmortem",
        overrides={"trajectory.check_step": "40 ms", "trajectory.stability_step": "200 ms",
                   "interlocks.following_error": "4 mm"} if IN_GUEST else None)


def _config_polarity() -> Path:
    """The case-(v) configuration: nodes 2 and 4 declared wired the other way round."""
    data = yaml.safe_load(_config().read_text())
    for i in (1, 3):
        data["drives"]["nodes"][i]["torque_polarity"] = -1
    p = OUT / "joint-hil-commissioning-polarity.yaml"      # beside _config(): relative paths hold
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


class ProfiledSim(SimProcess):
    """SimProcess with ``--profile FILE``."""

    def __init__(self, config_path: Path, profile_path: Path, log_dir: Path, name: str) -> None:
        super().__init__(config_path, log_dir, name, cmd_timeout_s=10.0 * TIME_SCALE,
                         extra_args=["--profile", str(profile_path)])

    def pose_deg(self) -> dict[str, float]:
        """The simulator's own plant pose (its ``status`` plant line), in degrees."""
        line = next(x for x in self.command("status") if x.startswith("STATUS plant:"))
        kv = dict(m.groups() for m in re.finditer(r"(\w+)=(-?[\d.]+)", line))
        return {k: math.degrees(float(kv[k])) for k in ("roll", "pitch", "yaw")}


def _start(case: str, cfg_path: Path | None = None):
    OUT.mkdir(parents=True, exist_ok=True)
    cfg_path = cfg_path or _config()
    prof = OUT / f"profile-{case}.yaml"
    prof.write_text(yaml.safe_dump(PROFILES[case]))
    log_dir = MODULE_TRACE / case
    sock = Path(tempfile.mkdtemp(prefix=f"cdps-hil-com-{case}-")) / "cdpsd.sock"
    sim = ProfiledSim(cfg_path, prof, log_dir, f"sim-{case}")
    daemon = Daemon(cfg_path, sock, log_dir, name=f"cdpsd-{case}")
    return sim, daemon


def _stop(sim, daemon) -> None:
    daemon.stop()
    sim.stop()


def _commission_pretension_roll(case: str, bus: BusRecorder, cfg_path: Path | None = None) -> dict:
    sim, daemon = _start(case, cfg_path)
    out: dict = {}
    try:
        ready = sim.wait_ready()
        assert f"profile={PROFILES[case]['name']}" in ready, ready
        line = daemon.wait_ready()
        assert "start-up fault" not in line, f"{case}: {line}\n{daemon.proc.tail()}"
        daemon.wait_serving(("DISABLED",))
        log = "\n".join(daemon.proc.lines())
        out["commissioned"] = [x for x in daemon.proc.lines() if "commissioned (" in x and "drivers.cia402" in x]
        assert len(out["commissioned"]) == 4, log[-3000:]
        out["homing"] = daemon.home_fixture()
        out.update(_pretension_roll(sim, daemon, bus))
        out["log"] = log
        return out
    finally:
        _stop(sim, daemon)


def _pretension_roll(sim, daemon, bus: BusRecorder) -> dict:
    """Enable, pretension, roll 5 deg: the simulator's own pose within TOL_DEG."""
    out: dict = {}
    daemon.call("enable", timeout_s=CMD_S)
    wait_for(lambda: all(d["cia402_state"] == "Operation enabled" for d in daemon.status()["drives"]),
             5 * TIME_SCALE, "drives enabled")
    mark = bus.mark()
    res = daemon.call("pretension", timeout_s=CMD_S * 3)
    out["pretension_n"] = res["tensions_n"]
    wait_for(lambda: daemon.status()["state"] == "READY", 5 * TIME_SCALE, "READY")
    mv = daemon.call("move", {"roll_rad": math.radians(5.0)}, timeout_s=CMD_S)
    st = wait_for(lambda: (s := daemon.status())["move"]["id"] == mv["move_id"] and not s["move"]["active"]
                  and s, mv["duration_s"] + 10 * TIME_SCALE, "move end")
    assert st["move"]["result"] == "arrived" and st["state"] == "READY", st["move"]
    time.sleep(1.0 * max(1.0, TIME_SCALE / 10))            # settle
    pose = sim.pose_deg()
    out["pose_sim_deg"] = pose
    assert abs(pose["roll"] - 5.0) <= TOL_DEG, pose
    assert abs(pose["pitch"]) <= TOL_DEG and abs(pose["yaw"]) <= TOL_DEG, pose
    out["rpdo_lengths"] = sorted({len(d) for t, cid, d in bus.since(mark) if 0x201 <= cid <= 0x204})
    return out


@pytest.fixture(scope="module")
def bus(can_channel: str):
    MODULE_TRACE.mkdir(parents=True, exist_ok=True)
    b = BusRecorder(can_channel)
    yield b
    b.close()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps(RESULTS, indent=1, default=str))


def test_i_fixed_mapping_equal_to_the_wanted_one(bus: BusRecorder) -> None:
    r = _commission_pretension_roll("fixed_equal", bus)
    # read before write: "0 written" is impossible (mode etc. differ), but no PDO object is named
    assert "RPDO1 mapping [" not in r["log"] and "TPDO1 mapping [" not in r["log"]
    assert r["rpdo_lengths"] == [8]
    RESULTS["fixed_equal"] = {k: v for k, v in r.items() if k != "log"}


def test_ii_fixed_mapping_that_differs_is_refused_listing_every_node(bus: BusRecorder) -> None:
    sim, daemon = _start("fixed_differs")
    try:
        sim.wait_ready()
        line = daemon.wait_ready()
        assert "start-up fault" in line, line
        time.sleep(0.5)
        log = "\n".join(daemon.proc.lines())
        for n in NODE_IDS:
            assert re.search(rf"drive node {n} \(cable {n}\): RPDO1 .*read-only.*missing 0x607A target position", log), log[-4000:]
            assert re.search(rf"drive node {n} \(cable {n}\): TPDO1 .*missing 0x6077 torque actual", log), log[-4000:]
        assert "8 finding(s)" in log
        # nothing was started: no RPDO ever on the bus from this daemon
        assert all(s["nmt"] == "pre-operational" for s in sim.states().values())
        RESULTS["fixed_differs"] = [x for x in daemon.proc.lines() if "drive node" in x][:12]
    finally:
        _stop(sim, daemon)


def test_iii_no_60c2_uses_1006(bus: BusRecorder) -> None:
    r = _commission_pretension_roll("no_60c2", bus)
    assert all("cycle from 0x1006" in x for x in r["commissioned"]), r["commissioned"]
    RESULTS["no_60c2"] = {k: v for k, v in r.items() if k != "log"}


def test_iv_no_60b2_means_no_torque_feed_forward(bus: BusRecorder) -> None:
    r = _commission_pretension_roll("no_60b2", bus)
    assert all("torque feed-forward OFF (no 0x60B2)" in x for x in r["commissioned"]), r["commissioned"]
    assert r["rpdo_lengths"] == [6], r["rpdo_lengths"]
    RESULTS["no_60b2"] = {k: v for k, v in r.items() if k != "log"}


def test_vi_a_drive_that_reboots_needs_homing_again(bus: BusRecorder) -> None:
    case = "loses_zero"
    sim, daemon = _start(case)
    daemon2 = None
    out: dict = {}
    try:
        sim.wait_ready()
        assert "start-up fault" not in daemon.wait_ready()
        st = daemon.wait_serving(("DISABLED",))
        assert st["homing"]["homed"] is False, st["homing"]        # real-drive mode: no homing yet
        rep = daemon.request("pretension")
        assert not rep["ok"] and rep["error"]["code"] == "not_homed", rep
        assert "cdpsctl home --fixture" in rep["error"]["message"], rep
        out["homing"] = daemon.home_fixture()
        out["first"] = _pretension_roll(sim, daemon, bus)
        # off (in the loaded emulated guest a drive may take longer than drives.state_timeout to
        # leave Operation enabled: the reply then says so, and the daemon disables them anyway)
        out["disable"] = daemon.request("disable", timeout_s=CMD_S)
        wait_for(lambda: all(d["cia402_state"] != "Operation enabled" for d in daemon.status()["drives"]),
                 20 * TIME_SCALE, "drives disabled")
        sim.command("inject reboot 2")                                    # drive 2 power-cycles
        st = wait_for(lambda: (s := daemon.status())["homing"]["homed"] is False and s, 5 * TIME_SCALE,
                      "not homed after the reboot")
        assert "drive node 2" in st["homing"]["how"] and "rebooted" in st["homing"]["how"], st["homing"]
        out["after_reboot"] = st["homing"]["how"]
        rep = daemon.request("pretension")
        assert not rep["ok"] and rep["error"]["code"] in ("not_homed", "refused"), rep
        # the running daemon re-commissions it (the start-up plan again, NMT start) ...
        st = wait_for(lambda: (s := daemon.status())["drives"][1]["nmt_state"] == "operational"
                      and s["drives"][1]["drive_limits"] and s, 10 * TIME_SCALE, "drive 2 re-commissioned")
        # ... and a reset, not a restart, brings the joint back to DISABLED, still not homed
        if st["state"] == "FAULT":
            rep = daemon.request("reset", timeout_s=CMD_S)
            assert rep["ok"], rep
        st = daemon.wait_serving(("DISABLED",))
        assert st["homing"]["homed"] is False, st["homing"]
        rep = daemon.request("pretension")
        assert not rep["ok"] and rep["error"]["code"] == "not_homed", rep
        out["after_reset"] = st["state"]
        # a new daemon on the same state directory: the reboot marked the homing file invalid
        daemon.stop()
        sock2 = Path(tempfile.mkdtemp(prefix="cdps-hil-com-vi-")) / "cdpsd.sock"
        daemon2 = Daemon(daemon.config_path, sock2, MODULE_TRACE / case, name=f"cdpsd-{case}-2",
                         state_dir=daemon.state_dir)
        assert "start-up fault" not in daemon2.wait_ready()
        st = wait_for(lambda: (s := daemon2.status())["state"] == "DISABLED" and "checking" not in s["homing"]["how"]
                      and s, 5 * TIME_SCALE, "homing file checked")
        assert st["homing"]["homed"] is False and "drive node 2" in st["homing"]["how"], st["homing"]
        assert "rebooted" in st["homing"]["how"], st["homing"]
        out["after_restart"] = st["homing"]["how"]
        # the documented refusal: the joint (left at the 5 deg roll) must be homed again first
        rep = daemon2.request("pretension")
        assert not rep["ok"] and rep["error"]["code"] == "not_homed" and "drive node 2" in rep["error"]["message"], rep
        RESULTS["reboot"] = out
    finally:
        if daemon2 is not None:
            daemon2.stop()
        _stop(sim, daemon)


def test_v_mixed_directions_with_cia402_torque_signs(bus: BusRecorder) -> None:
    r = _commission_pretension_roll("reversed_24", bus, _config_polarity())
    assert all(abs(t - 23.5) <= 1.0 for t in r["pretension_n"]), r["pretension_n"]
    RESULTS["reversed_24"] = {k: v for k, v in r.items() if k != "log"}
    # the same drives with the default configuration: refused at start-up, naming the cable
    sim, daemon = _start("reversed_24")
    try:
        sim.wait_ready()
        daemon.wait_ready()
        st = daemon.wait_serving(("FAULT",))
        af = st["active_fault"]
        assert af["code"] == "torque_polarity" and af["cable"] == "2", af
        assert re.search(r"cable 2 reads -\d+\.\d N: torque polarity\?", af["cause"]), af["cause"]
        RESULTS["reversed_24"]["refusal"] = af["cause"]
    finally:
        _stop(sim, daemon)


def test_error_frames_on_vcan_reach_the_master_named(can_channel: str) -> None:
    import can

    from controller.config import load_config, master_settings
    from drivers.base import DriveError
    from drivers.cia402 import Cia402Master

    cfg = load_config(_config())
    m = Cia402Master(master_settings(cfg), 1.0 / RATE_HZ)        # opens vcan0 with kernel filters
    raw = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    raw.bind((can_channel,))
    try:
        m._start_unconfigured(time.monotonic())

        def inject(class_bits: int, data: bytes) -> None:
            raw.send(struct.pack("=IB3x8s", 0x20000000 | class_bits, 8, data))
        inject(0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0]))           # controller: TX error-passive
        ev = wait_for(lambda: (m.poll(time.monotonic()), [e for e in m.events() if e.kind == "can_error"])[1],
                      5 * TIME_SCALE, "error-passive event")
        assert "TX error-passive" in ev[0].text, ev
        inject(0x040, bytes(8))                                     # bus-off
        end = time.monotonic() + 5 * TIME_SCALE
        with pytest.raises(DriveError) as ei:
            while time.monotonic() < end:
                m.poll(time.monotonic())
                time.sleep(0.01)
        assert ei.value.code == "E_CAN_BUS_OFF" and "bus-off" in str(ei.value)
        RESULTS["error_frames"] = {"passive": ev[0].text, "bus_off": str(ei.value)}
        assert isinstance(m.bus, can.BusABC)
    finally:
        raw.close()
        m.close()
