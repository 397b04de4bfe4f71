"""cdpsctl's help texts that depend on the configuration or on other modules' tables: the
epilog (exit codes, socket resolution) and the workspace ranges of the loaded configuration."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from controller.service.codes import EXIT_FAILED, EXIT_NOT_RUNNING, EXIT_OK, EXIT_USAGE

__all__ = ["EXIT_TEXT", "SOCKET_TEXT", "epilog", "ranges_text", "config_for_help"]

EXIT_TEXT = (f"exit codes: {EXIT_OK} success; {EXIT_FAILED} refused or failed (the message names the limit "
             f"or the cause); {EXIT_USAGE} bad input (it names the option and the allowed values); "
             f"{EXIT_NOT_RUNNING} the daemon is not running. With --json every outcome is one JSON object on "
             f"stdout; an error is {{\"ok\": false, \"error\": {{\"code\", \"message\", ...}}}}.")

SOCKET_TEXT = ("socket: --socket, else $CDPS_SOCKET, else daemon.socket of --config, else the user's "
               "daemon ($XDG_RUNTIME_DIR/cdps/cdpsd.sock, /tmp/cdps-<uid>/cdpsd.sock without "
               "XDG_RUNTIME_DIR; /run/cdps/cdpsd.sock for root) if its socket exists, else the system "
               "service's /run/cdps/cdpsd.sock.")

UNITS_TEXT = ("units: angles 5deg, 0.1rad; lengths 52mm, 0.052m; masses 0.5kg; durations 5s, 500ms "
              "(--seconds/--timeout: a bare number is seconds); --speed 0.5 or 50%.")


def ranges_text(cfg: Any) -> str:
    """The move workspace of a configuration, in deg and mm, naming its keys."""
    if cfg is None:
        return "ranges: the configuration could not be loaded (run `cdpsd --check-config`)"
    lim = cfg.limits
    d = math.degrees
    return (f"ranges (configuration: {cfg.origin or 'the default'}): "
            f"tilt hypot(roll, pitch) <= {d(lim.max_tilt_rad):g} deg "
            f"(limits.max_tilt), yaw {d(lim.yaw_min_rad):g}..{d(lim.yaw_max_rad):g} deg (limits.yaw), "
            f"lift {lim.lift_min_m * 1e3:g}..{lim.lift_max_m * 1e3:g} mm (limits.lift), "
            f"tension {lim.tension_floor_n:g}..{lim.tension_ceiling_n:g} N.")


def epilog(*parts: str, online: bool = False) -> str:
    body = list(parts) + [EXIT_TEXT] + ([SOCKET_TEXT] if online else [])
    return "\n\n".join(p for p in body if p)


def config_for_help(argv: Sequence[str]) -> Any:
    """The configuration the command line names (``--config FILE``) or the default lookup, for
    the ranges in --help; None when it does not load (the command itself reports why)."""
    from controller.config import ConfigError, load_config_from

    path = None
    for i, a in enumerate(argv):
        if a == "--config" and i + 1 < len(argv):
            path = argv[i + 1]
        elif a.startswith("--config="):
            path = a.split("=", 1)[1]
    try:
        return load_config_from(path)
    except (ConfigError, OSError, ValueError):
        return None
