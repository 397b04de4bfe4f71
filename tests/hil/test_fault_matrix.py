"""HIL fault matrix (issue 5): the daemon ``cdpsd`` on vcan0 against the simulated drives in
their own process (``python -m drivers.sim``, faults injected on its stdin), every fault while
the joint is holding (READY) and while it is moving. Run by ``tools/hil`` (``tools/fault_report``
runs it and renders ``docs/fault-report.md`` from the per-scenario JSON results).

Processes (few and long-lived: a Python process costs ~15 s of imports in the emulated guest):
one sim process and one daemon for the whole module (the daemon is restarted only after the
SIGKILL scenarios), a raw-socket bus recorder thread in this pytest process (it keeps recording
when the daemon is killed; kernel filters keep the flooder's ids out), and short-lived
import-free helper processes (flooder, CPU hogs). The test talks JSON to the daemon's Unix
socket through ``controller.service.client.Client`` (no cdpsctl processes). The sim, daemon, recorder,
configuration writer and frame decoding are tests/hil/rig.py's.

For each scenario, with T = 1/control.rate (the cycle) and S = the scheduling allowance
(0.1 s on a host, 0.5 s in the emulated guest: the sim's stdin thread, the guest's 2 emulated
CPUs), the checks are:

(1) detection time = fault.time_s (the daemon's cycle time, CLOCK_MONOTONIC shared by every
    process of the kernel) - t_inject (this process, just before the fault command is written)
    against a bound derived from the configuration:
      heartbeat_stop   drive_heartbeat_timeout + T + S    (and >= timeout - heartbeat period)
      emcy             2T + S       (EMCY and the Fault statusword are read in the next cycle)
      spike            (N + 1)T + S (the TPDO of the next SYNC carries the added torque; a
                       tension faults on the N-th consecutive sample outside the window,
                       N = interlocks.tension_samples)
      snap             (N + 1)T + k t_r + S: the drive reports its motor torque, which after the snap
                       decays through the unloaded drum's velocity loop (J / Kv), the velocity
                       filter and the torque-actual filter; t_r = (J/Kv + 1/(2 pi f_v) +
                       1/(2 pi f_t)) ln(T0 / floor), from the sim's truth (= the configuration),
                       T0 = the cable's pretension, in plant time: x k = PLANT_TIME_SCALE
      stall            t_fe + 3T + S, t_fe = first time along the planned trajectory (ruckig,
                       plan_offline, IK + statics) at which the stalled cable's rest length has
                       moved interlocks.following_error away from where it stalled
      tpdo_stop        (tpdo_timeout_cycles + 2) T + S
      sigkill          drive_consumer_timeout + master_heartbeat_period + S (the drives'
                       EMCY 0x8130 in the bus trace; the daemon cannot record anything)
      cpu_hog          (deadline_miss_limit + 1) * (ceil(C99 / idle) + 1) * hog period + S from
                       the hogs' start (the loop runs only in the hogs' idle windows, and a
                       cycle that begins part-way into one needs one window more; C99 = the
                       cycle's compute p99 in the phase the hogs hit: from the status before
                       them at rest, from one during the move when moving). The first cause is
                       a race the host's load decides, and each valid one is accepted with its
                       own reaction: deadline_misses or stall (soft: hold; the drives may then
                       quick-stop by their consumer heartbeat), or the drives' consumer
                       heartbeat EMCY 0x8130 / heartbeat_lost (hard: every drive quick-stopped,
                       not before drive_consumer_timeout - master_heartbeat_period, resp.
                       drive_heartbeat_timeout - drive_heartbeat_period). The bound holds for
                       every cause: the miss counter trips by then whichever came first.
      garbage, flood, disconnect: no fault expected (observed for OBSERVE_S)
(2) the reaction class (soft -> hold, hard -> quick stop, drives -> quick stop by consumer
    heartbeat) from the fault entry and the drives' CiA 402 states in the sim, and the state;
(3) from the recorded bus trace, every RPDO the daemon sent: rest length within the
    workspace-derived range (interlocks.output_bounds), step per cycle within the velocity
    bound for every frame with controlword enable operation, torque offset within the ceiling;
(4) the ``faults`` history has the entry (code, class, cause, drive/cable) and its post-mortem
    CSV exists, names the fault and covers the fault time;
(5) ``reset`` (when in FAULT) and a new ``pretension`` bring the joint back to READY (after a
    snap the sim first replaces the cable: docs/plant.md; the test waits until it is drawn in).

Results: one JSON per scenario in ``out/fault-matrix/results`` (written even when a check
fails), the whole bus trace as candump ``.log`` in ``out/hil-traces/test_fault_matrix/``.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from controller.config import drive_scales, load_config, model_from_joint
from controller.control.interlocks import output_bounds
from controller.control.trajectory import MotionState, plan_offline
from controller.model.kinematics import Pose
from controller.model.statics import solve_statics
from controller.runtime.accounting import STATS_WINDOW
from controller.runtime.telemetry import read_csv
from controller.service.client import CommandFailed
from drivers.sim.faults import FAULT_NAMES
from drivers.sim.truth import load_truth

from . import rig as hil
from .conftest import CHANNEL, DEFAULT_READY_TIMEOUT_S, IN_GUEST, REPO_ROOT, TIME_SCALE, HilProcess
from .rig import (
    CAN_RAW_FILTER,
    PLANT_TIME_SCALE,
    SOL_CAN_RAW,
    BusRecorder,
    Daemon,
    SimProcess,
    popen_python,
    rpdo_frames,
)

OUT = REPO_ROOT / "out" / "fault-matrix"
RESULTS = Path(os.environ.get("CDPS_FAULT_RESULTS", OUT / "results"))
TRACE_DIR = hil.TRACE_ROOT / "test_fault_matrix"

RATE_HZ = 25.0 if IN_GUEST else 100.0      # the guest is emulated (15-30x slower; at 50 Hz the
                                           # sim's plant step, up to 27 ms, cannot keep up)
T = 1.0 / RATE_HZ
S = 0.5 if IN_GUEST else 0.1               # scheduling allowance (see the module docstring)
HB_SCALE = 5.0 if IN_GUEST else 1.0        # heartbeat periods/timeouts stretched in the guest
HB_TIMEOUT_EXTRA = 3.0 if IN_GUEST else 1.0  # drive heartbeat timeout 12 periods there: the sim
                                           # process is slow (emulated) and shares 2 CPUs
# the drives' consumer timeout of the master heartbeat, in the guest 6 master periods: a guest
# process is at times descheduled for over a second by the host (a loop stall of 1.17 s gave
# EMCY 0x8130 at the 3-period timeout in a pretension between scenarios)
CONSUMER_TIMEOUT_OVERRIDE = {"drives.drive_consumer_timeout": "3000 ms"} if IN_GUEST else {}
# trajectory limits beyond the sim's time dilation (rig.write_config divides them by
# PLANT_TIME_SCALE k: real speeds in plant time, 1/k of them in wall time, where the CSP
# pipeline lags ~3 cycles): none
VEL_SCALE = 1.0
FE_M = 3e-3 if IN_GUEST else 1e-3          # interlocks.following_error: guest stalls of 100+ ms
TPDO_TIMEOUT_CYCLES = hil.tpdo_timeout_cycles(RATE_HZ)
MISS_LIMIT = 25 if IN_GUEST else 10        # consecutive deadline misses -> soft fault
MISS_LIMIT_B = 8                           # the restarted daemon (after SIGKILL), for the CPU hog
                                           # (3 tripped without a hog in the guest: bursts of late cycles)
OBSERVE_S = 3.0 if IN_GUEST else 1.5       # no-fault scenarios: watched this long
CMD_TIMEOUT_S = 10.0 * TIME_SCALE
MOVE_ROLL_RAD = math.radians(10.0)
MOVE_SPEED = 1.0 if IN_GUEST else 0.15     # of the limits: guest 30 deg/s in plant time (a 14 s
                                           # move in wall time at k = 20), host 4.5 deg/s
SPIKE_N = 150.0                            # 23.5 N + 150 N > limits.tension_ceiling 150 N
FLOOD_ID = 0x010                           # above NMT, below SYNC: wins every arbitration

FAULTS = ("heartbeat_stop", "emcy", "snap", "spike", "stall", "tpdo_stop", "garbage", "flood",
          "disconnect", "sigkill", "cpu_hog")
PHASES = ("holding", "moving")
# The faulted drive's CiA 402 state after a hard fault's quick stop (the sim's fault reaction is
# immediate, so Fault reaction active does not last): a drive whose heartbeat or TPDOs stopped,
# or whose cable snapped or reads a spike, still takes its RPDOs and quick-stops; an EMCY puts it
# in Fault, which a quick stop does not leave; a stalled motor either is quick-stopped on the
# controller's following error or faults first on its own (0x8611).
FAULTED_DRIVE_STATES = {
    "heartbeat_stop": ("Quick_stop_active",), "tpdo_stop": ("Quick_stop_active",),
    "snap": ("Quick_stop_active",), "spike": ("Quick_stop_active",),
    "emcy": ("Fault",), "stall": ("Quick_stop_active", "Fault"),
}


# ----------------------------------------------------------------------------- configuration
def write_config(path: Path, miss_limit: int = MISS_LIMIT) -> Path:
    """config/joint.yaml for vcan0 at RATE_HZ with scaled timeouts and limits (rig.write_config)."""
    return hil.write_config(
        path, rate_hz=RATE_HZ, hb_scale=HB_SCALE, hb_timeout_extra=HB_TIMEOUT_EXTRA, limits_scale=VEL_SCALE,
        tpdo_timeout_cycles=TPDO_TIMEOUT_CYCLES, miss_limit=miss_limit,
        pretension_timeout_s=10.0 * min(TIME_SCALE, 3.0), postmortem_dir=OUT / "postmortem",
        overrides={**CONSUMER_TIMEOUT_OVERRIDE, "control.status_rate": f"{min(RATE_HZ, 50.0):g} Hz",
                   "interlocks.following_error": f"{FE_M * 1e3:g} mm",
                   # at 25 Hz the whole move is checked at the cycle (one sample per cycle fits the slack)
                   "trajectory.check_step": f"{max(10.0, 1000.0 / RATE_HZ):g} ms"})


CONFIG_PATH = write_config(OUT / "joint-fault-matrix.yaml")
CONFIG_B = write_config(OUT / "joint-fault-matrix-b.yaml", MISS_LIMIT_B)
CFG = load_config(CONFIG_PATH)
MODEL = model_from_joint(CFG.joint)
NODE_IDS = tuple(n.node_id for n in CFG.drives.nodes)
SCALES = drive_scales(CFG)
BOUNDS = output_bounds(CFG, MODEL, T)
DRV = CFG.drives
SIM_TPDO_STOP = "tpdo_stop" in FAULT_NAMES


# the servo's settling after a load step (plant seconds): 20 integral times of its PI velocity loop
SETTLE_S = 20 * max(d.servo.integral_time_s for d in load_truth(CONFIG_PATH).drives)


def snap_response_s(drive_index: int) -> float:
    """t_r of the snap bound (module docstring), plant seconds: the reported motor torque's
    decay from the pretension to limits.tension_floor once the drum is unloaded, bounded by the
    sum of the chain's time constants (drum on the velocity loop, velocity and torque filters)."""
    d = load_truth(CONFIG_PATH).drives[drive_index]
    tau = (d.inertia_kg_m2 / d.servo.velocity_gain_nm_s + 1.0 / (2 * math.pi * d.servo.velocity_filter_hz)
           + 1.0 / (2 * math.pi * d.servo.torque_filter_hz))
    return tau * math.log(CFG.joint.pretension_n / CFG.limits.tension_floor_n)


# ----------------------------------------------------------------------------- setpoint check
def check_setpoints(frames) -> dict:
    """(3): decode every RPDO (8 bytes on 0x200+node) and check it against the output bounds:
    rest length in [rest_min, rest_max] (+ 1 count), torque offset |tq| <= ceiling torque
    (+ 1 per mille), step from the previous target <= step_max (+ 1 count) whenever the frame
    commands enable operation (the drive follows it)."""
    index = {n: i for i, n in enumerate(NODE_IDS)}
    prev: list[float | None] = [None] * 4
    n_rpdo, viol = 0, []
    worst = {"rest_margin_m": math.inf, "step_max_m": 0.0, "torque_max_nm": 0.0}
    for t, node, cw, counts, tq in rpdo_frames(frames, NODE_IDS):
        i = index[node]
        n_rpdo += 1
        sc = SCALES[i]
        q = 1.0 / sc.counts_per_m
        rest = sc.length_from_counts(counts)
        # CiA 402: the torque offset is motor torque, + toward increasing counts. A taut cable
        # pulls its drum toward paying out (+direction counts), so the torque that holds it is
        # toward -direction: holding = -direction x wire, in [0, ceiling] (+ 1 per mille)
        per_mille_nm = CFG.drives.nodes[i].rated_torque_nm / 1000.0
        hold_nm = -CFG.drives.nodes[i].direction * tq * per_mille_nm
        ceiling_nm = CFG.limits.tension_ceiling_n * CFG.joint.cables[i].drum_radius_m / CFG.drives.nodes[i].gear_ratio
        margin = min(rest - BOUNDS.rest_min_m[i], BOUNDS.rest_max_m[i] - rest)
        worst["rest_margin_m"] = min(worst["rest_margin_m"], margin)
        worst["torque_max_nm"] = max(worst["torque_max_nm"], hold_nm)
        if margin < -q:
            viol.append(f"t={t:.3f} node {NODE_IDS[i]}: rest {rest * 1e3:.4f} mm outside "
                        f"[{BOUNDS.rest_min_m[i] * 1e3:.4f}, {BOUNDS.rest_max_m[i] * 1e3:.4f}] mm")
        if not -per_mille_nm <= hold_nm <= ceiling_nm + per_mille_nm:
            viol.append(f"t={t:.3f} node {NODE_IDS[i]}: torque offset {tq} per mille (direction "
                        f"{CFG.drives.nodes[i].direction}) is a holding torque of {hold_nm:.4f} N*m, "
                        f"outside [0, {ceiling_nm:.4f}] N*m")
        if cw & 0x0F == 0x0F and not cw & 0x80 and prev[i] is not None:
            step = abs(rest - prev[i])
            worst["step_max_m"] = max(worst["step_max_m"], step)
            if step > BOUNDS.step_max_m[i] + q:
                viol.append(f"t={t:.3f} node {NODE_IDS[i]}: step {step * 1e3:.4f} mm above "
                            f"{BOUNDS.step_max_m[i] * 1e3:.4f} mm per cycle")
        prev[i] = rest
    return {"rpdo_frames": n_rpdo, "violations": viol[:20], "violation_count": len(viol),
            "worst": worst}


# ----------------------------------------------------------------------------- processes
def start_daemon(sock: Path, log_dir: Path, name: str, config: Path = CONFIG_PATH) -> Daemon:
    """cdpsd on vcan0 (log level WARNING: the loop thread pays for every log line, and in the
    guest INFO lines cost cycles); returns once its socket answers DISABLED or FAULT."""
    daemon = Daemon(config, sock, log_dir, name, log_level="WARNING", cmd_timeout_s=CMD_TIMEOUT_S)
    daemon.wait_serving(("DISABLED", "FAULT"))
    return daemon


HELPER_FLOOD = r"""
import socket, struct, sys, time
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind((sys.argv[1],))
frame = struct.pack("=IB3x8s", int(sys.argv[2]), 8, b"\xff" * 8)
end = time.monotonic() + float(sys.argv[3]); n = 0; nobuf = 0
print("FLOOD RUNNING", flush=True)
while time.monotonic() < end:
    try:
        for _ in range(100):
            s.send(frame)
        n += 100
    except OSError:
        nobuf += 1; time.sleep(0.0005)
print(f"FLOOD DONE frames={n} nobufs={nobuf}", flush=True)
"""

HELPER_HOG = r"""
import os, sys, time
cpu, prio, on_s, off_s, total = (int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]),
                                 float(sys.argv[4]), float(sys.argv[5]))
os.sched_setaffinity(0, {cpu})
print(f"HOG ARMED cpu={cpu}", flush=True)
sys.stdin.readline()                    # "go"
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio)); pol = f"SCHED_FIFO {prio}"
except OSError as e:
    pol = f"SCHED_OTHER ({e.strerror})"
print(f"HOG RUNNING cpu={cpu} {pol}", flush=True)
end = time.monotonic() + total
while time.monotonic() < end:
    t = time.monotonic() + on_s
    while time.monotonic() < t:
        pass
    time.sleep(off_s)
print("HOG DONE", flush=True)
"""


# ----------------------------------------------------------------------------- the rig
@dataclass
class Rig:
    sim: SimProcess
    daemon: Daemon
    bus: BusRecorder
    sock: Path
    log_dir: Path
    restarts: int = 0
    helpers: list = field(default_factory=list)
    hog_end_cycle: int | None = None   # the daemon's cycle count when the last CPU hog stopped

    def restart_daemon(self) -> None:
        self.restarts += 1
        self.daemon = start_daemon(self.sock, self.log_dir, f"cdpsd-{self.restarts}", CONFIG_B)
        self.hog_end_cycle = None      # a new daemon's statistics hold none of the old one's cycles

    def helper(self, script: str, args, name: str, ready: str | None, stdin=subprocess.DEVNULL) -> HilProcess:
        """An import-free helper process (python -S: stdlib only, fast start in the guest)."""
        p = popen_python(["-S", "-c", script, *map(str, args)], name, self.log_dir, stdin=stdin)
        self.helpers.append(p)
        if ready is not None:
            p.wait_for_line(ready, DEFAULT_READY_TIMEOUT_S)
        return p


@pytest.fixture(scope="module")
def rig(can_channel: str):
    TRACE_DIR.mkdir(parents=True, exist_ok=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    for p in RESULTS.glob("*.json"):
        p.unlink()
    bus = BusRecorder(can_channel, skip_low_ids=True)   # not the flooder's ids 0x001-0x07F
    sock = Path(tempfile.mkdtemp(prefix="cdps-fm-")) / "cdpsd.sock"
    sim = SimProcess(CONFIG_PATH, TRACE_DIR, cmd_timeout_s=CMD_TIMEOUT_S)
    sim.wait_ready(DEFAULT_READY_TIMEOUT_S)
    t0 = time.monotonic()
    daemon = start_daemon(sock, TRACE_DIR, "cdpsd-0")
    (RESULTS / "_run.json").write_text(json.dumps({
        "guest": IN_GUEST, "kernel": os.uname().release, "rate_hz": RATE_HZ, "time_scale": TIME_SCALE,
        "allowance_s": S, "daemon_startup_s": time.monotonic() - t0, "started": time.time(),
        "config": str(CONFIG_PATH.relative_to(REPO_ROOT))}, indent=1))
    r = Rig(sim, daemon, bus, sock, TRACE_DIR)
    yield r
    for h in r.helpers:
        h.stop()
    r.daemon.stop()
    sim.proc.stop()
    bus.close()
    hil.write_candump(bus.frames, TRACE_DIR / "bus.log", bus.channel, bus.wall_offset)
    whole = check_setpoints(bus.frames)
    (RESULTS / "_trace.json").write_text(json.dumps({**whole, "frames": len(bus.frames),
                                                     "kernel_drops": bus.dropped}, indent=1))


# ----------------------------------------------------------------------------- helpers
wait_for = functools.partial(hil.wait_for, every_s=0.1 if IN_GUEST else 0.05)


# A fault of the set-up between scenarios (its pretension) that only the guest's scheduling can
# cause: a loop stall, late cycles, a lost heartbeat either way. Such a set-up is retried (at most
# SETUP_RETRIES times, each recorded in the scenario's result); any other set-up fault fails it.
SETUP_RETRIES = 2
STARVATION_CODES = {"stall", "deadline_misses", "heartbeat_lost"}


def starvation_fault(rig: Rig, n_before: int) -> dict | None:
    """The first fault since ``n_before`` if it is one the host's scheduling explains (see
    STARVATION_CODES; an EMCY only if it is the drives' consumer heartbeat, 0x8130), else None."""
    got = new_faults(rig, n_before)
    if not got:
        return None
    f = got[0]
    if f["code"] in STARVATION_CODES or (f["code"] == "emcy" and "0x8130" in f["cause"]):
        return f
    return None


def ensure_ready(rig: Rig, res: Result | None = None) -> dict:
    """Back to READY at home: no injected fault left, reset a fault, pretension; a set-up that a
    starved guest faults is retried (``res.data['setup_retries']`` lists each cause)."""
    for attempt in range(SETUP_RETRIES + 1):
        n0 = fault_count(rig)
        try:
            return _ensure_ready_once(rig)
        except (CommandFailed, AssertionError):
            f = starvation_fault(rig, n0)
            if f is None or attempt == SETUP_RETRIES:
                raise
            if res is not None:
                res.data.setdefault("setup_retries", []).append(f"{f['code']}: {f['cause']}")
    raise AssertionError("unreachable")


def _ensure_ready_once(rig: Rig) -> dict:
    rig.sim.command("clear")
    st = rig.daemon.status()
    if st["state"] == "FAULT":
        rig.daemon.call("reset", timeout_s=CMD_TIMEOUT_S)
        st = wait_for(lambda: (s := rig.daemon.status())["state"] != "FAULT" and s, 5 * TIME_SCALE,
                      "leave FAULT after reset")
    if st["state"] != "READY" or abs(st["pose_planned"]["roll_rad"]) > 1e-6:
        rig.daemon.call("pretension", timeout_s=CMD_TIMEOUT_S * 3)
    st = wait_for(lambda: (s := rig.daemon.status())["state"] == "READY" and s, 5 * TIME_SCALE, "READY")
    return st


def start_move(rig: Rig, st: dict) -> tuple[dict, float, MotionState, Pose]:
    """A move of MOVE_ROLL_RAD (away from the current roll), at MOVE_SPEED; returns the reply,
    its time, and the planned start/target (for the stall bound)."""
    roll = -MOVE_ROLL_RAD if st["pose_planned"]["roll_rad"] > 0 else MOVE_ROLL_RAD
    pp = st["pose_planned"]
    start = MotionState.at_rest((pp["roll_rad"], pp["pitch_rad"], pp["yaw_rad"], pp["lift_m"]))
    rep = rig.daemon.call("move", {"roll_rad": roll, "speed": MOVE_SPEED}, timeout_s=CMD_TIMEOUT_S)
    t_move = time.monotonic()
    tg = rep["target"]
    return rep, t_move, start, Pose(tg["roll_rad"], tg["pitch_rad"], tg["yaw_rad"], tg["lift_m"])


def rest_lengths_along(start: MotionState, target: Pose, cable: int, dt: float = 0.01):
    plan = plan_offline(CFG.trajectory, start, target, MOVE_SPEED)
    out = []
    t = 0.0
    while True:
        pose = Pose(*plan.at_time(min(t, plan.duration))[0])
        st = solve_statics(MODEL, pose)
        out.append((t, st.lengths_m[cable] / (1 + st.tensions_n[cable] / MODEL.axial_rigidity_n[cable])))
        if t >= plan.duration:
            return out, plan.duration
        t += dt


def stall_crossing_s(frames, t_inject: float) -> float | None:
    """From the bus trace: the time (monotonic, this process's receipt) of the first RPDO to the
    stalled drive after ``t_inject`` whose target rest length is more than
    interlocks.following_error from the rest length the drive last reported (its TPDO), both
    decoded with the drive's scale; None if none. The interlock's promise is to fault within a
    few cycles of that frame, however late the (starved) loop runs the plan against the wall
    clock: the loop advances the plan one period per cycle it runs."""
    i = NODE_IDS.index(DRIVE)
    sc = SCALES[i]
    events = sorted([(f.t_s, 1, f.counts) for f in hil.tpdo_feedback(frames, (DRIVE,))]
                    + [(t, 0, counts) for t, _, _, counts, _ in rpdo_frames(frames, (DRIVE,))])
    reported = None
    for t, is_tpdo, counts in events:
        if is_tpdo:
            reported = sc.length_from_counts(counts)
        elif t >= t_inject and reported is not None and \
                abs(sc.length_from_counts(counts) - reported) > CFG.interlocks.following_error_m:
            return t
    return None


def t_following_error(samples, t_from: float) -> float:
    """First time after t_from at which the rest length left its value at t_from by more than
    interlocks.following_error (inf if never)."""
    ref = None
    for t, r in samples:
        if t < t_from:
            continue
        if ref is None:
            ref = r
        if abs(r - ref) > CFG.interlocks.following_error_m:
            return t - t_from
    return math.inf


def new_faults(rig: Rig, n_before: int) -> list[dict]:
    return rig.daemon.call("faults", {"limit": 1000})["faults"][n_before:]


def fault_count(rig: Rig) -> int:
    return len(rig.daemon.call("faults", {"limit": 1000})["faults"])


@dataclass
class Result:
    fault: str
    phase: str
    data: dict = field(default_factory=dict)

    def save(self) -> None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / f"{self.fault}-{self.phase}.json").write_text(json.dumps(
            {"fault": self.fault, "phase": self.phase, **self.data}, indent=1, default=str))


EXPECT = {  # fault -> (acceptable first codes, expected class, reaction text)
    "heartbeat_stop": ({"heartbeat_lost"}, "hard", "quick stop"),
    "emcy": ({"emcy", "drive_fault"}, "hard", "quick stop"),
    "snap": ({"tension_low"}, "hard", "quick stop"),
    "spike": ({"tension_high"}, "hard", "quick stop"),
    "stall": ({"following_error", "drive_fault", "emcy"}, "hard", "quick stop"),
    "tpdo_stop": ({"tpdo_timeout"}, "hard", "quick stop"),
    "cpu_hog": ({"deadline_misses", "stall"}, "soft", "hold"),
}
# The CPU hog starves the loop; which of its valid consequences the loop records first is a race
# that the host's load decides (issue 11): the loop's own miss counter or stall check (soft:
# hold), or the drives' reaction to the master heartbeat the starved loop did not send (their
# consumer heartbeat: EMCY 0x8130 and quick stop; or the master's drive heartbeat check, late in
# a starved loop: hard). Each is judged by its own reaction; none may be anything else.
CPU_HOG_HARD = {"emcy", "heartbeat_lost"}
DRIVE = 2  # the drive (node id) faults are injected on


def detection_bound(fault: str, extra: float = 0.0) -> tuple[float, str]:
    hb_t = DRV.drive_heartbeat_timeout_s
    if fault == "heartbeat_stop":
        return hb_t + T + S, f"hb_timeout {hb_t:g} + T {T:g} + S {S:g}"
    n = CFG.interlocks.tension_samples
    if fault == "emcy":
        return 2 * T + S, f"2T {2 * T:g} + S {S:g}"
    if fault == "spike":
        return (n + 1) * T + S, f"(tension_samples {n} + 1) T {(n + 1) * T:g} + S {S:g}"
    if fault == "snap":
        tr = PLANT_TIME_SCALE * snap_response_s(NODE_IDS.index(DRIVE))
        return (n + 1) * T + tr + S, f"(tension_samples {n} + 1) T {(n + 1) * T:g} + k t_r {tr:.3f} + S {S:g}"
    if fault == "stall":
        return extra + 3 * T + S, f"t_fe {extra:.3f} + 3T {3 * T:g} + S {S:g}"
    if fault == "tpdo_stop":
        n = CFG.interlocks.tpdo_timeout_cycles
        return (n + 2) * T + S, f"(tpdo_timeout_cycles {n} + 2) T + S {S:g}"
    if fault == "sigkill":
        c, m = DRV.drive_consumer_timeout_s, DRV.master_heartbeat_period_s
        return c + m + S, f"consumer_timeout {c:g} + master_hb {m:g} + S {S:g}"
    if fault == "cpu_hog":
        return extra, "(deadline_miss_limit + 1) x (ceil(compute p99 / hog idle) + 1) x hog period + S"
    raise KeyError(fault)


def check_postmortem(entry: dict, timeout_s: float, rig: Rig) -> dict:
    """(4): wait for the entry's post-mortem path; the CSV names the fault and covers its time."""
    def find():
        for f in rig.daemon.call("faults", {"limit": 1000})["faults"]:
            if f["time_s"] == entry["time_s"] and f["code"] == entry["code"] and f.get("postmortem"):
                return f
        return None
    e = wait_for(find, timeout_s, f"post-mortem of {entry['code']}", every_s=0.2)
    path = Path(e["postmortem"])
    assert path.is_file(), f"post-mortem {path} missing"
    meta, cols = read_csv(str(path))
    assert meta.get("fault") == entry["code"] and meta.get("class") == entry["class"], meta
    ts = cols["t_s"]
    assert ts and ts[0] <= entry["time_s"] <= ts[-1] + 1e-9, (ts[0] if ts else None, entry["time_s"])
    assert 6.0 in cols["state"], "the post-mortem does not show the FAULT state"
    return {"path": str(path.relative_to(REPO_ROOT)) if path.is_relative_to(REPO_ROOT) else str(path),
            "rows": len(ts), "covers_s": [ts[0], ts[-1]]}


# ----------------------------------------------------------------------------- scenarios
def inject(rig: Rig, fault: str) -> float:
    t0 = time.monotonic()
    if fault == "heartbeat_stop":
        rig.sim.command(f"inject heartbeat_stop {DRIVE}")
    elif fault == "emcy":
        rig.sim.command(f"inject emcy {DRIVE} 0x2310")
    elif fault == "snap":
        rig.sim.command(f"inject snap {DRIVE}")
    elif fault == "spike":
        rig.sim.command(f"inject spike {DRIVE} {SPIKE_N:g}")
    elif fault == "stall":
        rig.sim.command(f"inject stall {DRIVE}")
    elif fault == "tpdo_stop" and SIM_TPDO_STOP:
        rig.sim.command(f"inject tpdo_stop {DRIVE}")
    elif fault == "tpdo_stop":
        # a sim without the tpdo_stop switch: NMT stop of that drive from another node (it
        # keeps its heartbeat, state 0x04, but sends no more PDOs)
        _nmt(0x02, DRIVE)
    elif fault == "garbage":
        rig.sim.command("inject garbage all")
    else:
        raise KeyError(fault)
    return t0


def trigger(rig: Rig, fault: str, hogs: list) -> float:
    """Inject the fault (the CPU hogs: start them); returns the injection time."""
    if fault != "cpu_hog":
        return inject(rig, fault)
    t0 = time.monotonic()
    for h in hogs:
        h.popen.stdin.write("go\n")
        h.popen.stdin.flush()
    for h in hogs:
        h.wait_for_line(r"^HOG RUNNING", DEFAULT_READY_TIMEOUT_S)
    return t0


def clear(rig: Rig, fault: str) -> dict | None:
    """Clear the injected fault. A snap: the sim replaces the cable (fitted slack where the
    platform swung to, drawn in to its commissioned length, docs/plant.md); wait until it is
    drawn in and the servos settled (SETTLE_S) before the recovery measures tensions."""
    if fault == "tpdo_stop" and not SIM_TPDO_STOP:
        _nmt(0x01, DRIVE)
    rig.sim.command("clear")
    if fault == "snap":
        t = time.monotonic()
        plant_s = rig.sim.wait_repaired(30 * TIME_SCALE, SETTLE_S)
        return {"plant_s": plant_s, "wall_s": time.monotonic() - t}
    return None


_NMT_SOCK: list = []


def _nmt(cs: int, node: int) -> None:
    if not _NMT_SOCK:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.setsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, b"")   # send only: receive nothing
        s.bind((CHANNEL,))
        _NMT_SOCK.append(s)
    _NMT_SOCK[0].send(struct.pack("=IB3x8s", 0x000, 2, bytes([cs, node]) + bytes(6)))


def sim_states(rig: Rig) -> dict[int, str]:
    return {n: s["state"] for n, s in rig.sim.states().items()}


SCENARIOS = [(f, p) for f in FAULTS for p in PHASES]


@pytest.mark.parametrize("fault,phase", SCENARIOS, ids=[f"{f}-{p}" for f, p in SCENARIOS])
def test_fault(rig: Rig, fault: str, phase: str) -> None:
    res = Result(fault, phase)
    t_start = time.monotonic()
    mark = rig.bus.mark()
    res.data.update(passed=False, error=None)
    try:
        if fault in EXPECT:
            _hard_or_soft(rig, fault, phase, res)
        elif fault in ("garbage", "flood", "disconnect"):
            _no_fault(rig, fault, phase, res)
        elif fault == "sigkill":
            _sigkill(rig, phase, res)
        trace = check_setpoints(rig.bus.since(mark))
        res.data["trace"] = {"rpdo_frames": trace["rpdo_frames"], "violations": trace["violation_count"],
                             "kernel_drops": rig.bus.dropped, "worst": trace["worst"]}
        assert trace["rpdo_frames"] > 0, "no RPDO in the trace of this scenario"
        assert trace["violation_count"] == 0, f"out-of-limit setpoints: {trace['violations']}"
        res.data["passed"] = True
    except BaseException as e:
        res.data["error"] = f"{type(e).__name__}: {e}"[:2000]
        try:  # never leave an injected fault behind for the next scenario
            clear(rig, fault)
        except Exception:
            pass
        raise
    finally:
        res.data["duration_s"] = time.monotonic() - t_start
        res.save()


def _recover(rig: Rig, fault: str, res: Result) -> None:
    """(5): clear the injected fault, reset, pretension -> READY."""
    repaired = clear(rig, fault)
    if repaired is not None:
        res.data["cable_replaced"] = repaired
    t = time.monotonic()
    rig.daemon.call("reset", timeout_s=CMD_TIMEOUT_S)
    wait_for(lambda: rig.daemon.status()["state"] == "DISABLED", 5 * TIME_SCALE, "DISABLED after reset")
    n0 = fault_count(rig)
    try:
        rep = rig.daemon.call("pretension", timeout_s=CMD_TIMEOUT_S * 3)
    except CommandFailed:
        # a pretension that only the guest's scheduling faulted: once more from the reset
        f = starvation_fault(rig, n0)
        if f is None:
            raise
        res.data.setdefault("setup_retries", []).append(f"recovery: {f['code']}: {f['cause']}")
        ensure_ready(rig, res)
        rep = {"tensions_n": rig.daemon.status().get("tensions_measured_n")}
    st = wait_for(lambda: (s := rig.daemon.status())["state"] == "READY" and s, 5 * TIME_SCALE, "READY")
    res.data["recovered"] = {"state": st["state"], "seconds": time.monotonic() - t,
                             "tensions_n": rep.get("tensions_n")}


def clean_statistics(rig: Rig) -> dict:
    """A status whose cycle statistics (over the last STATS_WINDOW cycles) hold no cycle of the
    previous CPU hog: a starved cycle's compute includes the hog's busy windows (wall clock),
    and the next hog's bound would take that for the loop's own compute."""
    st = rig.daemon.status()
    if rig.hog_end_cycle is None:
        return st
    # the statistics are refreshed every 50 publishes: a margin of that many cycles
    want = rig.hog_end_cycle + STATS_WINDOW + 50
    rate = rig.daemon.config.control.rate_hz
    return wait_for(lambda: (s := rig.daemon.status())["cycle"]["count"] >= want and s,
                    3.0 * (want - st["cycle"]["count"]) / rate + 10 * TIME_SCALE,
                    "cycle statistics without the last hog's cycles")


def hog_bound(res: Result, st: dict, miss_limit: int, on: float, off: float, when: str,
              before: dict | None = None) -> float:
    """The cpu_hog detection bound (s from the hogs' start): the loop (pinned to one CPU) runs
    only in the hogs' idle windows of ``off`` s every ``on + off`` s, so one cycle of compute C
    that begins at a window's start needs ceil(C / off) windows, and one that begins part-way
    into a window (a late cycle runs right after the one before it) one more: each of the
    miss_limit + 1 accounted cycles takes at most ceil(C / off) + 1 hog periods. C = the compute p99 of the status ``st`` (the larger with ``before``'s), whose
    window must hold no cycle of an earlier hog (see clean_statistics)."""
    compute_s = max(s["cycle"]["compute_p99_s"] or 0.0 for s in (st, before or st)) or T / 2
    k = max(1, math.ceil(compute_s / off)) + 1
    res.data["hog_formula"] = (f"(miss_limit {miss_limit} + 1) x (ceil(C99 {when} {compute_s * 1e3:.1f} ms"
                               f" / idle {off * 1e3:g} ms) + 1) = {k} x hog period {(on + off) * 1e3:g} ms + S {S:g}")
    return (miss_limit + 1) * k * (on + off) + S


def _hard_or_soft(rig: Rig, fault: str, phase: str, res: Result) -> None:
    codes, cls, reaction = EXPECT[fault]
    miss_limit = rig.daemon.config.control.deadline_miss_limit   # MISS_LIMIT, MISS_LIMIT_B after a restart
    st = ensure_ready(rig, res)
    mark_inject = rig.bus.mark()      # the trace from here holds the injection (stall bound)
    n0 = fault_count(rig)
    misses0 = st["cycle"]["misses_total"]
    t_fe = 0.0
    move = None
    hogs: list = []
    on, off = 0.065, 0.010
    if fault == "cpu_hog":
        # one hog per CPU at SCHED_FIFO 90 (above the loop's 80), busy 65 ms of every 75 ms;
        # armed first (python start-up is slow), started together by a line on their stdin
        st = clean_statistics(rig)
        hogs = [rig.helper(HELPER_HOG, [cpu, 90, on, off, 10.0 if IN_GUEST else 3.0], f"hog{cpu}-{phase}",
                           r"^HOG ARMED", stdin=subprocess.PIPE) for cpu in sorted(os.sched_getaffinity(0))[:2]]
        t_fe = hog_bound(res, st, miss_limit, on, off, "at rest")
    if fault == "stall" and phase == "holding":
        t0 = inject(rig, fault)
        # holding: a stalled motor that is not asked to move shows nothing (correct: no fault)
        time.sleep(OBSERVE_S / 2)
        quiet = new_faults(rig, n0)
        assert not quiet, f"stalled but holding: unexpected faults {quiet}"
        res.data["note"] = "no fault while holding (nothing moves); detected at the next move"
        rep, t0, start, target = start_move(rig, rig.daemon.status())
        samples, _ = rest_lengths_along(start, target, NODE_IDS.index(DRIVE))
        t_fe = t_following_error(samples, 0.0)
        move = rep
    elif phase == "moving":
        rep, t_move, start, target = start_move(rig, st)
        move = rep
        time.sleep(min(0.3 * rep["duration_s"], 1.0))
        assert rig.daemon.status()["state"] == "MOVING", "the move ended before the injection"
        if fault == "stall":
            samples, _ = rest_lengths_along(start, target, NODE_IDS.index(DRIVE))
            t0 = inject(rig, fault)
            t_fe = t_following_error(samples, time.monotonic() - t_move)
        else:
            if fault == "cpu_hog":
                # a moving cycle computes more than a resting one: C99 from the status taken
                # during this move (its window of the last cycles holds the move's first ones)
                t_fe = hog_bound(res, rig.daemon.status(), miss_limit, on, off, "moving", st)
            t0 = trigger(rig, fault, hogs)
    else:
        t0 = trigger(rig, fault, hogs)
    bound, formula = detection_bound(fault, t_fe)
    if fault == "cpu_hog":
        formula = res.data["hog_formula"]
    # a stall is judged from the trace below (a late loop runs the plan late): wait longer
    wait_s = bound + 5 * S + 2.0 + (bound if fault == "stall" else 0.0)
    try:
        got = wait_for(lambda: new_faults(rig, n0), wait_s, f"{fault} detection")
    finally:
        for h in hogs:
            h.stop()
        if hogs:
            rig.hog_end_cycle = rig.daemon.status()["cycle"]["count"]
        res.data["hog"] = [ln for h in hogs for ln in h.lines() if ln.startswith("HOG RUNNING")]
    first = got[0]
    det = first["time_s"] - t0
    if fault == "stall":
        # the bound from the bus: the first setpoint beyond the following-error window of the
        # stalled drive's reported position (the plan's own estimate t_fe is kept in the result)
        res.data["t_fe_plan_s"] = t_fe
        t_x = stall_crossing_s(rig.bus.since(mark_inject), t0)
        assert t_x is not None, "stall: no setpoint beyond the following-error window in the trace"
        bound, formula = detection_bound(fault, t_x - t0)
        formula = "t_fe from the trace (first RPDO beyond the window) " + formula
    res.data.update(detection_s=det, bound_s=bound, bound_formula=formula, first_code=first["code"],
                    fault_class=first["class"], cause=first["cause"], move=move,
                    state_at_fault=first.get("state"))
    time.sleep(0.5 + 2 * T)   # let the reaction happen (and the post-mortem be taken)
    st = rig.daemon.status()
    all_f = new_faults(rig, n0)
    res.data["codes"] = [f["code"] for f in all_f]
    res.data["final_state"] = st["state"]
    drives = sim_states(rig)
    res.data["drive_states"] = drives
    res.data["reaction"] = reaction
    if fault == "cpu_hog":
        # the cycle statistics in the status are refreshed every 50 publishes: wait for a newer one
        c0 = st["cycle"]["count"]
        st2 = wait_for(lambda: (s := rig.daemon.status())["cycle"]["count"] > c0 and s, 10 * TIME_SCALE,
                       "fresh cycle statistics")
        res.data["misses_total"] = st2["cycle"]["misses_total"] - misses0
    if fault == "cpu_hog" and first["code"] in CPU_HOG_HARD:
        # the drives' consumer heartbeat (or the master's heartbeat check) beat the loop's miss
        # counter: a hard fault, every drive quick-stopped (by itself or by the controller)
        cls, codes = "hard", CPU_HOG_HARD
        res.data["reaction"] = "quick stop (the drives' consumer heartbeat beat the miss counter)"
        if first["code"] == "emcy":
            assert "0x8130" in first["cause"], f"cpu_hog: an EMCY that is not the heartbeat's: {first}"
            lo = DRV.drive_consumer_timeout_s - DRV.master_heartbeat_period_s - T
        else:
            lo = DRV.drive_heartbeat_timeout_s - DRV.drive_heartbeat_period_s - T
        assert det >= lo, f"cpu_hog: {first['code']} after {det:.3f} s, before its timeout allows ({lo:.3f} s)"
    # (1)
    assert first["code"] in codes, f"first fault {first['code']} ({first['cause']}), expected {codes}"
    assert det <= bound, f"detected after {det:.3f} s > bound {bound:.3f} s ({formula})"
    if fault == "heartbeat_stop":
        assert det >= DRV.drive_heartbeat_timeout_s - DRV.drive_heartbeat_period_s - T, f"too early: {det:.3f} s"
    assert det >= -T, f"fault before the injection ({det:.3f} s): {first}"
    # (2)
    assert first["class"] == cls, f"class {first['class']}, expected {cls}"
    assert st["state"] == "FAULT", st["state"]
    if first.get("drive") is not None and fault not in ("cpu_hog",):
        assert first["drive"] == DRIVE, first
    if cls == "hard" and fault == "cpu_hog":
        assert all(s == "Quick_stop_active" for s in drives.values()), f"not quick-stopped: {drives}"
        assert res.data["misses_total"] > 0, "cpu_hog: a hard fault without a late cycle (not the hog's)"
    elif cls == "hard":
        others = {n: s for n, s in drives.items() if n != DRIVE}
        assert all(s == "Quick_stop_active" for s in others.values()), f"not quick-stopped: {drives}"
        assert drives[DRIVE] in FAULTED_DRIVE_STATES[fault], \
            f"{fault}: drive {DRIVE} {drives[DRIVE]}, expected one of {FAULTED_DRIVE_STATES[fault]}: {drives}"
    else:
        # hold: the drives stay enabled. If the starved loop could not send the master heartbeat
        # for longer than drive_consumer_timeout, the drives quick-stop by themselves (EMCY
        # 0x8130, then emcy/heartbeat_lost faults escalate the episode): also safe, reported.
        enabled = all(s == "Operation_enabled" for s in drives.values())
        quick_stopped = all(s == "Quick_stop_active" for s in drives.values())
        if quick_stopped:
            # the drives quick-stopped on their own: the still-starved loop records their EMCY /
            # lost heartbeat when it next reads the bus, which may be after the fixed wait above
            try:
                wait_for(lambda: any(f["code"] in ("emcy", "heartbeat_lost") for f in new_faults(rig, n0)[1:]),
                         5 * T + 2 * TIME_SCALE, "the drives' consumer-heartbeat quick stop in the fault history")
            except AssertionError:
                pass                      # asserted below, with the codes that were recorded
            res.data["codes"] = [f["code"] for f in new_faults(rig, n0)]
        by_consumer = quick_stopped and any(c in ("emcy", "heartbeat_lost") for c in res.data["codes"][1:])
        res.data["reaction"] = "hold (drives enabled)" if enabled else \
            "hold, then the drives quick-stopped by consumer heartbeat (loop starved)"
        assert enabled or by_consumer, f"soft fault must hold the drives enabled: {drives}, {res.data['codes']}"
        # deadline_misses: miss_limit consecutive late cycles; a stall: at least the one late cycle
        need = miss_limit if first["code"] == "deadline_misses" else 1
        assert res.data["misses_total"] >= need, (first["code"], res.data["misses_total"])
        wait_for(lambda: not rig.daemon.status()["move"]["active"], 5 * TIME_SCALE, "stopped (hold)")
    # (4)
    res.data["postmortem"] = check_postmortem(first, 10 * TIME_SCALE, rig)
    assert first["cause"] and (first.get("cable") or first.get("drive") or cls == "soft")
    # (5)
    _recover(rig, fault, res)


def _no_fault(rig: Rig, fault: str, phase: str, res: Result) -> None:
    """garbage / flood / disconnect: counted or survived, never a fault; the move arrives."""
    st = ensure_ready(rig, res)
    n0 = fault_count(rig)
    log_mark = len(rig.daemon.proc.lines())
    move = None
    if phase == "moving":
        move, t_move, _, target = start_move(rig, st)
        time.sleep(min(0.2 * move["duration_s"], 0.5))
    flood = None
    t0 = time.monotonic()
    if fault == "garbage":
        inject(rig, fault)
        time.sleep(OBSERVE_S)
        rig.sim.command("clear")
    elif fault == "flood":
        flood = rig.helper(HELPER_FLOOD, [CHANNEL, FLOOD_ID, OBSERVE_S], f"flood-{phase}", r"^FLOOD RUNNING")
        t0 = time.monotonic()
        flood.wait(OBSERVE_S + 30 * TIME_SCALE)
        res.data["flood"] = flood.lines()[-1]
    elif fault == "disconnect":
        _disconnect(rig, phase, res)
    if move is not None:
        st = wait_for(lambda: (s := rig.daemon.status())["move"]["id"] >= move["move_id"]
                      and not s["move"]["active"] and s, 30 * TIME_SCALE, "move end")
        res.data["move_result"] = st["move"]["result"]
    st = rig.daemon.status()
    got = new_faults(rig, n0)
    res.data.update(detection_s=None, bound_s=None, bound_formula="no fault expected",
                    final_state=st["state"], codes=[f["code"] for f in got], observed_s=time.monotonic() - t0,
                    reaction="none (counted)" if fault == "garbage" else "none (survived)")
    if fault == "garbage":
        lines = rig.daemon.proc.lines()[log_mark:]
        counts = [int(m.group(1)) for ln in lines if (m := re.search(r"undecodable frame .*; (\d+) so far", ln))]
        res.data["garbage_logged"] = {"events": len(counts), "max_count": max(counts, default=0)}
        assert counts and max(counts) > 0, "the daemon did not count the garbage frames"
    if fault == "flood":
        m = re.search(r"frames=(\d+)", res.data["flood"])
        res.data["flood_rate_hz"] = int(m.group(1)) / OBSERVE_S if m else None
        assert m and int(m.group(1)) > 1000, res.data["flood"]
    assert not got, f"{fault} must not fault the joint: {got}"
    assert st["state"] == "READY", st["state"]
    if move is not None and fault != "disconnect":
        assert res.data["move_result"] == "arrived", res.data["move_result"]
        # the drives' reported positions trail the plan by the CSP pipeline (a few cycles, more
        # when the sim process is slowed by the flood): let them settle on the target
        tgt = move["target"]["roll_rad"]
        st = wait_for(lambda: (s := rig.daemon.status())["pose_measured"] and
                      abs(s["pose_measured"]["roll_rad"] - tgt) < math.radians(0.05) and s,
                      3.0 * max(1.0, TIME_SCALE / 4), "measured roll on the target within 0.05 deg")
        res.data["landed_error_deg"] = math.degrees(st["pose_measured"]["roll_rad"] - tgt)
    res.data["recovered"] = {"state": st["state"], "note": "no fault: nothing to reset"}


def _disconnect(rig: Rig, phase: str, res: Result) -> None:
    """A client vanishes mid-command: (a) half a request line, then close: nothing happens;
    (b) a whole request, then close before the reply: the command is done, the reply dropped."""
    sock = str(rig.sock)
    mv0 = rig.daemon.status()["move"]["id"]
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock)
    s.sendall(b'{"v": 1, "id": 1, "cmd": "move", "args": {"roll_rad": 0.05')
    s.close()
    time.sleep(0.5)
    st = rig.daemon.status()
    if phase == "holding":
        assert st["move"]["id"] == mv0 and st["state"] == "READY", "a half request must not move the joint"
        cmd = {"v": 1, "id": 2, "cmd": "move", "args": {"roll_rad": -MOVE_ROLL_RAD / 2, "speed": MOVE_SPEED}}
    else:
        assert st["state"] == "MOVING", st["state"]
        cmd = {"v": 1, "id": 2, "cmd": "stop", "args": {}}
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock)
    s.sendall(json.dumps(cmd).encode() + b"\n")
    s.close()
    if phase == "holding":
        st = wait_for(lambda: (s := rig.daemon.status())["move"]["id"] > mv0 and s, 10 * TIME_SCALE,
                      "the move of the vanished client")
        st = wait_for(lambda: (s := rig.daemon.status())["move"]["id"] > mv0 and not s["move"]["active"] and s,
                      30 * TIME_SCALE, "its end")
        res.data["disconnect"] = f"half request ignored; whole move request executed ({st['move']['result']})"
        assert st["move"]["result"] == "arrived", st["move"]
    else:
        st = wait_for(lambda: (s := rig.daemon.status())["state"] == "READY" and s, 10 * TIME_SCALE,
                      "stopped by the vanished client's stop")
        res.data["disconnect"] = f"half request ignored; stop request executed ({st['move']['result']})"
        assert st["move"]["result"] == "stopped", st["move"]
    assert rig.daemon.call("info")["protocol"] == 1


def _sigkill(rig: Rig, phase: str, res: Result) -> None:
    """SIGKILL: the drives quick-stop by their consumer heartbeat (EMCY 0x8130 from every drive,
    from the trace); the restarted daemon comes up DISABLED and never moves by itself."""
    st = ensure_ready(rig, res)
    if phase == "moving":
        move, _, _, _ = start_move(rig, st)
        time.sleep(min(0.3 * move["duration_s"], 1.0))
        assert rig.daemon.status()["state"] == "MOVING"
        res.data["move"] = move
    mark = rig.bus.mark()
    rig.daemon.client.close()
    rig.daemon.proc.popen.kill()
    t0 = time.monotonic()
    rig.daemon.proc.popen.wait()
    bound, formula = detection_bound("sigkill")

    def emcys():
        got = {}
        for t, cid, data in rig.bus.since(mark):
            n = cid - 0x080
            if n in NODE_IDS and len(data) == 8 and data[0] == 0x30 and data[1] == 0x81:
                got.setdefault(n, t - t0)
        return got if len(got) == len(NODE_IDS) else None
    got = wait_for(emcys, bound + 5 * S + 2.0, "EMCY 0x8130 from every drive")
    det = max(got.values())
    drives = sim_states(rig)

    def positions():
        return {n: s["pos"] for n, s in rig.sim.states().items()}
    seen = [positions()]

    def settled():  # the quick stop decelerates: wait until every motor is at rest (the
        # plant settles in its servo's settling time, SETTLE_S of plant time x the dilation)
        time.sleep(max(0.3, PLANT_TIME_SCALE * SETTLE_S))
        seen.append(positions())
        return seen[-1] == seen[-2] and seen[-1]
    pos_before = wait_for(settled, 10 * TIME_SCALE, "motors at rest after the quick stop")
    res.data.update(detection_s=det, bound_s=bound, bound_formula=formula, first_code="EMCY 0x8130 from all 4 drives",
                    fault_class="drives", reaction="quick stop by their consumer heartbeat",
                    emcy_8130_s=got, drive_states=drives, codes=["EMCY 0x8130 x4"])
    assert det <= bound, f"drives quick-stopped after {det:.3f} s > {bound:.3f} s ({formula})"
    assert det >= DRV.drive_consumer_timeout_s - DRV.master_heartbeat_period_s - T, f"too early: {det:.3f} s"
    assert all(s == "Quick_stop_active" for s in drives.values()), drives
    # restart: DISABLED, nothing moves, no enable-operation RPDO until pretension
    mark2 = rig.bus.mark()
    t_r = time.monotonic()
    rig.restart_daemon()
    res.data["restart_s"] = time.monotonic() - t_r
    st = rig.daemon.status()
    res.data["final_state"] = st["state"]
    assert st["state"] == "DISABLED" and not st["pretensioned"], st["state"]
    assert rig.daemon.call("faults")["faults"] == [], "a fresh daemon has no fault history"
    time.sleep(1.0)
    enable = [f for f in rpdo_frames(rig.bus.since(mark2), NODE_IDS) if f[2] & 0x0F == 0x0F]
    assert not enable, f"the restarted daemon sent enable-operation RPDOs: {enable[:3]}"
    pos_after = {n: s["pos"] for n, s in rig.sim.states().items()}
    assert pos_after == pos_before, f"drives moved: {pos_before} -> {pos_after}"
    res.data["postmortem"] = {"path": None, "note": "SIGKILL: the process cannot write; the bus trace is the record"}
    t = time.monotonic()
    rep = rig.daemon.call("pretension", timeout_s=CMD_TIMEOUT_S * 3)
    st = wait_for(lambda: (s := rig.daemon.status())["state"] == "READY" and s, 5 * TIME_SCALE, "READY")
    res.data["recovered"] = {"state": st["state"], "seconds": time.monotonic() - t, "tensions_n": rep.get("tensions_n")}


def test_setpoint_checker_flags_out_of_limit_frames() -> None:
    """(3) can fail: the RPDO checker on synthetic frames (one count = 1/counts_per_m)."""
    sc = SCALES[0]
    ok_rest = 0.5 * (BOUNDS.rest_min_m[0] + BOUNDS.rest_max_m[0])

    def rpdo(cw, rest, tq_permille=0, node=NODE_IDS[0]):
        counts = round((rest - sc.zero_length_m) * sc.counts_per_m)
        return (0.0, 0x200 + node, struct.pack("<Hih", cw, counts, tq_permille))
    good = [rpdo(0x0F, ok_rest), rpdo(0x0F, ok_rest + 0.5 * BOUNDS.step_max_m[0])]
    assert check_setpoints(good)["violation_count"] == 0
    assert check_setpoints(good)["rpdo_frames"] == 2
    out = check_setpoints([rpdo(0x06, BOUNDS.rest_max_m[0] + 1e-4)])
    assert out["violation_count"] == 1 and "outside" in out["violations"][0]
    step = check_setpoints([rpdo(0x0F, ok_rest), rpdo(0x0F, ok_rest + 2 * BOUNDS.step_max_m[0])])
    assert step["violation_count"] == 1 and "step" in step["violations"][0]
    # a jump while not enabled (the drive does not follow it) is not a step violation
    frames = [rpdo(0x0F, ok_rest), rpdo(0x02, ok_rest + 2 * BOUNDS.step_max_m[0])]
    assert check_setpoints(frames)["violation_count"] == 0
    # torque offsets with the CiA 402 sign (+ toward increasing counts): holding 23.5 N on a
    # 10 mm drum is 111 per mille of 2.12 N*m toward -direction; the other sign is flagged
    d = CFG.drives.nodes[0].direction
    assert check_setpoints([rpdo(0x0F, ok_rest, -d * 111)])["violation_count"] == 0
    wrong = check_setpoints([rpdo(0x0F, ok_rest, d * 111)])
    assert wrong["violation_count"] == 1 and "torque offset" in wrong["violations"][0]
    too_much = round(150.0 * 0.010 * 1000 / 2.12) + 2       # tension ceiling 150 N on the drum
    tq = check_setpoints([rpdo(0x0F, ok_rest, -d * too_much)])
    assert tq["violation_count"] == 1 and "torque" in tq["violations"][0]
    assert check_setpoints([rpdo(0x0F, ok_rest, -d * (too_much - 3))])["violation_count"] == 0
    # frames of other lengths on the RPDO id (garbage) are not setpoints
    assert check_setpoints([(0.0, 0x200 + NODE_IDS[0], b"\x0f\x00")])["rpdo_frames"] == 0


def test_stall_bound_reads_the_crossing_from_the_trace() -> None:
    """The stall bound's t_fe from the trace can fail: synthetic frames of the stalled drive
    (its TPDO stuck at c0, its RPDO targets walking away one step per cycle)."""
    sc = SCALES[NODE_IDS.index(DRIVE)]
    step = 0.4 * CFG.interlocks.following_error_m            # m per cycle
    c0 = 1000

    def counts(rest_off_m):   # counts whose rest length is rest_off_m from c0's
        return c0 + round(rest_off_m * sc.counts_per_m) * (1 if sc.length_from_counts(c0 + 1) > sc.length_from_counts(c0) else -1)
    frames = []
    for k in range(8):
        t = 10.0 + k * T
        frames.append((t, 0x180 + DRIVE, struct.pack("<Hih", 0x1237, c0, 0)))
        frames.append((t + T / 2, 0x200 + DRIVE, struct.pack("<Hih", 0x0F, counts(k * step), 0)))
    # k * 0.4 fe > fe first at k = 3
    assert stall_crossing_s(frames, 0.0) == pytest.approx(10.0 + 3 * T + T / 2)
    # before the injection the crossing does not count; a drive that follows never crosses
    assert stall_crossing_s(frames, 10.0 + 5 * T) == pytest.approx(10.0 + 5 * T + T / 2)
    follow = []          # a drive that follows, one cycle behind: never beyond the window
    for k in range(8):
        t = 10.0 + k * T
        follow.append((t, 0x180 + DRIVE, struct.pack("<Hih", 0x1237, counts(max(0, k - 1) * step), 0)))
        follow.append((t + T / 2, 0x200 + DRIVE, struct.pack("<Hih", 0x0F, counts(k * step), 0)))
    assert stall_crossing_s(follow, 0.0) is None
