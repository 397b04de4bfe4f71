"""The drive-set interface the controller uses, and its plain data.

Times are seconds on the caller's monotonic clock (the same clock as the master's `clock`,
default time.monotonic). Lengths in m, torques in N*m at the motor, tensions in N.
"""
from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["DriveError", "DriveEvent", "EmcyInfo", "DriveFeedback", "PowerStatus", "DriveSet",
           "POWER_TARGETS"]

POWER_TARGETS = ("enabled", "disabled", "quick_stop")


class DriveError(RuntimeError):
    """A drive-set failure; the message names the node and the step (boot, SDO, NMT, ...).

    code: a stable machine-readable code (e.g. E_COMMISSIONING); problems: every finding
    behind it, one line each naming the node and the object (start-up lists them all)."""

    def __init__(self, message: str, node_id: int | None = None, step: str | None = None, *,
                 code: str = "E_DRIVE", problems: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.node_id = node_id
        self.step = step
        self.code = code
        self.problems = tuple(problems)


@dataclass(frozen=True, slots=True)
class DriveEvent:
    """Something worth telling the operator. kind: emcy, heartbeat_lost, heartbeat_back, nmt,
    transition, refusal, reached, timeout, fault_reset, garbage, tpdo_missed, overflow, info,
    can_error (an error frame: error-passive, bus-off, restart, ...), send_failed (the bus
    refused a frame: TX queue full / ENOBUFS, interface down)."""

    time_s: float
    node_id: int | None
    kind: str
    text: str


@dataclass(frozen=True, slots=True)
class EmcyInfo:
    """A decoded EMCY frame: CiA 301/402 error code and name, error register, 0x603F."""

    time_s: float
    error_code: int
    name: str
    error_register: int
    register_bits: tuple[str, ...]
    drive_error_code: int          # 0x603F carried in bytes 3-4
    manufacturer: bytes

    def text(self) -> str:
        reg = ",".join(self.register_bits) or "none"
        return (f"EMCY 0x{self.error_code:04X} {self.name}; error register 0x{self.error_register:02X} "
                f"({reg}); 0x603F = 0x{self.drive_error_code:04X}")


@dataclass(slots=True)
class DriveFeedback:
    """Latest state of one drive, updated in place by DriveSet.poll()."""

    node_id: int
    cable: str
    statusword: int | None = None
    state: str = "Unknown"                # CiA 402 state name
    position_counts: int = 0
    rest_length_m: float = float("nan")   # from position actual
    torque_permille: int = 0
    torque_nm: float = 0.0                # at the motor
    tension_n: float = float("nan")       # torque * gear / drum radius
    last_tpdo_s: float | None = None
    tpdo_count: int = 0
    missed_consecutive: int = 0           # SYNC cycles without a TPDO, in a row
    missed_total: int = 0
    late_total: int = 0                   # a second TPDO inside one cycle: the previous was late
    heartbeat_ok: bool = False
    last_heartbeat_s: float | None = None
    nmt_state: str = "unknown"            # boot-up | pre-operational | operational | stopped | unknown
    last_emcy: EmcyInfo | None = None
    emcy_count: int = 0
    fault: bool = False                   # statusword in Fault / Fault reaction active
    garbage_frames: int = 0               # frames on this drive's COB-IDs that could not be decoded
    # capabilities found at start-up (drivers.startup): torque feed-forward 0x60B2 mapped,
    # how the drive learns the cycle ("0x60C2" | "0x1006" | "SYNC"), limits written in the drive
    torque_ff: bool = True
    interpolation: str = "0x60C2"
    drive_limits: bool = False
    # 0x1018 read at start-up (drivers.identity.Identity), and the boot-up frames seen after
    # start-up: a drive that rebooted may have lost its zero (homing required again)
    identity: tuple | None = None
    boots: int = 0
    # CiA 402 homing mode offered (0x6502 bit 5, 0x6098 and 0x607C readable; drivers.homing_mode)
    homing_mode: bool = False


@dataclass(frozen=True, slots=True)
class PowerStatus:
    """Progress of the last power request: reached by all drives, or the first error."""

    target: str
    reached: bool
    states: tuple[str, ...]               # per drive, in configuration order
    error: str | None                     # e.g. a timeout naming the node and the state


class DriveSet(abc.ABC):
    """Four drives streamed cyclically. Only the loop thread calls poll/send after start()."""

    @abc.abstractmethod
    def start(self) -> None:
        """Blocking start-up (NMT reset comm, boot-up, SDO config + verify, NMT start,
        master heartbeat on). Raises DriveError naming the node and the step."""

    @abc.abstractmethod
    def poll(self, now_s: float) -> Sequence[DriveFeedback]:
        """Non-blocking: read every pending frame, update feedback in place, check heartbeats."""

    @abc.abstractmethod
    def send(self, now_s: float, rest_lengths_m: Sequence[float],
             torque_ff_nm: Sequence[float]) -> None:
        """One cycle: SYNC + one RPDO per drive (+ the master heartbeat when due)."""

    @abc.abstractmethod
    def request_power(self, target: str) -> None:
        """Set the power target ('enabled' | 'disabled' | 'quick_stop') for every drive."""

    @abc.abstractmethod
    def fault_reset(self) -> None:
        """Rising edge of controlword bit 7 on every drive in Fault; target becomes 'disabled'."""

    @abc.abstractmethod
    def power_state(self) -> PowerStatus:
        """Whether every drive reached the target, or the error (timeout) naming the drive."""

    @abc.abstractmethod
    def events(self) -> Sequence[DriveEvent]:
        """Drain the bounded event queue (oldest first; an empty sequence, possibly a shared
        one, when there is none)."""

    # CiA 402 homing mode (drivers.homing_mode): a drive set without it offers it on no drive
    drive_homing_busy = False
    drive_homing_results: Sequence = ()          # per drive: the last run's outcome, or None

    def drive_homing_offered(self) -> tuple[bool, ...]:
        """Per drive: whether it offers CiA 402 homing mode (the drive sets its own counter)."""
        return ()

    def start_drive_homing(self, position_counts: Sequence[int | None]) -> None:
        """Drive i's own homing makes its position actual read position_counts[i] where it is."""
        raise DriveError("this drive set has no CiA 402 homing mode", step="homing", code="E_CONFIG")

    def set_zero_lengths(self, zero_lengths_m: Sequence[float]) -> None:
        """Homing: from now on count 0 of drive i is the rest length zero_lengths_m[i] (m)."""
        raise DriveError("this drive set cannot be re-zeroed (homing)", step="homing", code="E_CONFIG")

    @abc.abstractmethod
    def close(self) -> None:
        """Disable the drives, stop the heartbeat, release the bus. Idempotent."""
