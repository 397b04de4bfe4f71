"""CAN bus-load budget with worst-case bit stuffing (classic CAN, 11-bit identifiers).

Pure functions on plain numbers. Frame sizes in bits, rates in Hz, periods in s, bitrate in bit/s,
load as a fraction of the bitrate (0.70 = 70 %).

Classic base frame with n data bytes: SOF 1 + identifier 11 + RTR 1 + IDE 1 + r0 1 + DLC 4
+ data 8n + CRC 15 = 34 + 8n bits are subject to bit stuffing; then CRC delimiter 1, ACK slot
+ delimiter 2, EOF 7 and the intermission 3 = 13 fixed bits. In the worst case the stuffed
region gets one stuff bit after the first 5 equal bits and then one after every further 4
(a stuff bit starts the next run), i.e. floor((34 + 8n - 1) / 4) stuff bits:
    bits(n) = 8n + 47 + floor((8n + 33) / 4)
n = 8 -> 135 bits, n = 0 (SYNC) -> 55 bits, n = 1 (heartbeat) -> 65 bits.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BusLoadError", "CycleBudget", "frame_bits", "cycle_bits", "background_bits_per_s",
           "bus_load", "max_cycle_rate_hz", "check_cycle_rate"]

_FIXED_UNSTUFFED = 13          # CRC delimiter, ACK slot + delimiter, EOF, intermission
_STUFFED_BASE = 34             # SOF .. CRC without data, 11-bit identifier


class BusLoadError(ValueError):
    """A cycle rate whose worst-case bus load exceeds the configured ceiling."""


def frame_bits(data_bytes: int) -> int:
    """Worst-case length in bits of a classic CAN data frame with an 11-bit id (incl. 3-bit IFS)."""
    if not isinstance(data_bytes, int) or not 0 <= data_bytes <= 8:
        raise ValueError(f"data_bytes must be an integer 0..8 (classic CAN), got {data_bytes!r}")
    stuffed = _STUFFED_BASE + 8 * data_bytes
    return stuffed + (stuffed - 1) // 4 + _FIXED_UNSTUFFED


def cycle_bits(n_drives: int, rpdo_bytes: int = 8, tpdo_bytes: int = 8) -> int:
    """Bits of one synchronous cycle: one SYNC + one RPDO and one TPDO per drive."""
    if not isinstance(n_drives, int) or n_drives < 0:
        raise ValueError(f"n_drives must be a non-negative integer, got {n_drives!r}")
    return frame_bits(0) + n_drives * (frame_bits(rpdo_bytes) + frame_bits(tpdo_bytes))


def background_bits_per_s(n_drives: int, drive_heartbeat_period_s: float | None,
                          master_heartbeat_period_s: float | None) -> float:
    """Heartbeat traffic (1-byte frames) amortised in bit/s; None = that heartbeat is off."""
    hb = frame_bits(1)
    total = 0.0
    for period, count in ((drive_heartbeat_period_s, n_drives), (master_heartbeat_period_s, 1)):
        if period is None:
            continue
        if not period > 0:
            raise ValueError(f"heartbeat period must be > 0 s, got {period!r}")
        total += count * hb / period
    return total


def bus_load(rate_hz: float, bitrate_bps: float, n_drives: int, *,
             drive_heartbeat_period_s: float | None = None,
             master_heartbeat_period_s: float | None = None) -> float:
    """Worst-case load fraction of the cyclic traffic (+ heartbeats if periods are given)."""
    if not bitrate_bps > 0:
        raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate_bps!r}")
    if not rate_hz >= 0:
        raise ValueError(f"cycle rate must be >= 0 Hz, got {rate_hz!r}")
    bits = cycle_bits(n_drives) * rate_hz + background_bits_per_s(
        n_drives, drive_heartbeat_period_s, master_heartbeat_period_s)
    return bits / bitrate_bps


def max_cycle_rate_hz(bitrate_bps: float, n_drives: int, ceiling: float, *,
                      drive_heartbeat_period_s: float | None = None,
                      master_heartbeat_period_s: float | None = None) -> float:
    """Highest cycle rate (Hz) whose worst-case load stays at or below `ceiling` (fraction)."""
    if not 0 < ceiling <= 1:
        raise ValueError(f"load ceiling must be in (0, 1], got {ceiling!r}")
    if not bitrate_bps > 0:
        raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate_bps!r}")
    spare = ceiling * bitrate_bps - background_bits_per_s(
        n_drives, drive_heartbeat_period_s, master_heartbeat_period_s)
    return max(spare, 0.0) / cycle_bits(n_drives)


@dataclass(frozen=True, slots=True)
class CycleBudget:
    """The numbers behind a load check (load fractions, rates in Hz, bits)."""

    rate_hz: float
    load: float
    ceiling: float
    max_rate_hz: float
    cycle_bits: int
    background_bits_per_s: float
    bitrate_bps: float


def check_cycle_rate(rate_hz: float, bitrate_bps: float, n_drives: int, ceiling: float, *,
                     drive_heartbeat_period_s: float | None = None,
                     master_heartbeat_period_s: float | None = None) -> CycleBudget:
    """Return the budget, or raise BusLoadError with the numbers if the load exceeds `ceiling`."""
    kw = dict(drive_heartbeat_period_s=drive_heartbeat_period_s,
              master_heartbeat_period_s=master_heartbeat_period_s)
    load = bus_load(rate_hz, bitrate_bps, n_drives, **kw)
    budget = CycleBudget(rate_hz=rate_hz, load=load, ceiling=ceiling,
                         max_rate_hz=max_cycle_rate_hz(bitrate_bps, n_drives, ceiling, **kw),
                         cycle_bits=cycle_bits(n_drives),
                         background_bits_per_s=background_bits_per_s(
                             n_drives, drive_heartbeat_period_s, master_heartbeat_period_s),
                         bitrate_bps=bitrate_bps)
    if load > ceiling:
        raise BusLoadError(
            f"bus load {load * 100:.1f} % at {rate_hz:g} Hz exceeds the ceiling {ceiling * 100:.0f} % "
            f"(bus.load_ceiling) on {bitrate_bps / 1e6:g} Mbit/s with {n_drives} drives: "
            f"{budget.cycle_bits} bits per cycle (SYNC + {n_drives} RPDO + {n_drives} TPDO, worst-case "
            f"stuffing) + {budget.background_bits_per_s:.0f} bit/s heartbeats; "
            f"maximum {budget.max_rate_hz:.0f} Hz")
    return budget
