"""CiA 402 master for the four cable drives: start-up, cyclic CSP streaming, supervision.

Start-up (blocking, `start()`) uses the `canopen` library's SDO client with the EDS object
dictionary, fed by a python-can Notifier thread; the notifier is stopped before start() returns,
so during cyclic operation the loop thread is the only reader of the bus (`poll()`).

Cyclic path (loop thread): `poll(now_s)` drains the bus without blocking; `send(now_s, ...)`
sends SYNC and one RPDO per drive packed with precompiled structs into preallocated frames, both
by the bus's cheapest frame path (drivers.frames); times are seconds on `clock` (default
time.monotonic). Homing: `set_zero_lengths` (the master's own).

Safety rules of this master:
- A drive that is not in Operation enabled gets its own position actual as target (and zero
  torque offset), so enabling never makes the drive jump; the controller must start its
  trajectory from `feedback[i].rest_length_m`.
- A drive that leaves Operation enabled by itself is never re-enabled implicitly (see power.py).
- A setpoint that cannot be encoded raises DriveError before any frame of that cycle is sent.
"""
from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace

import can

from . import pdo
from . import power as pw
from .base import POWER_TARGETS, DriveError, DriveEvent, DriveFeedback, DriveSet, PowerStatus
from .bus import open_bus
from .busload import BusLoadError, check_cycle_rate
from .canlink import LinkMonitor
from .emcy import decode_emcy
from .frames import EFF, ERR, RTR, frame_path
from .heartbeat import ProducerClock, heartbeat_late
from .homing_mode import DriveHomingMode
from .master_jobs import MasterJobs
from .master_startup import _K_EMCY, _K_HB, _K_SDO, _K_TPDO, MasterStartup
from .pdo import (
    NMT,
    NMT_STATE_NAMES,
    SetpointError,
    emcy_cob_id,
    heartbeat_cob_id,
    rpdo_cob_id,
    sdo_tx_cob_id,
    tpdo_cob_id,
)
from .pdo_layout import DEFAULT_RPDO, DEFAULT_TPDO, drive_limits, rpdo_packer, tpdo_unpacker
from .settings import MasterSettings
from .startup import NodeResult, plans_for

__all__ = ["Cia402Master"]

log = logging.getLogger(__name__)

_MAX_FRAMES_PER_POLL, _GARBAGE_EVENT_INTERVAL_S = 2000, 1.0


def _msg(cob_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob_id, data=bytearray(data), is_extended_id=False, check=True)


class Cia402Master(MasterStartup, MasterJobs, DriveHomingMode, DriveSet):
    """The CiA 402 master of docs/drives.md for the drives of `settings` on its bus.

    settings: the drives, timing and bus (drivers.settings.MasterSettings; cdpsd builds them
    with controller.config.master_settings). cycle_period_s: the SYNC period the controller
    will run (checked against the bus-load ceiling here, written to 0x60C2 or 0x1006). bus: an
    already open python-can bus (tests, tools); None opens `settings.bus` with kernel filters
    for the drives (and a trace if configured). Start-up commissioning: drivers.startup.
    """

    def __init__(self, settings: MasterSettings, cycle_period_s: float, *, bus: can.BusABC | None = None,
                 clock: Callable[[], float] = time.monotonic, trace_path: str | None = None,
                 event_queue_len: int = 512) -> None:
        self._settings = settings
        self._nodes = tuple(settings.nodes)
        self._n = len(self._nodes)
        ids = [d.node_id for d in self._nodes]
        if len(set(ids)) != self._n or settings.master_node_id in ids:
            raise DriveError(f"drives.nodes: node ids must be unique and differ from master_node_id "
                             f"{settings.master_node_id}, got {ids}", step="config")
        if not cycle_period_s > 0:
            raise DriveError(f"cycle period must be > 0 s, got {cycle_period_s!r}", step="config")
        try:
            self.budget = check_cycle_rate(
                1.0 / cycle_period_s, settings.bus.bitrate_bps, self._n, settings.bus.load_ceiling,
                drive_heartbeat_period_s=settings.drive_heartbeat_period_s,
                master_heartbeat_period_s=settings.master_heartbeat_period_s)
        except BusLoadError as e:
            raise DriveError(str(e), step="bus load") from None
        self.cycle_period_s = cycle_period_s
        self._clock = clock
        self._scales = tuple(d.scale for d in self._nodes)
        self._limits_counts: list[tuple[int, int] | None] = [None] * self._n
        self._max_torque_permille: list[int | None] = [None] * self._n
        self._plans = self._make_plans()
        self.commissioning: tuple[NodeResult, ...] = ()
        self._owns_bus = bus is None
        self._bus = bus if bus is not None else open_bus(settings.bus, ids, trace_path=trace_path)
        self.link = LinkMonitor()
        self._hb_timeout_s = settings.drive_heartbeat_timeout_s

        # Preallocated cyclic state.
        self.feedback: tuple[DriveFeedback, ...] = tuple(
            DriveFeedback(node_id=d.node_id, cable=d.cable) for d in self._nodes)
        self._seq = tuple(pw.PowerSequencer(d.node_id, settings.state_timeout_s) for d in self._nodes)
        self._path = frame_path(self._bus)      # the cyclic frames' cheapest path (drivers.frames)
        self._sync = self._path.frame(0x080, 0)[0]
        self._rpdo = tuple(self._path.frame(rpdo_cob_id(d.node_id), 8) for d in self._nodes)
        self._rpdo_pack = [rpdo_packer(DEFAULT_RPDO, self._rpdo[0][2])] * self._n
        self._tpdo_unpack = [tpdo_unpacker(DEFAULT_TPDO)] * self._n
        self._tpdo_len = [8] * self._n
        self._master_hb = _msg(heartbeat_cob_id(settings.master_node_id), bytes([0x05]))
        self._hb_clock = ProducerClock(settings.master_heartbeat_period_s)
        self._targets = [0] * self._n
        self._cws = [0] * self._n
        self._torques = [0] * self._n
        self._got_tpdo = [False] * self._n
        self._sync_outstanding = False
        self._garbage_event_s = [-1e9] * self._n
        self._dispatch: dict[int, tuple[int, int]] = {}
        for i, d in enumerate(self._nodes):
            self._dispatch[tpdo_cob_id(d.node_id)] = (_K_TPDO, i)
            self._dispatch[emcy_cob_id(d.node_id)] = (_K_EMCY, i)
            self._dispatch[heartbeat_cob_id(d.node_id)] = (_K_HB, i)
            self._dispatch[sdo_tx_cob_id(d.node_id)] = (_K_SDO, i)     # cyclic SDO jobs (master_jobs)
        self._events: deque[DriveEvent] = deque(maxlen=event_queue_len)
        self._events_dropped = 0
        self._target = "disabled"
        self.started = False
        self._closed = False
        self.cycles = 0
        self.frames_rx = self.frames_ignored = 0   # ignored: other devices' (no kernel filter, virtual bus)
        self._jobs_init()
        self._homing_mode_init()

    # ------------------------------------------------------------------ plans
    def _make_plans(self):
        try:
            return plans_for(self._settings, self.cycle_period_s, self._limits_counts, self._max_torque_permille)
        except ValueError as e:
            raise DriveError(str(e), step="config", code="E_CONFIG") from None

    def set_drive_limits(self, rest_ranges_m: Sequence[tuple[float, float]], max_tension_n: float) -> None:
        """Defence in depth, before start(): per drive the allowed rest-length range (m) becomes
        software position limits 0x607D (counts, in the drive's direction) and the tension ceiling
        (N) becomes max torque 0x6072 (per mille of rated torque); both read back at start-up."""
        if self.started or len(rest_ranges_m) != self._n:
            raise DriveError(f"set_drive_limits(): call before start() with {self._n} (min, max) rest "
                             f"lengths, got {len(rest_ranges_m)}", step="config", code="E_CONFIG")
        self._rest_ranges_m, self._max_tension_n = tuple(rest_ranges_m), max_tension_n
        for i, (rng, sc) in enumerate(zip(rest_ranges_m, self._scales)):
            try:
                self._limits_counts[i], self._max_torque_permille[i] = drive_limits(sc, rng, max_tension_n)
            except ValueError as e:
                raise DriveError(f"set_drive_limits(): {e}", self._nodes[i].node_id, "config",
                                 code="E_CONFIG") from None
        self._plans = self._make_plans()

    def set_zero_lengths(self, zero_lengths_m: Sequence[float]) -> None:
        """Homing (the master's own, no 0x607C): count 0 of drive i is now rest length zero_lengths_m[i] (m).
        Once started, each drive's software position limits 0x607D follow (re-written, read back;
        an SDO job per node, drivers.master_jobs)."""
        self._scales = tuple(replace(sc, zero_length_m=float(z)) for sc, z in zip(self._scales, zero_lengths_m))
        if self.started:
            for i in range(self._n):
                self._rewrite_limits(self._clock(), i)

    # ------------------------------------------------------------------ helpers
    def _who(self, i: int) -> str:
        d = self._nodes[i]
        return f"drive node {d.node_id} (cable {d.cable})"

    def _event(self, t: float, node_id: int | None, kind: str, text: str, level: int = logging.INFO) -> None:
        if len(self._events) == self._events.maxlen:
            self._events_dropped += 1
        self._events.append(DriveEvent(t, node_id, kind, text))
        log.log(level, "%s", text)

    def _send_heartbeat_if_due(self, now_s: float) -> None:
        if self._hb_clock.due(now_s):
            self._bus.send(self._master_hb)

    def _force_heartbeat(self, now_s: float) -> None:
        self._bus.send(self._master_hb)
        self._hb_clock.next_s = now_s + self._hb_clock.period_s

    def _nmt(self, command: int, node_id: int) -> None:
        self._bus.send(_msg(0x000, NMT.pack(command, node_id)))

    # ------------------------------------------------------------------ cyclic path
    def _garbage(self, now_s: float, i: int, why: str) -> None:
        fb = self.feedback[i]
        fb.garbage_frames += 1
        if now_s - self._garbage_event_s[i] >= _GARBAGE_EVENT_INTERVAL_S:
            self._garbage_event_s[i] = now_s
            self._event(now_s, fb.node_id, "garbage", f"{self._who(i)}: undecodable frame ({why}); "
                        f"{fb.garbage_frames} so far", logging.WARNING)

    def _handle_emcy(self, now_s: float, i: int, data) -> None:
        try:
            info = decode_emcy(now_s, data)
        except ValueError as e:
            self._garbage(now_s, i, str(e))
            return
        fb = self.feedback[i]
        fb.last_emcy = info
        fb.emcy_count += 1
        level = logging.INFO if info.error_code == 0 else logging.ERROR
        self._event(now_s, fb.node_id, "emcy", f"{self._who(i)}: {info.text()}", level)

    def poll(self, now_s: float) -> Sequence[DriveFeedback]:
        """Read every pending frame (non-blocking), update feedback, check heartbeats.

        Before start() has finished (canopen's notifier is the reader then) and after close()
        this reads nothing and returns the feedback as it is."""
        if not self.started:
            return self.feedback
        recv = self._path.recv
        dispatch = self._dispatch
        fbs = self.feedback
        unpacks = self._tpdo_unpack
        lens = self._tpdo_len
        for _ in range(_MAX_FRAMES_PER_POLL):
            frame = recv()
            if frame is None:
                break
            self.frames_rx += 1
            cid, data = frame
            if cid > 0x7FF:                   # flag bits (drivers.frames) or a 29-bit id
                if cid & ERR:                 # before dispatch: its class bits may look like a COB-ID
                    said = self.link.error_frame(now_s, cid & 0x1FFFFFFF, data)
                    if said is not None:
                        self._event(now_s, None, "can_error", said[0], logging.ERROR if said[1] else logging.WARNING)
                    continue
                kind_i = None if cid & EFF else dispatch.get(cid & 0x1FFFFFFF)
                if kind_i is not None and cid & RTR:   # a remote frame of a drive's COB-ID
                    if kind_i[0] == _K_SDO:           # an SDO answer: a cyclic job's, else another master's
                        self._sdo_answer(kind_i[1], b"")
                    else:
                        self._garbage(now_s, kind_i[1], "remote or error frame")
                    continue
            else:
                kind_i = dispatch.get(cid)
            if kind_i is None:
                self.frames_ignored += 1      # another device's frame (no kernel filter here)
                continue
            kind, i = kind_i
            if kind == _K_SDO:                # an SDO answer: a cyclic job's, else another master's
                self._sdo_answer(i, data)
                continue
            if kind == _K_TPDO:
                if len(data) != lens[i]:
                    self._garbage(now_s, i, f"TPDO with {len(data)} data bytes, expected {lens[i]}")
                    continue
                sw, pos, tq = unpacks[i](data)
                fb = fbs[i]
                if sw != fb.statusword:
                    fb.statusword = sw
                    fb.state = st = pw.decode_state(sw)
                    fb.fault = st == pw.FAULT or st == pw.FAULT_REACTION_ACTIVE
                fb.position_counts = pos
                fb.torque_permille = tq
                sc = self._scales[i]
                fb.rest_length_m = sc.length_from_counts(pos)
                fb.torque_nm = sc.torque_from_permille(tq)
                fb.tension_n = sc.tension_from_permille(tq)
                fb.last_tpdo_s = now_s
                fb.tpdo_count += 1
                if self._got_tpdo[i]:
                    fb.late_total += 1
                self._got_tpdo[i] = True
                if fb.missed_consecutive:
                    self._event(now_s, fb.node_id, "tpdo_missed", f"{self._who(i)}: TPDO back after "
                                f"{fb.missed_consecutive} missed cycles")
                    fb.missed_consecutive = 0
            elif kind == _K_HB:
                if len(data) != 1:
                    self._garbage(now_s, i, f"heartbeat with {len(data)} data bytes, expected 1")
                    continue
                self._handle_heartbeat(now_s, i, data[0])
            else:
                self._handle_emcy(now_s, i, data)
        else:
            self._event(now_s, None, "overflow", f"more than {_MAX_FRAMES_PER_POLL} frames pending "
                        f"in one poll; the rest is read next cycle", logging.WARNING)
        self._homing_mode_step(now_s)
        self._jobs_poll(now_s)
        timeout = self._hb_timeout_s
        for i, fb in enumerate(fbs):
            if fb.heartbeat_ok and heartbeat_late(fb.last_heartbeat_s, now_s, timeout):
                fb.heartbeat_ok = False
                age = now_s - fb.last_heartbeat_s if fb.last_heartbeat_s is not None else float("inf")
                self._event(now_s, fb.node_id, "heartbeat_lost", f"{self._who(i)}: heartbeat lost "
                            f"(last {age:.3f} s ago, timeout {timeout:g} s)", logging.ERROR)
        try:
            self._send_heartbeat_if_due(now_s)
        except (can.CanError, OSError) as e:
            self._tx_fault(now_s, self.link.tx_failed(now_s, e, "the master heartbeat"))
        if self.link.bus_off:
            raise DriveError(f"CAN bus-off: {self.link.last}; no setpoint reaches the drives", step="bus",
                             code="E_CAN_BUS_OFF")
        return fbs

    def _handle_heartbeat(self, now_s: float, i: int, state: int) -> None:
        fb = self.feedback[i]
        name = NMT_STATE_NAMES.get(state)
        if name is None:
            self._garbage(now_s, i, f"heartbeat with unknown NMT state 0x{state:02X}")
            return
        fb.last_heartbeat_s = now_s
        if not fb.heartbeat_ok and self.started:
            fb.heartbeat_ok = True
            self._event(now_s, fb.node_id, "heartbeat_back", f"{self._who(i)}: heartbeat back ({name})",
                        logging.WARNING)
        if name != fb.nmt_state:
            level = logging.INFO if name == "operational" else logging.ERROR
            extra = " (the drive rebooted)" if state == 0x00 and self.started else ""
            fb.boots += bool(extra)
            self._event(now_s, fb.node_id, "nmt", f"{self._who(i)}: NMT {fb.nmt_state} -> {name}{extra}",
                        level)
            fb.nmt_state = name
            if extra:
                self._booted(now_s, i)

    def send(self, now_s: float, rest_lengths_m: Sequence[float], torque_ff_nm: Sequence[float]) -> None:
        """SYNC + one RPDO per drive; rest lengths in m, torque feedforward in N*m at the motor."""
        if not self.started or self._closed:
            raise DriveError("send(): the drive set is not started (call start()) or is closed", step="send")
        n = self._n
        if len(rest_lengths_m) != n or len(torque_ff_nm) != n:
            raise DriveError(f"send(): need {n} rest lengths and {n} torques, got "
                             f"{len(rest_lengths_m)} and {len(torque_ff_nm)}", step="send")
        fbs = self.feedback
        seqs = self._seq
        targets, torques = self._targets, self._torques
        # Choose controlwords and encode every setpoint before anything is sent.
        cws = self._cws
        for i in range(n):
            seq = seqs[i]
            fb = fbs[i]
            cw = seq.step(now_s, fb.statusword)
            if seq.events:
                for t, kind, text in seq.events:
                    self._event(t, fb.node_id, kind, text,
                                logging.WARNING if kind in ("refusal", "timeout") else logging.INFO)
                seq.events.clear()
            hm = self._hm[i] is not None              # a homing mode run: hold, its controlword bit 4
            cws[i] = cw | self._hm_cw[i] if hm and cw == pw.CW_ENABLE_OPERATION else cw
            if fb.state == pw.OPERATION_ENABLED and cw == pw.CW_ENABLE_OPERATION and not hm:
                try:
                    targets[i] = self._scales[i].counts_from_length(rest_lengths_m[i])
                    torques[i] = self._scales[i].permille_from_torque(torque_ff_nm[i])
                except SetpointError as e:
                    raise DriveError(f"send(): {e}; no frame of this cycle was sent",
                                     fb.node_id, "send") from None
            else:
                targets[i] = fb.position_counts      # hold: never jump when enabling
                torques[i] = 0
        # Missed TPDO bookkeeping for the previous SYNC.
        if self._sync_outstanding:
            got = self._got_tpdo
            for i in range(n):
                if not got[i]:
                    fb = fbs[i]
                    fb.missed_total += 1
                    fb.missed_consecutive += 1
                    if fb.missed_consecutive == 1:
                        self._event(now_s, fb.node_id, "tpdo_missed",
                                    f"{self._who(i)}: no TPDO for the last SYNC", logging.WARNING)
                got[i] = False
        send = self._path.send
        packs = self._rpdo_pack
        k = -1                                   # what is being sent: SYNC, RPDO k, n: heartbeat
        try:
            send(self._sync)
            for k in range(n):
                if fbs[k].tpdo_count == 0:
                    continue  # actual position not known yet: never command a target we cannot hold
                frame, buf, _ = self._rpdo[k]
                packs[k](buf, cws[k], targets[k], torques[k])
                send(frame)
            k = n
            self._send_heartbeat_if_due(now_s)
        except (can.CanError, OSError) as e:
            what = "SYNC" if k < 0 else "the master heartbeat" if k == n else f"the RPDO of {self._who(k)}"
            self._tx_fault(now_s, self.link.tx_failed(now_s, e, what))
        self._sync_outstanding = True
        self.cycles += 1

    def _tx_fault(self, now_s: float, text: str) -> None:
        self._event(now_s, None, "send_failed", text, logging.ERROR)
        raise DriveError(text + "; the rest of this cycle's frames were not sent", step="bus", code="E_CAN_TX")

    # ------------------------------------------------------------------ power
    def request_power(self, target: str) -> None:
        if target not in POWER_TARGETS:
            raise DriveError(f"request_power: target must be one of {POWER_TARGETS}, got {target!r}",
                             step="power")
        self._target = target
        for seq in self._seq:
            seq.request(target)
        if self.drive_homing_busy:
            self._hm_interrupt(target)
        self._event(self._clock(), None, "info", f"power target {target} requested")

    def fault_reset(self) -> None:
        self._target = "disabled"
        for seq, fb in zip(self._seq, self.feedback):
            if fb.fault:
                seq.fault_reset()
            else:
                seq.request("disabled")
        self._event(self._clock(), None, "info", "fault reset requested (drives in Fault get a bit-7 edge)")

    def power_state(self) -> PowerStatus:
        errors = [s.error for s in self._seq if s.error is not None]
        # A drive whose own target fell back to quick_stop (it left Operation enabled by itself)
        # has not reached an 'enabled' request.
        reached = all(s.reached and s.target == self._target for s in self._seq)
        return PowerStatus(target=self._target, reached=reached,
                           states=tuple(fb.state for fb in self.feedback),
                           error=errors[0] if errors else None)

    # ------------------------------------------------------------------ misc
    def events(self) -> Sequence[DriveEvent]:
        if not self._events and not self._events_dropped:
            return ()          # the loop drains this every cycle: nothing allocated when empty
        out = list(self._events)
        self._events.clear()
        if self._events_dropped:
            text = f"{self._events_dropped} older events dropped (queue full)"
            log.warning("%s", text)
            out.insert(0, DriveEvent(self._clock(), None, "overflow", text))
            self._events_dropped = 0
        return out

    @property
    def bus(self) -> can.BusABC:
        return self._bus

    def close(self) -> None:
        """Disable voltage on every drive (two SYNC cycles), NMT pre-operational, release the bus."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.started:
                for _ in range(2):
                    for i, (frame, buf, _) in enumerate(self._rpdo):
                        self._rpdo_pack[i](buf, pw.CW_DISABLE_VOLTAGE, self.feedback[i].position_counts, 0)
                        self._path.send(frame)
                    self._path.send(self._sync)
                for d in self._nodes:
                    self._nmt(pdo.NMT_PRE_OPERATIONAL, d.node_id)
        except Exception:
            log.exception("close(): could not send the disable frames")
        finally:
            self.started = False
            if self._owns_bus:
                self._bus.shutdown()
