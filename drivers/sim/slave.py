"""One simulated CiA 402 servo drive (CANopen slave) on the drives contract.

The drive owns no bus and no clock: :class:`SimNetwork` feeds it frames with
``on_frame``-style methods and calls :meth:`SimSlave.tick` with the current time (s); it
sends through a ``send(can_id, data)`` callable. Its servo and motor are drive ``index`` of a
shared :class:`~drivers.sim.plant.Plant`; ``drive`` is that drive's
:class:`~drivers.sim.truth.DriveTruth` (node id, EDS).

- NMT slave: Initialising -> boot-up message (0x700+id, [0x00]) -> Pre-operational; start
  (0x01), stop (0x02), pre-operational (0x80), reset node (0x81: every object back to its EDS
  default, power state machine restarted) and reset communication (0x82: 0x1000-0x1FFF back
  to defaults) each answered as CiA 301 says. PDOs only in Operational; SDO and EMCY in
  Pre-operational and Operational; heartbeat in every state.
- SDO server: ``canopen.LocalNode`` built from the EDS (expedited and segmented transfers);
  live objects (0x6041, 0x6064, 0x6077, 0x6061, 0x603F, 0x1001, ...) are served by read
  callbacks, configuration writes are validated by write callbacks (an invalid value is
  refused with an SDO abort and changes nothing).
- RPDO1 (0x200+id, 8 bytes: controlword, target position, torque offset) is decoded with a
  precompiled struct and actuated at the next SYNC (transmission type 1); on every SYNC the
  drive samples and sends TPDO1 (0x180+id: statusword, position actual, torque actual).
- Producer heartbeat every 0x1017 ms; consumer heartbeat 0x1016 sub1 = (node << 16) | ms:
  monitoring starts with the first heartbeat of that node; when it is late the drive sends
  EMCY 0x8130 and quick-stops (Operation enabled -> Quick stop active; Ready to switch on /
  Switched on -> Switch on disabled). When the heartbeat returns it sends EMCY 0x0000; the
  drive stays stopped until the master re-enables it.
- CiA 402 power state machine driven by controlword (from RPDO or SDO); in CSP (0x6060 = 8)
  and Operation enabled the servo follows 0x607A, the setpoint interpolated linearly over
  the interpolation period 0x60C2, with the torque offset 0x60B2 added as torque feed-forward
  (motor torque, + toward increasing counts, per mille of 0x6076), limited by 0x6072; 0x6077
  reports the motor torque in the same sign. In every other state the servo holds the
  position it had when it left Operation enabled (a position hold, no feed-forward). Quick stop active is left
  only by disable voltage (transition 12), never back to Operation enabled directly.
- Following error |demand - actual| > 0x6065 (counts; 0xFFFFFFFF = off) in Operation
  enabled: EMCY 0x8611, Fault reaction active, then Fault. Fault reset (rising edge of
  controlword bit 7) in Fault -> Switch on disabled and EMCY 0x0000.
- Malformed frames on the drive's COB-IDs (wrong length, remote frames, undecodable SDO) are
  ignored and counted in ``garbage_frames`` (no EMCY flood).

- A drive profile (drivers.sim.profile) chooses the PDO mapping (fixed, limited), absent
  objects, a boot delay, an encoder offset; PDOs are coded after the mapping; RPDO type 255
  acts on receipt; without 0x60C2 the setpoint is interpolated over 0x1006 or the SYNC period.

- A profile with ``homing_methods`` has CiA 402 homing mode 6 (drivers.sim.homing).

Limitations (documented, refused by SDO abort): PDO COB-IDs can only toggle their valid bit
(bit 31); TPDO transmission type 1 only; modes CSP (8) and, if offered, homing (6).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable

import canopen
from canopen.sdo.exceptions import SdoAbortedError

from . import profile as prof
from .faults import DriveFaults, garbage_frame
from .homing import HOMING_MODE, SimHoming, add_homing_objects
from .plant import Plant
from .sdo_checks import write_abort

__all__ = ["SimSlave", "STATUSWORD", "NOT_READY", "SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON",
           "SWITCHED_ON", "OPERATION_ENABLED", "QUICK_STOP_ACTIVE", "FAULT_REACTION_ACTIVE",
           "FAULT", "NMT_BOOT", "NMT_PREOP", "NMT_OPERATIONAL", "NMT_STOPPED"]

log = logging.getLogger(__name__)

EMCY_STRUCT = struct.Struct("<HBH3x")
HB_BOOT = b"\x00"

NMT_BOOT = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PREOP = 0x7F
NMT_NAMES = {NMT_BOOT: "boot-up", NMT_STOPPED: "stopped", NMT_OPERATIONAL: "operational",
             NMT_PREOP: "pre-operational"}

NOT_READY = "Not ready to switch on"
SWITCH_ON_DISABLED = "Switch on disabled"
READY_TO_SWITCH_ON = "Ready to switch on"
SWITCHED_ON = "Switched on"
OPERATION_ENABLED = "Operation enabled"
QUICK_STOP_ACTIVE = "Quick stop active"
FAULT_REACTION_ACTIVE = "Fault reaction active"
FAULT = "Fault"

# statusword of each state: state bits (0-3, 5, 6) + voltage enabled (bit 4); bit 9 remote
# is added always, bit 12 (CSP: following the command) and 13 (following error) as they apply.
STATUSWORD = {
    NOT_READY: 0x0000,
    SWITCH_ON_DISABLED: 0x0060,
    READY_TO_SWITCH_ON: 0x0031,
    SWITCHED_ON: 0x0033,
    OPERATION_ENABLED: 0x0037,
    QUICK_STOP_ACTIVE: 0x0017,
    FAULT_REACTION_ACTIVE: 0x001F,
    FAULT: 0x0008,
}
SW_REMOTE = 0x0200
SW_CSP_FOLLOWING = 0x1000
SW_FOLLOWING_ERROR = 0x2000

EMCY_HEARTBEAT = 0x8130
EMCY_FOLLOWING = 0x8611
EMCY_RESET = 0x0000

ABORT_PARAM_INCOMPATIBLE = 0x06040043

INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1


def _clamp16(x: float) -> int:
    return min(32767, max(-32768, round(x)))


def _clamp32(x: float) -> int:
    return min(INT32_MAX, max(INT32_MIN, round(x)))


class SimSlave:
    """A simulated CiA 402 drive; see the module docstring for its behaviour."""

    def __init__(self, drive, index: int, plant: Plant, send: Callable[[int, bytes], None],
                 faults: DriveFaults | None = None, take_emcy: Callable[[], int | None] | None = None,
                 eds_path: str | None = None, profile: prof.DriveProfile | None = None) -> None:
        self.drive = drive                  # drivers.sim.truth.DriveTruth
        self.node_id = drive.node_id
        self.index = index
        self.plant = plant
        self._send_raw = send
        self.faults = faults if faults is not None else DriveFaults()
        self._take_emcy = take_emcy or self._take_local_emcy
        self.node = canopen.LocalNode(self.node_id, eds_path or drive.eds_path)
        # canopen's NmtSlave would start its own periodic heartbeat on a 0x1017 write: this
        # drive produces its heartbeat itself (deterministic, switchable by the fault).
        self.node._write_callbacks = [cb for cb in self.node._write_callbacks
                                      if cb != self.node.nmt.on_write]
        self.node.add_read_callback(self._on_sdo_read)
        self.node.add_write_callback(self._on_sdo_write)
        self.node.sdo.network = self  # SdoServer answers through send_message below
        self.od = self.node.object_dictionary
        self.od[0x1018][4].default = 0x0CD50000 + self.node_id     # serial: one per drive (homing file)
        self.profile = profile if profile is not None else prof.DEFAULT_PROFILE
        prof.shape_dictionary(self.od, self.profile)
        add_homing_objects(self.od, self.profile.homing_methods)
        self.homing = SimHoming(self.profile.homing_methods)
        self._modes = (0, 8, HOMING_MODE) if self.homing.offered else (0, 8)
        self.encoder_offset_counts = self.profile.encoder_offset_counts
        self.torque_sign = -1 if self.node_id in self.profile.torque_reversed else 1  # 1: CiA 402
        self._boot_at_s: float | None = None
        self._live = {0x6041: self.statusword, 0x6064: self.position_counts, 0x6077: self.torque_permille,
                      0x6061: lambda: self.mode if self.mode in self._modes else 0, 0x603F: lambda: self.error_code,
                      0x1001: lambda: self.error_register, 0x6040: lambda: self.controlword,
                      0x607A: lambda: self.target_counts, 0x60B2: lambda: self.torque_offset_permille}
        self._last_sync_s: float | None = None
        self.sync_period_s: float | None = None
        self.cob_rpdo = 0x200 + self.node_id
        self.cob_tpdo = 0x180 + self.node_id
        self.cob_sdo_rx = 0x600 + self.node_id
        self.cob_sdo_tx = 0x580 + self.node_id
        self.cob_emcy = 0x080 + self.node_id
        self.cob_hb = 0x700 + self.node_id
        # counters
        self.garbage_frames = 0
        self.rpdo_count = 0
        self.sync_count = 0
        self.tpdo_count = 0
        self.emcy_sent: list[int] = []
        self.heartbeats_sent = 0
        self.max_following_error_counts = 0
        self.powered = False
        self._written: tuple[int, int] | None = None
        self._deferred_cw: int | None = None
        self._reset_application()
        self._reset_communication()
        self.nmt_state = NMT_BOOT

    # ------------------------------------------------------------------ dictionary (profile)
    def _build_codecs(self) -> None:
        """The PDO frame layouts after the current mapping (0x1600 / 0x1A00)."""
        self.rpdo_objects, self._rpdo_struct = prof.pdo_layout(self._od_value, 0x1600, prof.SIM_RPDO_OBJECTS)
        self.tpdo_objects, self._tpdo_struct = prof.pdo_layout(self._od_value, 0x1A00, prof.SIM_TPDO_OBJECTS)
        self.rpdo_on_receipt = self._od_value(0x1400, 2) == 255

    # ------------------------------------------------------------------ helpers
    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        """canopen's SdoServer calls this (Network API) to answer."""
        self._send_raw(can_id, bytes(data))

    def _send(self, can_id: int, data: bytes) -> None:
        self._send_raw(can_id, data)

    def _take_local_emcy(self) -> int | None:
        code, self.faults.emcy_pending = self.faults.emcy_pending, None
        return code

    def _od_value(self, index: int, sub: int = 0):
        obj = self.od[index]
        if sub or not isinstance(obj, canopen.objectdictionary.ODVariable):
            obj = obj[sub]
        raw = self.node.data_store.get(index, {}).get(sub)
        if raw is not None:
            return obj.decode_raw(raw)
        return obj.value if obj.value is not None else obj.default

    @property
    def nmt_name(self) -> str:
        return NMT_NAMES.get(self.nmt_state, f"0x{self.nmt_state:02X}")

    def statusword(self) -> int:
        sw = STATUSWORD[self.state] | SW_REMOTE
        if self.state == OPERATION_ENABLED and self.mode == 8:
            sw |= SW_CSP_FOLLOWING
        elif self.state == OPERATION_ENABLED and self.mode == HOMING_MODE:
            sw |= self.homing.statusword_bits()
        if self.following_error_fault:
            sw |= SW_FOLLOWING_ERROR
        return sw

    def position_counts(self) -> int:
        return _clamp32(self.plant.counts(self.index) + self.encoder_offset_counts)

    def torque_permille(self) -> int:
        if self.profile.brake and self.state != OPERATION_ENABLED:
            return 0                        # the brake carries the load, the motor no current
        return _clamp16(self.torque_sign * self.plant.torque_actual_nm(self.index) * 1000.0 / self.rated_torque_nm)

    def following_error_counts(self) -> int:
        return self.plant.following_error_counts(self.index)

    # ------------------------------------------------------------------ resets
    def _reset_application(self) -> None:
        """Power-on / reset node: manufacturer and profile objects to defaults."""
        for index in [k for k in self.node.data_store if k >= 0x2000]:
            del self.node.data_store[index]
        self.state = NOT_READY
        self.controlword = 0
        self.target_counts = self.position_counts()
        self.torque_offset_permille = 0
        self.error_code = 0
        self.error_register = 0
        self.following_error_fault = False
        self._pending_rpdo: tuple[int, int, int] | None = None
        self.homing.reset()
        self._cache_profile()
        self.plant.hold(self.index)
        self.plant.set_torque_offset(self.index, 0.0)   # a power cycle: no feed-forward survives it
        self.state = SWITCH_ON_DISABLED  # self-test done: automatic transition 1

    def _reset_communication(self) -> None:
        for index in [k for k in self.node.data_store if 0x1000 <= k < 0x2000]:
            del self.node.data_store[index]
        self._cache_comm()
        self._hb_next_s: float | None = None
        self._consumer_last_s: float | None = None
        self._consumer_expired = False
        self._garbage_turn = 0

    def _cache_comm(self) -> None:
        self.heartbeat_period_s = self._od_value(0x1017) / 1000.0
        v = self._od_value(0x1016, 1)
        self.consumer_node = (v >> 16) & 0x7F
        self.consumer_timeout_s = (v & 0xFFFF) / 1000.0
        self.rpdo_valid = not (self._od_value(0x1400, 1) & 0x80000000)
        self.tpdo_valid = not (self._od_value(0x1800, 1) & 0x80000000)
        self._build_codecs()

    def _cache_profile(self) -> None:
        mode, self.mode = getattr(self, "mode", None), self._od_value(0x6060)
        if mode is not None and mode != self.mode and self.state == OPERATION_ENABLED:
            self.plant.hold(self.index)           # a mode switch: hold here until the new mode commands
            self.plant.set_torque_offset(self.index, 0.0)
        self.following_window = self._od_value(0x6065)
        self.rated_torque_nm = self._od_value(0x6076) / 1000.0
        self.max_torque_permille = self._od_value(0x6072)
        if 0x60C2 in self.od:
            self.interpolation_s = self._od_value(0x60C2, 1) * 10.0 ** self._od_value(0x60C2, 2)
        elif 0x1006 in self.od and self._od_value(0x1006):
            self.interpolation_s = self._od_value(0x1006) * 1e-6
        else:
            self.interpolation_s = None     # the measured SYNC period (sync_period_s)
        if 0x607D in self.od:
            self.position_limits = (self._od_value(0x607D, 1), self._od_value(0x607D, 2))
        else:
            self.position_limits = (INT32_MIN, INT32_MAX)
        self.plant.set_torque_limit(self.index, self.max_torque_permille / 1000.0 * self.rated_torque_nm)

    def power_on(self, now_s: float) -> None:
        """Switch the drive on: boot-up message (after the profile's boot delay), Pre-operational.
        A profile that loses the zero restarts the position counter at 0 here."""
        self.powered = True
        if self.profile.lose_zero_on_power_cycle:
            self.encoder_offset_counts = 0
            self.encoder_offset_counts = self.profile.encoder_offset_counts - self.position_counts()
        self._nmt_reset(now_s, node=True)

    def _nmt_reset(self, now_s: float, node: bool) -> None:
        if node:
            self._reset_application()
        self._reset_communication()
        self.nmt_state = NMT_BOOT
        self._hb_next_s = None
        self._boot_at_s = now_s + self.profile.boot_delay_s
        if self.profile.boot_delay_s <= 0.0:
            self._boot(now_s)

    def _boot(self, now_s: float) -> None:
        self._boot_at_s = None
        self._send(self.cob_hb, HB_BOOT)  # boot-up message, sent even under heartbeat_stop
        self.nmt_state = NMT_PREOP
        self._hb_next_s = now_s + self.heartbeat_period_s if self.heartbeat_period_s > 0 else None

    # ------------------------------------------------------------------ frames
    def on_nmt(self, now_s: float, data: bytes) -> None:
        if len(data) != 2:
            self.garbage_frames += 1
            return
        cs, node = data[0], data[1]
        if node not in (0, self.node_id):
            return
        if self._boot_at_s is not None and cs in (0x01, 0x02, 0x80):
            return                                   # still initialising (boot delay)
        if cs == 0x01:
            self.nmt_state = NMT_OPERATIONAL
        elif cs == 0x02:
            self.nmt_state = NMT_STOPPED
        elif cs == 0x80:
            self.nmt_state = NMT_PREOP
        elif cs == 0x81:
            self._nmt_reset(now_s, node=True)
        elif cs == 0x82:
            self._nmt_reset(now_s, node=False)
        else:
            self.garbage_frames += 1

    def on_sync(self, now_s: float, data: bytes) -> None:
        if len(data) != 0:
            self.garbage_frames += 1
            return
        if self.nmt_state != NMT_OPERATIONAL:
            return
        if self._last_sync_s is not None and now_s > self._last_sync_s:
            self.sync_period_s = now_s - self._last_sync_s
        self._last_sync_s = now_s
        self.sync_count += 1
        pending = self._pending_rpdo
        if pending is not None:
            self._pending_rpdo = None
            self._actuate(now_s, pending)
        if self.tpdo_valid and not self.faults.tpdo_stop:
            self._send(self.cob_tpdo, self._tpdo_struct.pack(*[self._live[o]() for o in self.tpdo_objects]))
            self.tpdo_count += 1
        if self.faults.garbage:
            self._send_garbage()

    def on_rpdo(self, now_s: float, data: bytes, remote: bool = False) -> None:
        if remote or len(data) != self._rpdo_struct.size:
            self.garbage_frames += 1
            return
        if self.nmt_state != NMT_OPERATIONAL or not self.rpdo_valid:
            return
        self.rpdo_count += 1
        vals = dict(zip(self.rpdo_objects, self._rpdo_struct.unpack(data)))
        rx = (vals.get(0x6040, self.controlword), vals.get(0x607A, self.target_counts), vals.get(0x60B2, 0))
        if self.rpdo_on_receipt:
            self._actuate(now_s, rx)        # transmission type 255: applied on receipt
        else:
            self._pending_rpdo = rx

    def _actuate(self, now_s: float, rx: tuple[int, int, int]) -> None:
        cw, target, offset = rx
        lo, hi = self.position_limits       # 0x607D: the drive never goes past its limits
        target = lo if target < lo else (hi if target > hi else target)
        self.target_counts = target
        self.torque_offset_permille = offset
        self._controlword(now_s, cw)
        if self.state == OPERATION_ENABLED and self.mode == 8:
            period = self.interpolation_s if self.interpolation_s is not None else (self.sync_period_s or 0.0)
            self.plant.set_target_counts(self.index, target - self.encoder_offset_counts, period)
            self.plant.set_torque_offset(self.index, self.torque_sign * offset * self.rated_torque_nm / 1000.0)

    def on_sdo(self, now_s: float, data: bytes, remote: bool = False) -> None:
        if remote or len(data) != 8:
            self.garbage_frames += 1
            return
        if self.nmt_state not in (NMT_PREOP, NMT_OPERATIONAL):
            return
        sdo = self.node.sdo
        if sdo._index is None:  # an abort needs an index; take the request's
            sdo._index, sdo._subindex = struct.unpack_from("<HB", data, 1)
        try:
            sdo.on_request(self.cob_sdo_rx, bytearray(data), now_s)
        except Exception:  # noqa: BLE001 - a malformed request must not kill the drive
            self.garbage_frames += 1
            log.warning("node %d: undecodable SDO request %s", self.node_id, data.hex())
        self.after_sdo(now_s)

    def on_heartbeat(self, now_s: float, producer: int, data: bytes, remote: bool = False) -> None:
        """A heartbeat of another node (the master's feeds the consumer heartbeat)."""
        if producer != self.consumer_node or self.consumer_timeout_s <= 0:
            return
        if remote or len(data) != 1:
            self.garbage_frames += 1
            return
        self._consumer_last_s = now_s
        if self._consumer_expired:
            self._consumer_expired = False
            self.error_register &= ~0x10
            if not self.error_code:
                self.error_register = 0
            self._emcy(EMCY_RESET)

    # ------------------------------------------------------------------ time
    def tick(self, now_s: float) -> None:
        """Periodic duties after the plant was advanced to ``now_s``."""
        if not self.powered:
            return
        if self.faults.reboot_pending:           # one-shot: a power cycle (fault "reboot")
            self.faults.reboot_pending = False
            return self.power_on(now_s)
        if self._boot_at_s is not None:
            if now_s >= self._boot_at_s:
                self._boot(now_s)
            return
        f = self.faults
        self.plant.set_snapped(self.index, f.snap)
        self.plant.set_stalled(self.index, f.stall)
        self.plant.set_spike(self.index, f.spike_n)
        code = self._take_emcy()
        if code is not None:
            self._fault(code)
        if self.state == FAULT_REACTION_ACTIVE:
            self.state = FAULT  # the reaction (hold) is immediate in the sim
        if self.state == OPERATION_ENABLED:
            fe = self.following_error_counts()
            if fe > self.max_following_error_counts:
                self.max_following_error_counts = fe
            if self.following_window != 0xFFFFFFFF and fe > self.following_window:
                self.following_error_fault = True
                log.warning("node %d: following error %d counts > window %d", self.node_id, fe, self.following_window)
                self._fault(EMCY_FOLLOWING)
        if (self.consumer_timeout_s > 0 and self._consumer_last_s is not None
                and not self._consumer_expired
                and now_s - self._consumer_last_s > self.consumer_timeout_s):
            self._consumer_expired = True
            log.warning("node %d: master heartbeat (node %d) lost for %.3f s > %.3f s: quick stop",
                        self.node_id, self.consumer_node, now_s - self._consumer_last_s,
                        self.consumer_timeout_s)
            self.error_register |= 0x11
            self._emcy(EMCY_HEARTBEAT)
            if self.state == OPERATION_ENABLED:
                self._enter(QUICK_STOP_ACTIVE)
            elif self.state in (READY_TO_SWITCH_ON, SWITCHED_ON):
                self._enter(SWITCH_ON_DISABLED)
        if self._hb_next_s is not None and now_s >= self._hb_next_s:
            if not f.heartbeat_stop:
                self._send(self.cob_hb, bytes((self.nmt_state,)))
                self.heartbeats_sent += 1
            self._hb_next_s += self.heartbeat_period_s
            if self._hb_next_s <= now_s:
                self._hb_next_s = now_s + self.heartbeat_period_s

    def next_deadline_s(self) -> float | None:
        """When :meth:`tick` has something to do next (for a blocking receive timeout)."""
        t = self._hb_next_s if self._boot_at_s is None else self._boot_at_s
        if self.consumer_timeout_s > 0 and self._consumer_last_s is not None and not self._consumer_expired:
            c = self._consumer_last_s + self.consumer_timeout_s
            t = c if t is None or c < t else t
        return t

    # ------------------------------------------------------------------ CiA 402
    def _enter(self, state: str) -> None:
        if state == self.state:
            return
        log.info("node %d: %s -> %s", self.node_id, self.state, state)
        if self.state == OPERATION_ENABLED or state in (QUICK_STOP_ACTIVE, FAULT_REACTION_ACTIVE):
            self.plant.hold(self.index)  # stop following; hold (decelerate to) this position
            self.plant.set_torque_offset(self.index, 0.0)
        if state == OPERATION_ENABLED:
            # CSP: the demand starts at the actual position until the first setpoint
            self.plant.hold(self.index)
        self.state = state

    def _controlword(self, now_s: float, cw: int) -> None:
        prev = self.controlword
        self.controlword = cw
        st = self.state
        if self.mode == HOMING_MODE:
            self.homing.controlword(self, cw, st == OPERATION_ENABLED and cw & 0x8F == 0x0F)
        if st == FAULT:
            if cw & 0x80 and not prev & 0x80:
                self.error_code = 0
                self.error_register &= 0x10  # a lost master heartbeat is still lost
                if self.error_register:
                    self.error_register |= 0x01
                self.following_error_fault = False
                self._enter(SWITCH_ON_DISABLED)
                self._emcy(EMCY_RESET)
            return
        if st in (FAULT_REACTION_ACTIVE, NOT_READY) or cw & 0x80:
            return
        if not cw & 0x02:                                   # disable voltage
            if st != SWITCH_ON_DISABLED:
                self._enter(SWITCH_ON_DISABLED)
        elif cw & 0x06 == 0x02:                             # quick stop
            if st == OPERATION_ENABLED:
                self._enter(QUICK_STOP_ACTIVE)
            elif st in (READY_TO_SWITCH_ON, SWITCHED_ON):
                self._enter(SWITCH_ON_DISABLED)
        elif cw & 0x07 == 0x06:                             # shutdown
            if st in (SWITCH_ON_DISABLED, SWITCHED_ON, OPERATION_ENABLED):
                self._enter(READY_TO_SWITCH_ON)
        elif cw & 0x0F == 0x07:                             # switch on / disable operation
            if st in (READY_TO_SWITCH_ON, OPERATION_ENABLED):
                self._enter(SWITCHED_ON)
        elif cw & 0x0F == 0x0F:                             # enable operation
            if st == SWITCHED_ON:
                self._enter(OPERATION_ENABLED)
            elif st == READY_TO_SWITCH_ON:
                self._enter(SWITCHED_ON)                    # 3, then 4 on the next command

    def _fault(self, code: int) -> None:
        if self.state in (FAULT, FAULT_REACTION_ACTIVE):
            if code != self.error_code:
                self._emcy(code)
            return
        self.error_code = code
        self.error_register |= 0x01 | (0x20 if code >> 8 in (0x86, 0x85, 0x84) else 0)
        self._enter(FAULT_REACTION_ACTIVE)
        self._emcy(code)

    def _emcy(self, code: int) -> None:
        if self.nmt_state not in (NMT_PREOP, NMT_OPERATIONAL):
            return
        self._send(self.cob_emcy, EMCY_STRUCT.pack(code, self.error_register & 0xFF, self.error_code))
        self.emcy_sent.append(code)
        if len(self.emcy_sent) > 64:
            del self.emcy_sent[:32]

    def _send_garbage(self) -> None:
        """Fault 'garbage': a malformed frame on one of this drive's COB-IDs."""
        turn, self._garbage_turn = self._garbage_turn, (self._garbage_turn + 1) % 4
        self._send(*garbage_frame(turn, self.cob_tpdo, self.cob_emcy, self.cob_hb, self.cob_sdo_tx))

    # ------------------------------------------------------------------ SDO callbacks
    def _on_sdo_read(self, index: int, subindex: int, od):
        live = self._live.get(index)          # objects served from the drive's state
        return live() if live is not None else None

    def _on_sdo_write(self, index: int, subindex: int, od, data: bytes) -> None:
        """Validate a configuration write (SdoAbortedError refuses it, nothing changes); the
        value is stored by LocalNode after this returns, then applied by _apply_write."""
        value = od.decode_raw(data)
        code = write_abort(self, index, subindex, value)
        if code is not None:
            raise SdoAbortedError(code)
        if index == 0x1016 and subindex == 1:
            self._consumer_last_s = None  # restart monitoring with the next heartbeat
            self._consumer_expired = False
        elif index == 0x1017:
            pass
        elif index == 0x6040:
            self._deferred_cw = value
        elif index == 0x607A:
            self.target_counts = value
        elif index == 0x60B2:
            self.torque_offset_permille = value
        self._written = (index, subindex)

    def after_sdo(self, now_s: float) -> None:
        """Apply what the last SDO request wrote (LocalNode stores it after validation)."""
        w = getattr(self, "_written", None)
        if w is None:
            return
        self._written = None
        index, sub = w
        if index == 0x1017:
            self._cache_comm()
            self._hb_next_s = now_s + self.heartbeat_period_s if self.heartbeat_period_s > 0 else None
        elif index < 0x2000:
            self._cache_comm()
            if index == 0x1006:
                self._cache_profile()
        else:
            self._cache_profile()
        cw = getattr(self, "_deferred_cw", None)
        if cw is not None:
            self._deferred_cw = None
            self._controlword(now_s, cw)
