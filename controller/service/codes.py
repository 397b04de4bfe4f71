"""Exit codes of cdpsd and cdpsctl: the one table for the daemon, the offline and the online
commands, and the map from an error's machine code (the socket API's ``error.code``, or
cdpsctl's own for what never reached a daemon) to the exit code."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

EXIT_OK = 0            # success
EXIT_FAILED = 1        # refused or failed: the message names the limit or the cause
EXIT_USAGE = 2         # bad input or configuration: the message names the option and the allowed values
EXIT_NOT_RUNNING = 3   # cdpsctl: the daemon is not running (the message says how to start it)
EXIT_BUSY = 4          # cdpsctl: the daemon refused the connection (too_many_clients): retry later

# error.code -> exit code. API codes (controller.service.api.ERROR_CODES) plus cdpsctl's own:
# "failed" (a client-side failure: lost connection, no answer, a file not written) and
# "not_running" (nothing listens on the socket).
EXIT_FOR_CODE: Mapping[str, int] = {
    "bad_json": EXIT_USAGE, "too_large": EXIT_USAGE, "bad_version": EXIT_USAGE, "invalid": EXIT_USAGE,
    "bad_request": EXIT_USAGE,
    "refused": EXIT_FAILED, "not_homed": EXIT_FAILED,
    "busy": EXIT_FAILED, "timeout": EXIT_FAILED, "unavailable": EXIT_FAILED,
    "too_many_clients": EXIT_BUSY, "shutting_down": EXIT_FAILED, "internal": EXIT_FAILED,
    "failed": EXIT_FAILED,
    "not_running": EXIT_NOT_RUNNING,
}


def exit_code_for(error: Mapping[str, Any]) -> int:
    """The exit code of an error object ``{"code", "message", ...}``. A value outside a
    configured limit (``error.limit`` names it, e.g. ``limits.max_tilt``) is a refusal (1)
    even where the schema caught it (code ``invalid``): the same limit gives the same code
    whether the schema or the loop found it. Unknown codes are failures (1)."""
    code = str(error.get("code", ""))
    if code == "invalid" and error.get("limit"):
        return EXIT_FAILED
    return EXIT_FOR_CODE.get(code, EXIT_FAILED)


__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_NOT_RUNNING", "EXIT_BUSY", "EXIT_FOR_CODE", "exit_code_for"]
