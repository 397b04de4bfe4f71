"""Start-up SDO configuration of one CiA 402 drive: what to write, in which order, what to verify.

`config_plan(...)` is pure (plain tuples); `apply_plan(sdo, plan, ...)` runs it on a canopen
SdoClient (blocking; start-up only) and raises DriveError naming the node, the step and the
object on an abort, a timeout or a read-back mismatch.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

from .base import DriveError
from .pdo import rpdo_cob_id, tpdo_cob_id

__all__ = ["SdoEntry", "config_plan", "interpolation_period", "apply_plan", "RPDO1_MAPPING",
           "TPDO1_MAPPING", "CIA402_DEVICE_PROFILE", "MODE_CSP"]

log = logging.getLogger(__name__)

MODE_CSP = 8
CIA402_DEVICE_PROFILE = 402            # low 16 bits of 0x1000
RPDO1_MAPPING = (0x60400010, 0x607A0020, 0x60B20010)   # controlword, target position, torque offset
TPDO1_MAPPING = (0x60410010, 0x60640020, 0x60770010)   # statusword, position actual, torque actual
PDO_DISABLED = 0x80000000


@dataclass(frozen=True, slots=True)
class SdoEntry:
    """One object to write (and then verify). value None: read/verify only."""

    index: int
    sub: int
    value: int | None
    label: str
    verify: bool = True

    def where(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X} ({self.label})"


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (sub1 value u8, sub2 index i8) with value * 10**index == period_s exactly."""
    if not period_s > 0:
        raise ValueError(f"cycle period must be > 0 s, got {period_s!r}")
    for index in (-3, -4, -5, -6, -2, -1, 0):
        value = period_s / 10.0 ** index
        if abs(value - round(value)) < 1e-6 * max(1.0, value) and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"cycle period {period_s!r} s is not representable in 0x60C2 "
                     f"(1..255 x 10^index s, index -6..0)")


def config_plan(node_id: int, rated_torque_mnm: int, cycle_period_s: float, *,
                master_node_id: int, consumer_timeout_s: float,
                producer_period_s: float) -> tuple[SdoEntry, ...]:
    """The ordered SDO writes of the contract (PDOs disabled while remapped, CiA 301)."""
    value, index = interpolation_period(cycle_period_s)
    consumer_ms = round(consumer_timeout_s * 1000)
    producer_ms = round(producer_period_s * 1000)
    if not 1 <= consumer_ms <= 0xFFFF:
        raise ValueError(f"drive_consumer_timeout must be 1..65535 ms, got {consumer_ms} ms")
    if not 1 <= producer_ms <= 0xFFFF:
        raise ValueError(f"drive_heartbeat_period must be 1..65535 ms, got {producer_ms} ms")
    if not 1 <= master_node_id <= 127:
        raise ValueError(f"master_node_id must be 1..127, got {master_node_id}")
    r, t = rpdo_cob_id(node_id), tpdo_cob_id(node_id)
    e = SdoEntry
    plan = [
        e(0x1400, 1, PDO_DISABLED | r, "RPDO1 COB-ID, disabled", verify=False),
        e(0x1600, 0, 0, "RPDO1 mapping count, cleared", verify=False),
        *(e(0x1600, k + 1, m, f"RPDO1 mapping {k + 1}") for k, m in enumerate(RPDO1_MAPPING)),
        e(0x1600, 0, len(RPDO1_MAPPING), "RPDO1 mapping count"),
        e(0x1400, 2, 1, "RPDO1 transmission type (synchronous)"),
        e(0x1400, 1, r, "RPDO1 COB-ID, enabled"),
        e(0x1800, 1, PDO_DISABLED | t, "TPDO1 COB-ID, disabled", verify=False),
        e(0x1A00, 0, 0, "TPDO1 mapping count, cleared", verify=False),
        *(e(0x1A00, k + 1, m, f"TPDO1 mapping {k + 1}") for k, m in enumerate(TPDO1_MAPPING)),
        e(0x1A00, 0, len(TPDO1_MAPPING), "TPDO1 mapping count"),
        e(0x1800, 2, 1, "TPDO1 transmission type (every SYNC)"),
        e(0x1800, 1, t, "TPDO1 COB-ID, enabled"),
        e(0x6060, 0, MODE_CSP, "modes of operation = CSP"),
        e(0x60C2, 1, value, "interpolation time period value"),
        e(0x60C2, 2, index, "interpolation time index"),
        e(0x6076, 0, rated_torque_mnm, "motor rated torque (mN*m)"),
        e(0x1017, 0, producer_ms, "producer heartbeat time (ms)"),
        e(0x1016, 1, (master_node_id << 16) | consumer_ms, "consumer heartbeat (master id, ms)"),
    ]
    return tuple(plan)


def _var(sdo, index: int, sub: int):
    obj = sdo[index]
    return obj if hasattr(obj, "raw") else obj[sub]


def _name(node_id: int, cable: str | None) -> str:
    return f"drive node {node_id}" + (f" (cable {cable})" if cable is not None else "")


def apply_plan(sdo, node_id: int, plan, cable: str | None = None, between=None) -> None:
    """Check the device type, write every entry, then read back and verify every one.

    sdo: canopen SdoClient (its RESPONSE_TIMEOUT already set). between(): called between
    transfers (the master uses it to keep its heartbeat going). Raises DriveError.
    """
    import canopen  # start-up only

    who = _name(node_id, cable)

    def call(step, entry_where, fn):
        if between is not None:
            between()
        try:
            return fn()
        except canopen.SdoAbortedError as exc:
            raise DriveError(f"{who}: start-up step '{step}' {entry_where}: SDO abort {exc}",
                             node_id, step) from None
        except (canopen.SdoCommunicationError, OSError) as exc:
            raise DriveError(f"{who}: start-up step '{step}' {entry_where}: {exc}",
                             node_id, step) from None

    devtype = call("SDO read", "0x1000:00 (device type)", lambda: _var(sdo, 0x1000, 0).raw)
    if devtype & 0xFFFF != CIA402_DEVICE_PROFILE:
        raise DriveError(f"{who}: start-up step 'SDO verify' 0x1000:00 (device type) = 0x{devtype:08X} "
                         f"is not a CiA 402 drive (expected low word 0x{CIA402_DEVICE_PROFILE:04X})",
                         node_id, "SDO verify")
    for en in plan:
        if en.index == 0x6076:
            # The motor's rated torque may be read-only on a real drive: write only if it differs.
            now = call("SDO read", en.where(), lambda en=en: _var(sdo, en.index, en.sub).raw)
            if now == en.value:
                continue
        call("SDO write", f"{en.where()} = {en.value:#x}",
             lambda en=en: setattr(_var(sdo, en.index, en.sub), "raw", en.value))
    final = {}
    for en in plan:                 # the last write of an object is what must be read back
        if en.verify:
            final[(en.index, en.sub)] = en
    for en in final.values():
        got = call("SDO verify", en.where(), lambda en=en: _var(sdo, en.index, en.sub).raw)
        if got != en.value:
            raise DriveError(f"{who}: start-up step 'SDO verify' {en.where()} read back {got:#x}, "
                             f"expected {en.value:#x}", node_id, "SDO verify")
    log.info("%s: %d objects configured and verified", who, len(final))
