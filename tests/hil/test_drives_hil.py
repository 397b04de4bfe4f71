"""HIL: the CiA 402 master (drivers/cia402.py, in this pytest process) and the simulated drives
(``python -m drivers.sim``, one process for all four drives, shared by the tests of this
module) over a real kernel's SocketCAN vcan interface. Run by ``tools/hil``.

Each test resets the drives (NMT reset node), clears the sim's faults, starts a fresh master
whose bus trace (candump ``.log``) goes to the test's trace directory, and checks what the
master sees. In the emulated guest Python is 15-30x slower: the cycle period and the
heartbeat timing are stretched there (``PERIOD_S``, ``HB_SCALE``); the checks are the same.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import can
import pytest

from controller.config import load_config, master_settings, model_from_joint
from controller.model.kinematics import Pose
from controller.model.statics import elastic_equilibrium, solve_statics
from drivers import power as pw
from drivers.cia402 import Cia402Master
from drivers.sim.truth import load_truth

from .conftest import DEFAULT_READY_TIMEOUT_S, IN_GUEST, REPO_ROOT, TIME_SCALE
from .rig import PLANT_TIME_SCALE, TRACE_ROOT, SimProcess

CONFIG_PATH = REPO_ROOT / "config" / "joint.yaml"
CFG = load_config(CONFIG_PATH)
MODEL = model_from_joint(CFG.joint)
NODE_IDS = tuple(d.node_id for d in CFG.drives.nodes)

PERIOD_S = 0.04 if IN_GUEST else 0.01          # CSP cycle: 25 Hz in the guest, 100 Hz on a host
HB_SCALE = 5.0 if IN_GUEST else 1.0            # heartbeat periods/timeouts stretched in the guest
DRIVES = replace(
    CFG.drives,
    master_heartbeat_period_s=CFG.drives.master_heartbeat_period_s * HB_SCALE,
    drive_consumer_timeout_s=CFG.drives.drive_consumer_timeout_s * HB_SCALE,
    drive_heartbeat_period_s=CFG.drives.drive_heartbeat_period_s * HB_SCALE,
    drive_heartbeat_timeout_s=CFG.drives.drive_heartbeat_timeout_s * HB_SCALE,
    boot_timeout_s=CFG.drives.boot_timeout_s * TIME_SCALE,
    sdo_timeout_s=CFG.drives.sdo_timeout_s * TIME_SCALE,
    state_timeout_s=CFG.drives.state_timeout_s * TIME_SCALE,
)
COMMAND_TIMEOUT_S = 10.0 * TIME_SCALE
# the servo's settling after a load step (plant seconds): 20 integral times of its PI velocity loop
SETTLE_S = 20 * max(d.servo.integral_time_s for d in load_truth(CONFIG_PATH).drives)
TENSION_RESOLUTION_N = CFG.drives.nodes[0].rated_torque_nm / 1000 / CFG.drives.nodes[0].drum_radius_m
FRICTION_N = max(d.coulomb_nm * d.gear_ratio / c.drum_radius_m          # the motor's Coulomb friction,
                 for d, c in zip(load_truth(CONFIG_PATH).drives, CFG.joint.cables))  # as a tension


def servo_tension_transient_n(step_m: float) -> float:
    """Largest deviation (N) of a reported tension from the cable's while the drives follow a
    stream whose targets move by up to ``step_m`` of rest length per SYNC. A CSP drive ramps
    to each target over the interpolation period (0x60C2 = PERIOD_S, PERIOD_S / k of plant
    time in the dilated sim) and its slope is the velocity feed-forward: when a SYNC comes
    late (the stream's loop behind) the ramp ends and the feed-forward drops to 0, and the next
    target restarts it, a velocity step of dw = step / (r/gear) / ramp. The velocity loop
    answers a step with Kv dw of motor torque (the drum's acceleration plus the loop's error),
    and a stop and a restart in succession, before the drum has caught up, add up to 2 Kv dw;
    as a tension that is 2 Kv dw / (r/gear). The reported torque is that torque (filtered)."""
    ramp = PERIOD_S / PLANT_TIME_SCALE
    worst = 0.0
    for d, c in zip(load_truth(CONFIG_PATH).drives, CFG.joint.cables):
        rg = c.drum_radius_m / d.gear_ratio
        worst = max(worst, 2.0 * d.servo.velocity_gain_nm_s * (step_m / rg / ramp) / rg)
    return worst


@pytest.fixture(scope="module")
def sim(can_channel: str):
    """The sim drives process (rig.SimProcess: fault commands on stdin, ``states()`` per node)."""
    proc = SimProcess(CONFIG_PATH, TRACE_ROOT / "test_drives_hil" / "_sim_process", channel=can_channel,
                      cmd_timeout_s=COMMAND_TIMEOUT_S)
    proc.wait_ready(DEFAULT_READY_TIMEOUT_S, nodes=NODE_IDS)
    yield proc
    rc = proc.stop()
    assert rc == 0, f"sim exited with {rc}; last output:\n{proc.proc.tail()}"


class Loop:
    """The controller's loop stand-in: poll + send at PERIOD_S on the monotonic clock."""

    def __init__(self, master: Cia402Master) -> None:
        self.m = master
        self.next_s = time.monotonic()
        self.cycles = 0
        self.behind = 0

    def cycle(self, rest=None, torque=None):
        self.next_s += PERIOD_S
        now = time.monotonic()
        if self.next_s < now + 0.5 * PERIOD_S:   # behind: no burst, leave the drives half a period
            self.next_s = now + 0.5 * PERIOD_S
            self.behind += 1
        time.sleep(self.next_s - now)
        now = time.monotonic()
        fb = self.m.poll(now)
        if rest is None:
            rest = [f.rest_length_m for f in fb]
        self.m.send(now, rest, torque if torque is not None else [0.0] * 4)
        self.cycles += 1
        return now, fb

    def until(self, done, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            now, fb = self.cycle()
            if done(fb):
                return now, fb
        raise AssertionError(f"{what} not within {timeout_s:.1f} s; states "
                             f"{[f.state for f in self.m.feedback]}; events {self.m.events()[-12:]}")


@pytest.fixture
def master(sim: SimProcess, can_channel: str, socketcan_bus_factory, hil_trace_dir: Path):
    """A started master (NMT reset node first: drives back to power-on state, faults cleared)."""
    sim.command("clear")
    bus = socketcan_bus_factory()
    bus.send(can.Message(arbitration_id=0x000, data=bytes([0x81, 0]), is_extended_id=False, check=True))
    time.sleep(0.2 * TIME_SCALE)
    bus_cfg = replace(CFG.bus, interface="socketcan", channel=can_channel)
    m = Cia402Master(master_settings(replace(CFG, drives=DRIVES, bus=bus_cfg)), PERIOD_S,
                     trace_path=str(hil_trace_dir / "master_bus.log"))
    try:
        m.start()
        yield m
    finally:
        m.close()
    assert (hil_trace_dir / "master_bus.log").stat().st_size > 0


def enable(master: Cia402Master) -> Loop:
    loop = Loop(master)
    master.request_power("enabled")
    loop.until(lambda fb: master.power_state().reached, DRIVES.state_timeout_s * 4, "Operation enabled")
    assert master.power_state().error is None
    return loop


def rest_and_torque(pose: Pose) -> tuple[list[float], list[float], tuple[float, ...]]:
    """The controller's command for a pose: rest lengths with the elastic correction, torque
    feedforward (N*m) and the statics tensions (N)."""
    st = solve_statics(MODEL, pose)
    rest = [L / (1 + t / ea) for L, t, ea in zip(st.lengths_m, st.tensions_n, MODEL.axial_rigidity_n)]
    torque = [t * d.drum_radius_m / d.gear_ratio for t, d in zip(st.tensions_n, CFG.drives.nodes)]
    return rest, torque, st.tensions_n


# ---------------------------------------------------------------------------------------- tests
def test_boot_all_four_drives_to_operation_enabled(master: Cia402Master, sim: SimProcess) -> None:
    loop = enable(master)
    _, fb = loop.cycle()
    assert [f.state for f in fb] == [pw.OPERATION_ENABLED] * 4
    assert all(f.nmt_state == "operational" and f.heartbeat_ok and not f.fault for f in fb)
    assert all(f.tpdo_count > 0 for f in fb)
    # the sim drives start at the home pose: 23.5 N in every cable (torque resolution 0.21 N)
    for f in fb:
        assert f.tension_n == pytest.approx(23.5, abs=TENSION_RESOLUTION_N + 0.05), f
    status = sim.states()
    assert sorted(status) == list(NODE_IDS)
    for s in status.values():
        assert s["state"] == "Operation_enabled" and s["nmt"] == "operational" and s["mode"] == "8", s


def test_stream_1000_csp_cycles_of_a_smooth_profile(master: Cia402Master, sim: SimProcess,
                                                    hil_trace_dir: Path) -> None:
    loop = enable(master)
    home_rest, home_torque, _ = rest_and_torque(MODEL.home)
    # the enable transient of the dynamic plant (enabled without a torque offset, the drum yields
    # until the servo's integrator carries the cable): hold with the feed-forward for the servo's
    # settling time (plant seconds) x the sim's time dilation before the profile starts
    settle_end = time.monotonic() + PLANT_TIME_SCALE * SETTLE_S
    while time.monotonic() < settle_end:
        _, fb = loop.cycle(None, home_torque)
    _, fb = loop.cycle(None, home_torque)
    start = [f.rest_length_m for f in fb]
    n_profile, n_hold = 1000, 60

    def pose_at(k: int) -> Pose:  # one smooth loop in roll/pitch, back to home
        s = k / n_profile
        a = math.sin(math.pi * s) ** 2                  # 0 -> 1 -> 0 envelope, zero slope at ends
        return Pose(0.06 * a * math.sin(2 * math.pi * s), 0.04 * a * (1 - math.cos(2 * math.pi * s)),
                    0.03 * a, 0.05)

    rows = []
    max_step = 0.0
    prev = None
    for k in range(n_profile + n_hold):
        rest, torque, tens = rest_and_torque(pose_at(min(k, n_profile)))
        if k < 50:   # blend from where the drives are (counts quantisation) into the profile
            w = (k + 1) / 50
            rest = [(1 - w) * s0 + w * r for s0, r in zip(start, rest)]
        now, fb = loop.cycle(rest, torque)
        if prev is not None:
            max_step = max(max_step, max(abs(a - b) for a, b in zip(rest, prev)))
        prev = rest
        rows.append((now, list(rest), [f.rest_length_m for f in fb], [f.tension_n for f in fb],
                     [f.state for f in fb], list(tens)))
    # following: the feedback trails the command by the CSP pipeline (RPDO applied at the next
    # SYNC, interpolated over one period, reported at the SYNC after): a few cycles of motion.
    lag_tol = 8 * max_step + 5e-6
    worst = 0.0
    for i in range(5, len(rows)):
        fb_rest = rows[i][2]
        recent = [rows[j][1] for j in range(max(0, i - 8), i + 1)]
        err = max(min(abs(fb_rest[c] - r[c]) for r in recent) for c in range(4))
        worst = max(worst, err)
    # during the motion the reported tensions are those of the elastic equilibrium of the
    # reported rest lengths, apart from the motor's friction, the torque resolution and the
    # servo's transient torque (servo_tension_transient_n: the drums are driven, not static)
    guess = MODEL.home
    worst_t = 0.0
    for row in rows[10::10]:
        pose, tens, _ = elastic_equilibrium(MODEL, row[2], guess)
        guess = pose
        worst_t = max(worst_t, max(abs(a - b) for a, b in zip(row[3], tens)))
    # settled at the end: exactly on the command (1 count = 0.96 um) with the model's tensions
    _, fb_end = loop.cycle(home_rest, rest_and_torque(MODEL.home)[1])
    missed = [f.missed_total for f in master.feedback]
    (hil_trace_dir / "stream_summary.json").write_text(json.dumps({
        "cycles": loop.cycles, "period_s": PERIOD_S, "behind_cycles": loop.behind,
        "max_command_step_m": max_step, "worst_following_error_m": worst,
        "following_tolerance_m": lag_tol, "worst_tension_error_n": worst_t,
        "servo_tension_transient_n": servo_tension_transient_n(max_step), "missed_tpdo": missed,
        "late_tpdo": [f.late_total for f in master.feedback],
        "end_rest_error_m": [f.rest_length_m - r for f, r in zip(fb_end, home_rest)],
        "end_tension_n": [f.tension_n for f in fb_end]}, indent=1))
    assert loop.cycles >= n_profile + n_hold
    left = [(k, s) for k, (*_, s, _) in enumerate(rows) if k and s != [pw.OPERATION_ENABLED] * 4]
    assert not left, (f"a drive left Operation enabled at cycle {left[0][0]}: {left[0][1]}; events "
                      f"{[e for e in master.events() if e.kind not in ('tpdo_missed', 'info')][:12]}")
    assert not any(f.fault for f in master.feedback)
    assert worst <= lag_tol, f"worst following error {worst * 1e6:.1f} um > {lag_tol * 1e6:.1f} um"
    dyn_n = servo_tension_transient_n(max_step)
    t_tol = FRICTION_N + TENSION_RESOLUTION_N + 0.3 + dyn_n
    assert worst_t <= t_tol, (f"tension error {worst_t:.2f} N > {t_tol:.2f} N (friction {FRICTION_N:.2f}, "
                              f"resolution {TENSION_RESOLUTION_N:.2f}, model 0.3, servo transient {dyn_n:.2f})")
    for f, r in zip(fb_end, home_rest):
        assert f.rest_length_m == pytest.approx(r, abs=3e-6)
        assert f.tension_n == pytest.approx(23.5, abs=TENSION_RESOLUTION_N + 0.4)
    # A TPDO counts as missed when it is not in by the next cycle. On a host that is rare; in
    # the emulated guest the processes stall now and then (scheduling of 2 emulated CPUs).
    allowed = (0.15 if IN_GUEST else 0.05) * loop.cycles
    assert max(missed) <= allowed, f"missed TPDOs {missed} of {loop.cycles} cycles (allowed {allowed:.0f})"


def test_heartbeat_loss_is_detected_within_the_timeout(master: Cia402Master, sim: SimProcess,
                                                       hil_trace_dir: Path) -> None:
    loop = enable(master)
    for _ in range(5):
        loop.cycle()
    master.events()
    sim.command("inject heartbeat_stop 2")
    t_inject = time.monotonic()
    timeout = DRIVES.drive_heartbeat_timeout_s
    lost = []
    deadline = t_inject + timeout + 3 * DRIVES.drive_heartbeat_period_s + 2.0 * TIME_SCALE
    while not lost and time.monotonic() < deadline:
        loop.cycle()
        lost = [e for e in master.events() if e.kind == "heartbeat_lost"]
    assert lost, "the master did not declare drive 2's heartbeat lost"
    assert [e.node_id for e in lost] == [2], lost
    fb2 = master.feedback[1]
    assert not fb2.heartbeat_ok
    age = lost[0].time_s - fb2.last_heartbeat_s
    (hil_trace_dir / "heartbeat_summary.json").write_text(json.dumps({
        "timeout_s": timeout, "declared_after_last_heartbeat_s": age,
        "declared_after_inject_s": lost[0].time_s - t_inject, "period_s": PERIOD_S}, indent=1))
    # declared once the heartbeat is `timeout` late, and no later than one cycle after that
    assert timeout <= age <= timeout + 2 * PERIOD_S + 0.1 * TIME_SCALE, f"declared after {age:.3f} s"
    assert all(f.heartbeat_ok for f in master.feedback if f.node_id != 2)
    sim.command("clear heartbeat_stop 2")
    loop.until(lambda fb: fb[1].heartbeat_ok, 5 * DRIVES.drive_heartbeat_period_s + 2 * TIME_SCALE,
               "heartbeat back")
    assert any(e.kind == "heartbeat_back" and e.node_id == 2 for e in master.events())


def test_emcy_reaches_the_master_as_a_named_fault(master: Cia402Master, sim: SimProcess) -> None:
    loop = enable(master)
    loop.cycle()
    master.events()
    sim.command("inject emcy 3 0x4310")
    _, fb = loop.until(lambda fb: fb[2].fault, 50 * PERIOD_S + 2 * TIME_SCALE, "drive 3 in Fault")
    emcy = fb[2].last_emcy
    assert emcy is not None and emcy.error_code == 0x4310
    assert emcy.name == "Excess temperature drive" and emcy.drive_error_code == 0x4310
    assert "generic" in emcy.register_bits
    events = [e for e in master.events() if e.kind == "emcy"]
    assert any(e.node_id == 3 and "0x4310" in e.text and "Excess temperature drive" in e.text for e in events)
    assert fb[2].state == pw.FAULT
    assert [f.state for i, f in enumerate(fb) if i != 2] == [pw.OPERATION_ENABLED] * 3
    # fault reset: back to Switch on disabled, with EMCY 0x0000
    master.fault_reset()
    loop.until(lambda fb: fb[2].state == pw.SWITCH_ON_DISABLED, DRIVES.state_timeout_s * 4, "fault reset")
    loop.until(lambda fb: fb[2].last_emcy.error_code == 0, 50 * PERIOD_S + TIME_SCALE, "EMCY 0x0000")


def _settled(loop: Loop, what: str):
    """Cycle (each target = the drive's reported position: the drums may creep, their
    integrators hold the torque) until no reported tension has moved by more than the
    resolution for the servo's settling time SETTLE_S (x the dilation); the feedback."""
    hold_s = PLANT_TIME_SCALE * SETTLE_S
    ref, since = None, time.monotonic()
    deadline = since + 30 * TIME_SCALE
    while time.monotonic() < deadline:
        _, fb = loop.cycle()
        cur = [f.tension_n for f in fb]
        if ref is None or any(abs(a - b) > TENSION_RESOLUTION_N + 0.05 for a, b in zip(cur, ref)):
            ref, since = cur, time.monotonic()
        elif time.monotonic() - since >= hold_s:
            return fb
    raise AssertionError(f"{what}: feedback not settled within {30 * TIME_SCALE:.0f} s")


def _true_tension(sim: SimProcess, node: int) -> float:
    return float(sim.states()[node]["tension"].rstrip("N"))


def test_snapped_cable_and_tension_spike_show_in_the_feedback(master: Cia402Master, sim: SimProcess) -> None:
    """Snap cable 1 and add a 60 N spike to drive 4's reading: the platform swings to where the
    other cables hold it (a dynamic plant: the tensions change), so the oracles are the sim's
    true drum tension (a spike adds exactly 60 N to the *reading*, the mechanics unchanged) and,
    after the clear (the cable replaced, docs/plant.md), the controller's elastic equilibrium of
    the reported rest lengths (the statics, an implementation independent of the plant's)."""
    loop = enable(master)
    sim.command("inject snap 1")
    sim.command("inject spike 4 60")
    loop.until(lambda fb: abs(fb[0].tension_n) < 0.5 and fb[3].tension_n > 60,
               50 * PERIOD_S + 2 * TIME_SCALE, "snap and spike in the TPDOs")
    fb = _settled(loop, "after the snap")
    assert abs(fb[0].tension_n) <= FRICTION_N + TENSION_RESOLUTION_N     # the unloaded drum
    assert _true_tension(sim, 1) == 0.0
    true4 = _true_tension(sim, 4)
    assert fb[3].tension_n - true4 == pytest.approx(60.0, abs=FRICTION_N + TENSION_RESOLUTION_N + 0.05)
    sim.command("clear")
    fb = _settled(loop, "after the clear")
    assert sim.plant().get("repairing") == "-", "the replaced cable is still being drawn in"
    _, tens, _ = elastic_equilibrium(MODEL, [f.rest_length_m for f in fb], MODEL.home)
    for f, t in zip(fb, tens):
        assert f.tension_n == pytest.approx(t, abs=FRICTION_N + TENSION_RESOLUTION_N + 0.3), (
            [f.tension_n for f in fb], list(tens))
        assert CFG.limits.tension_floor_n < f.tension_n < CFG.limits.tension_ceiling_n


MASTER_SCRIPT = r"""
import json, sys, time
from dataclasses import replace
from controller.config import load_config, master_settings
from drivers.cia402 import Cia402Master
a = json.loads(sys.argv[1])
cfg = load_config(a["config"])
drives = replace(cfg.drives, **a["drives"])
bus_cfg = replace(cfg.bus, interface="socketcan", channel=a["channel"])
m = Cia402Master(master_settings(replace(cfg, drives=drives, bus=bus_cfg)), a["period"], trace_path=a["trace"])
m.start()
m.request_power("enabled")
t_next = time.monotonic()
announced = False
while True:
    now = time.monotonic()
    fb = m.poll(now)
    m.send(now, [f.rest_length_m for f in fb], [0.0] * 4)
    if not announced and m.power_state().reached:
        print("MASTER ENABLED", flush=True)
        announced = True
    t_next += a["period"]
    time.sleep(max(0.0, t_next - time.monotonic()))
"""


def test_master_killed_drives_quick_stop_by_consumer_heartbeat(
        sim: SimProcess, start_process, socketcan_bus_factory, can_channel: str,
        hil_trace_dir: Path) -> None:
    sim.command("clear")
    master_hb_id = 0x700 + DRIVES.master_node_id
    listener = socketcan_bus_factory(can_filters=[{"can_id": 0x080, "can_mask": 0x780, "extended": False},
                                                  {"can_id": master_hb_id, "can_mask": 0x7FF, "extended": False}])
    reset = socketcan_bus_factory()
    reset.send(can.Message(arbitration_id=0x000, data=bytes([0x81, 0]), is_extended_id=False, check=True))
    time.sleep(0.2 * TIME_SCALE)
    drives = {k: getattr(DRIVES, k) for k in (
        "master_heartbeat_period_s", "drive_consumer_timeout_s", "drive_heartbeat_period_s",
        "drive_heartbeat_timeout_s", "boot_timeout_s", "sdo_timeout_s", "state_timeout_s")}
    args = json.dumps({"config": str(CONFIG_PATH), "drives": drives, "channel": can_channel,
                       "period": PERIOD_S, "trace": str(hil_trace_dir / "master_bus.log")})
    # The killed master cannot flush its own trace: this process records SYNC, EMCY and the
    # master's heartbeat for the whole test in bus_sync_emcy_hb.log (kernel timestamps).
    with can.Logger(str(hil_trace_dir / "bus_sync_emcy_hb.log")) as trace:
        proc = start_process(["-c", MASTER_SCRIPT, args], ready=r"^MASTER ENABLED",
                             timeout_s=DEFAULT_READY_TIMEOUT_S + 60 * TIME_SCALE, name="master")
        for n, s in sim.states().items():
            assert s["state"] == "Operation_enabled", (n, s)
        last_hb = None
        while (msg := listener.recv(0.0)) is not None:   # start-up frames: logged, not awaited
            trace.on_message_received(msg)
            if msg.arbitration_id == master_hb_id:
                last_hb = msg.timestamp
        proc.popen.kill()                        # SIGKILL: no close(), no disable, no heartbeat
        t_kill = time.monotonic()
        proc.popen.wait()
        got: dict[int, float] = {}
        after_hb: dict[int, float] = {}
        timeout = DRIVES.drive_consumer_timeout_s
        deadline = t_kill + timeout + DRIVES.master_heartbeat_period_s + 2.0 * TIME_SCALE
        while len(got) < 4 and time.monotonic() < deadline:
            msg = listener.recv(0.1)
            if msg is None:
                continue
            trace.on_message_received(msg)
            if msg.arbitration_id == master_hb_id:
                last_hb = msg.timestamp          # (a heartbeat sent just before the kill)
                continue
            node = msg.arbitration_id - 0x080
            if node in NODE_IDS and len(msg.data) == 8 and msg.data[0] == 0x30 and msg.data[1] == 0x81:
                got.setdefault(node, time.monotonic() - t_kill)
                if last_hb is not None:
                    after_hb.setdefault(node, msg.timestamp - last_hb)
    assert sorted(got) == list(NODE_IDS), f"EMCY 0x8130 only from {sorted(got)}"
    # each drive reacts once the master's heartbeat is `timeout` late, and promptly after that
    slack = 0.5 if IN_GUEST else 0.1
    assert sorted(after_hb) == list(NODE_IDS), "no master heartbeat seen before the kill"
    for node, dt in after_hb.items():
        assert timeout <= dt <= timeout + slack, f"node {node}: EMCY 0x8130 {dt:.3f} s after the last " \
                                                 f"master heartbeat (consumer timeout {timeout:g} s)"
    for n, s in sim.states().items():
        assert s["state"] == "Quick_stop_active", (n, s)
        assert "0x8130" in s["emcy"]
    (hil_trace_dir / "kill_summary.json").write_text(json.dumps(
        {"emcy_8130_after_kill_s": got, "emcy_8130_after_last_master_heartbeat_s": after_hb,
         "consumer_timeout_s": timeout}, indent=1))
