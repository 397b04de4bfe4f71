"""Real-time settings of the loop thread, each applied only when the OS permits it.

``apply_realtime`` tries SCHED_FIFO at the configured priority, mlockall and CPU affinity for
the calling thread and returns a one-line description of what was applied and what was not
(never raises). ``gc_frozen`` freezes and disables the garbage collector for the loop.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import sys
from contextlib import contextmanager

from .config import RealtimeConfig

__all__ = ["apply_realtime", "gc_frozen", "set_switch_interval"]

log = logging.getLogger(__name__)

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _mlockall() -> str | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            return os.strerror(ctypes.get_errno())
        return None
    except (OSError, AttributeError) as e:
        return str(e)


def apply_realtime(rt: RealtimeConfig) -> str:
    """Apply what is permitted to the calling thread; returns e.g. 'SCHED_FIFO 80, mlockall,
    cpus [1]; not permitted: ...'."""
    done, refused = [], []
    if rt.sched_fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt.sched_fifo_priority))
            done.append(f"SCHED_FIFO {rt.sched_fifo_priority}")
        except (OSError, AttributeError) as e:
            refused.append(f"SCHED_FIFO {rt.sched_fifo_priority} ({getattr(e, 'strerror', None) or e}; "
                           "needs CAP_SYS_NICE or an rtprio limit)")
    if rt.lock_memory:
        err = _mlockall()
        if err is None:
            done.append("mlockall")
        else:
            refused.append(f"mlockall ({err}; needs CAP_IPC_LOCK or a memlock limit)")
    if rt.cpus:
        try:
            avail = os.sched_getaffinity(0)
            want = set(rt.cpus) & avail
            if not want:
                refused.append(f"cpus {list(rt.cpus)} (none of them available: {sorted(avail)})")
            else:
                os.sched_setaffinity(0, want)
                done.append(f"cpus {sorted(want)}")
        except (OSError, AttributeError) as e:
            refused.append(f"cpus {list(rt.cpus)} ({e})")
    text = ", ".join(done) if done else "no real-time settings"
    if refused:
        text += "; not permitted: " + "; ".join(refused)
        log.warning("control loop real-time settings: %s", text)
    else:
        log.info("control loop real-time settings: %s", text)
    return text


def set_switch_interval(seconds: float = 2e-4) -> float:
    """Shorten the GIL switch interval so that another thread cannot hold the loop off for
    the default 5 ms; returns the previous value."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    return old


@contextmanager
def gc_frozen():
    """Collect once, freeze everything alive (it is never scanned again) and disable the
    collector for the duration; restored on exit."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()
