"""``cdpsd --check-config [FILE]``: validate a configuration and print it resolved.

Prints every value of the validated Config in display units (mm, deg, N, ms, Hz, ...), the
derived values (spring free length, home cable lengths, cycle period, the bus budget of
drivers.busload) and the resolved paths; exits 0. A refused file prints the loader's error
(naming the key and the allowed range) and exits 2. No bus, drive or socket is touched.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, TextIO

from controller.config import Config, ConfigError, load_config_from

__all__ = ["check_config", "describe", "EXIT_OK", "EXIT_BAD"]

EXIT_OK, EXIT_BAD = 0, 2

# SI name suffix -> (display unit, factor from SI)
_DISPLAY = (("_n_per_m", "N/mm", 1e-3), ("_m_s2", "m/s^2", 1.0), ("_rad", "deg", 180.0 / math.pi),
            ("_m", "mm", 1e3), ("_nm", "N*m", 1.0), ("_n", "N", 1.0), ("_kg", "kg", 1.0),
            ("_s", "ms", 1e3), ("_hz", "Hz", 1.0), ("_bps", "Mbit/s", 1e-6), ("_bytes", "MB", 1e-6))


def _fmt(name: str, v: Any) -> str:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return str(v)
    for suffix, unit, f in _DISPLAY:
        if name.endswith(suffix):
            if isinstance(v, (tuple, list)):
                return "[" + ", ".join(f"{x * f:.6g}" for x in v) + f"] {unit}"
            return f"{v * f:.6g} {unit}"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _lines(obj: Any, prefix: str) -> list[str]:
    out: list[str] = []
    for f in dataclasses.fields(obj):
        if f.name in ("extra", "source", "origin"):
            continue
        v = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            out += _lines(v, key + ".")
        elif isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
            for i, item in enumerate(v):
                out += _lines(item, f"{key}[{i}].")
        else:
            out.append(f"{key} = {_fmt(f.name, v)}")
    return out


def describe(cfg: Config) -> tuple[list[str], str | None]:
    """(text lines of the resolved configuration, error of the bus budget or None)."""
    from drivers.busload import BusLoadError, check_cycle_rate
    lines = [f"configuration: {cfg.source} ({cfg.origin or 'given'})", ""]
    lines += _lines(cfg, "")
    lines += ["", "derived:"]
    j = cfg.joint
    lines.append(f"  spring free length l0 = {j.free_length_m * 1e3:.6g} mm"
                 f" ({'solved from the home pretension' if j.free_length_solved else 'given'})")
    try:
        from controller.model import statics
        lines.append("  home cable lengths = " + ", ".join(f"{x * 1e3:.6g}" for x in statics.home_lengths(j)) + " mm")
    except (ImportError, AttributeError):  # the model's API moved: the rest still holds
        pass
    lines.append(f"  cycle period = {1e3 / cfg.control.rate_hz:.6g} ms")
    err = None
    d = cfg.drives
    try:
        b = check_cycle_rate(cfg.control.rate_hz, cfg.bus.bitrate_bps, len(d.nodes), cfg.bus.load_ceiling,
                             drive_heartbeat_period_s=d.drive_heartbeat_period_s,
                             master_heartbeat_period_s=d.master_heartbeat_period_s)
        lines.append(f"  bus budget: load {b.load * 100:.1f} % of {b.bitrate_bps / 1e6:g} Mbit/s at "
                     f"{b.rate_hz:g} Hz (ceiling {b.ceiling * 100:.0f} %, maximum rate {b.max_rate_hz:.0f} Hz; "
                     f"{b.cycle_bits} bits per cycle + {b.background_bits_per_s:.0f} bit/s heartbeats)")
    except BusLoadError as e:
        err = f"control.rate: {e}"
    return lines, err


def check_config(path: str | None, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    """Validate and print; the exit code (0 valid, 2 refused)."""
    try:
        cfg = load_config_from(path)
    except ConfigError as e:
        err.write(f"cdpsd --check-config: error: {e}\n")
        return EXIT_BAD
    lines, problem = describe(cfg)
    out.write("\n".join(lines) + "\n")
    if problem:
        err.write(f"cdpsd --check-config: error: {problem}\n")
        return EXIT_BAD
    out.write("configuration valid\n")
    return EXIT_OK
