"""cdpsctl's exit codes, one copy for the offline and the online commands."""

EXIT_OK = 0            # done
EXIT_REFUSED = 1       # computed but refused / infeasible, or the daemon refused or failed
EXIT_FAILED = EXIT_REFUSED
EXIT_USAGE = 2         # bad input: option, unit, configuration, file
EXIT_NOT_RUNNING = 3   # cdpsd is not running (the message says how to start it)
