"""Exit codes of cdpsd and cdpsctl: the one table for the daemon, the offline and the online
commands."""

EXIT_OK = 0            # success
EXIT_FAILED = 1        # refused or failed: the message names the limit or the cause
EXIT_USAGE = 2         # bad input or configuration: the message names the option and the allowed values
EXIT_NOT_RUNNING = 3   # cdpsctl: the daemon is not running (the message says how to start it)

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_NOT_RUNNING"]
