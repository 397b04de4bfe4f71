"""The loop thread's shell: real-time settings, warm-up, connecting the drives, the
fixed-rate deadline loop and the orderly end (part of runtime.loop.Controller).

Timing: absolute deadlines on the monotonic clock (next += period), sleep until
control.busy_wait before the deadline, then spin; an overrun skips to the next future
deadline. gc is frozen inside the loop.
"""

from __future__ import annotations

import logging
import time

from controller.control import commands as C
from controller.control.states import State
from controller.control.trajectory import MotionState
from controller.control.validation import drain
from controller.model.statics import stability
from controller.runtime.rt import apply_realtime, gc_frozen, set_switch_interval
from controller.runtime.validator import MoveJob
from drivers.base import DriveError

__all__ = ["LoopShell", "SHUTDOWN_CYCLES"]

log = logging.getLogger("controller.runtime.loop")

SHUTDOWN_CYCLES = 3          # cycles sent at shutdown so that the disable controlword arrives
UNCONNECTED_POLL_S = 0.05    # command polling while the drives are not connected (start-up fault)
STOP_GRACE_S = 2.0           # a stop at shutdown may take this long before the loop ends anyway


class LoopShell:
    """The thread side of the Controller (mixin: uses the Controller's state)."""

    # ================================================================== thread
    def wait_state(self, states: set, timeout_s: float) -> str:
        """Block (not the loop) until the state is one of ``states`` or the timeout; returns it."""
        end = time.monotonic() + timeout_s
        with self._state_cv:
            while self.state.value not in states:
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._state_cv.wait(left)
            return self.state.value

    def _thread_main(self) -> None:
        ok = False
        rt_settings = None
        try:
            # RT settings BEFORE the drives start: mlockall can take seconds on a slow host, and
            # once drives.start() returns their consumer heartbeat runs; a gap longer than
            # drive_consumer_timeout quick-stops them (EMCY 0x8130).
            if self._realtime:
                rt_settings = apply_realtime(self.cfg.control.realtime)
                self.realtime_text = rt_settings.text
            else:
                self.realtime_text = "real-time settings off (tool/test)"
            self._warm_up()
            ok = self._connect()
            while not ok:                     # a start-up fault: keep serving; reset retries
                retry = self._serve_unconnected()
                if retry is None:
                    break
                ok = self._retry_connect(retry)
            if ok:
                self._run_realtime()
        except Exception as e:  # pragma: no cover - last resort: never die silently
            log.exception("control loop crashed")
            self._fault_now("internal", f"control loop crashed: {e!r}")
        finally:
            # a failed start-up stays visible as FAULT (with its cause); else OFF
            self._finish(keep_fault=not ok)
            if rt_settings is not None:
                rt_settings.close()           # drop the CPU wake-up latency request

    def _warm_up(self) -> None:
        """Make the expensive first calls before the first cycle instead of inside one (numpy's
        LAPACK set-up in the stability check, ruckig's first offline plan): a whole validation
        of a small move. Never raises."""
        t0 = time.perf_counter()
        try:
            home = self.model.home
            stability(self.model, home)
            job = MoveJob(0, MotionState(home, (0.0,) * 4, (0.0,) * 4),
                          (home[0] + 0.01, home[1], home[2], None), 0.5, None, None, purpose="warm-up")
            res = drain(self.validator.generator(job))
            if res.violation is not None:
                log.warning("warm-up validation of a 0.57 deg roll: %s", res.violation.message)
        except Exception as e:  # pragma: no cover - the warm-up only saves time
            log.warning("warm-up failed (first move validation will be slower): %r", e)
        log.info("warm-up %.1f ms", (time.perf_counter() - t0) * 1e3)

    def _finish(self, keep_fault: bool = False) -> None:
        if self._shutdown_done.is_set():
            return
        self._shutdown_done.set()
        try:
            self.drives.request_power("disabled")
            if self.state is not State.OFF and self.cycle_count:
                for k in range(SHUTDOWN_CYCLES):
                    if k:
                        self._sleep(self.period_s)
                    now = self.clock()
                    self.drives.poll(now)
                    self.drives.send(now, self._hold_or_measured(), (0.0,) * 4)
        except Exception as e:
            log.warning("disabling the drives at shutdown: %s", e)
        self._homing_stopped()
        try:
            self.drives.close()
        except Exception as e:
            log.warning("closing the drives: %s", e)
        self.recorder.stop()
        if not (keep_fault and self.state is State.FAULT):
            self._set_state(State.OFF, "shutdown")
        self._publish()

    def _connect(self) -> bool:
        self._set_state(State.CONNECTING, "connecting the drives")
        try:
            self.drives.start()
        except DriveError as e:
            if e.step == "bus load":
                self._fault_now("rate_refused", f"control.rate {self.cfg.control.rate_hz:g} Hz refused: {e}")
            else:
                self._fault_now("connect_failed", f"drive start-up failed: {e}", drive=e.node_id)
            return False
        except Exception as e:
            self._fault_now("connect_failed", f"drive start-up failed: {e}", drive=getattr(e, "node_id", None))
            return False
        self._heartbeat_grace_until = self.clock() + self.cfg.drives.drive_heartbeat_timeout_s
        self._homing_connected()
        self.plaus.reset()
        self._set_state(State.DISABLED, "drives connected")
        self._publish()
        return True

    def _serve_unconnected(self):
        """After a failed start-up (state FAULT with its cause): answer commands until a reset
        (returned: its reply, to answer after the retry) or the stop (None). Status and faults
        are read from the published status; every other command is refused naming the cause."""
        self._publish()
        while not self._stop_evt.wait(UNCONNECTED_POLL_S):
            with self._cmd_lock:
                item = self._cmds.popleft() if self._cmds else None
            while item is not None:
                cmd, reply = item
                if isinstance(cmd, C.Reset):
                    return reply
                af = self.history.active
                cause = af.cause if af is not None else self.state_reason
                if isinstance(cmd, (C.Stop, C.Disable)):
                    reply.resolve(C.Result(True, "", {"state": self.state.value, "note": "drives not connected"}))
                else:
                    reply.resolve(C.refused(f"refused: the drives are not connected (start-up fault: {cause}); "
                                            f"`cdpsctl reset` retries the start-up"))
                with self._cmd_lock:
                    item = self._cmds.popleft() if self._cmds else None
        return None

    def _retry_connect(self, reply) -> bool:
        """A reset after a failed start-up: the drives' start-up again; the reply says how it went."""
        log.info("reset: retrying the drives' start-up")
        self.history.reset()                  # the episode ends; a new failure is a new fault
        ok = self._connect()
        if ok:
            reply.resolve(C.Result(True, "", {"state": self.state.value}))
        else:
            af = self.history.active
            reply.resolve(C.refused(f"reset: the start-up failed again: {af.cause if af is not None else '?'}"))
        return ok

    def _run_realtime(self) -> None:
        set_switch_interval(1e-4)
        self._rt_mode = True
        period = self.period_s
        spin = self.cfg.control.busy_wait_s
        clock, sleep, perf = self.clock, self._sleep, time.perf_counter
        nxt = clock() + period
        self._heartbeat_grace_until = nxt + self.cfg.drives.drive_heartbeat_timeout_s
        stopping_since = None
        with gc_frozen():
            while True:
                # sleep to just before the deadline, then spin
                t = clock()
                if nxt - t > spin:
                    sleep(nxt - t - spin)
                while clock() < nxt:
                    pass
                wake = clock()
                late = wake - nxt
                t0 = perf()
                self._cycle(wake, late)
                comp = perf() - t0
                skipped = 0
                nxt += period
                after = clock()
                if after > nxt:                       # overran: skip to the next future deadline
                    skipped = int((after - nxt) / period) + 1
                    nxt += skipped * period
                self._account(late, comp, skipped)
                if self._stop_evt.is_set():
                    if stopping_since is None:
                        stopping_since = wake
                        self._begin_shutdown()
                    if self.planner.mode == "idle" or wake - stopping_since > STOP_GRACE_S:
                        break

    def _begin_shutdown(self) -> None:
        self._pending = None
        if self._pt is not None:
            self._pretension_fail("shutdown requested")
        if self.planner.mode != "idle":
            self.planner.stop()
            if self._move["active"] and self._move["result"] is None:
                self._move["result"] = "stopped"   # by the shutdown: braked, not arrived
        self._disable_after_stop = True

