"""Real-time settings of the loop thread, each applied only when the OS permits it.

``apply_realtime`` tries SCHED_FIFO at the configured priority, mlockall, CPU affinity for
the calling thread and a CPU wake-up latency request (PM QoS, /dev/cpu_dma_latency), and returns
a ``RealtimeSettings``: a one-line description of what was applied and what was not (it never
raises) and ``close()``, which drops the latency request. ``gc_frozen`` freezes and disables the
garbage collector for the loop.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import struct
import sys
from contextlib import contextmanager
from dataclasses import dataclass

from controller.config import RealtimeConfig

__all__ = ["RealtimeSettings", "apply_realtime", "gc_frozen", "request_cpu_latency", "set_switch_interval"]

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


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


def request_cpu_latency(latency_s: float, path: str = CPU_DMA_LATENCY) -> tuple[int | None, str | None]:
    """Open the PM QoS device and request a CPU wake-up latency of ``latency_s`` (s, written
    as a 32-bit count of us). The request lasts while the returned descriptor stays open.
    Returns (fd, None) or (None, why not)."""
    us = int(round(latency_s * 1e6))
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as e:
        return None, f"{e.strerror or e} ({path}; needs root or write access to it)"
    try:
        os.write(fd, struct.pack("=i", us))
    except OSError as e:
        os.close(fd)
        return None, f"{e.strerror or e} ({path})"
    return fd, None


@dataclass
class RealtimeSettings:
    """What apply_realtime did: ``text`` for logs and status; ``close()`` releases the CPU
    latency request (idempotent)."""

    text: str
    latency_fd: int | None = None

    def close(self) -> None:
        fd, self.latency_fd = self.latency_fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass


def apply_realtime(rt: RealtimeConfig) -> RealtimeSettings:
    """Apply what is permitted to the calling thread (and the process's CPU latency request);
    the text reads e.g. 'SCHED_FIFO 80, mlockall, cpus [1], cpu wake-up latency 0 us; not
    permitted: ...'."""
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
    fd = None
    if rt.cpu_wakeup_latency_s is not None:
        fd, err = request_cpu_latency(rt.cpu_wakeup_latency_s)
        what = f"cpu wake-up latency {rt.cpu_wakeup_latency_s * 1e6:.0f} us"
        (done if err is None else refused).append(what if err is None else f"{what} ({err})")
    text = ", ".join(done) if done else "no real-time settings"
    if refused:
        text += "; not permitted: " + "; ".join(refused)
        log.warning("control loop real-time settings: %s", text)
    else:
        log.info("control loop real-time settings: %s", text)
    return RealtimeSettings(text, fd)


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
