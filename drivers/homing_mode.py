"""CiA 402 homing mode of the drives, master side (part of drivers.cia402.Cia402Master, a mixin).

Where a drive offers it (0x6502 bit 5, 0x6098 and 0x607C readable: ``probe_homing`` at
start-up and after a re-commissioning), the master can set the drive's own counter: with the
joint where it is (pinned at home, or balanced by the tension homing), method 37 (else 35,
"the current position is the home position") and home offset 0x607C = -p make the position
actual read p (CiA 402: the zero position is the home position plus the home offset). The
caller gives p per drive (the count its configured zero gives for the known rest length); a
drive without homing mode gets None and keeps the master's own zero.

One run per drive, the drives disabled before and after (``start_drive_homing``); per cycle in
the loop thread (``_homing_mode_step``): SDO (worker) 0x6060 = 6 read back on 0x6061, 0x6098,
0x607C, each read back -> enable (that drive only) -> controlword bit 4 (homing operation start)
-> statusword bit 12 (homing attained) and bit 10 (target reached), or bit 13 (homing error) ->
bit 4 cleared, disable -> SDO 0x6060 = 8 read back on 0x6061, 0x6064 read -> the outcome. A
failure in any step still disables the drive and restores CSP; the outcome names the step.
While a run is active the master holds that drive at its position actual (no setpoint).
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import NamedTuple

from . import power as pw
from .base import DriveError
from .startup import _Abort, _NoAnswer, _Node

__all__ = ["DriveHomingMode", "HomingOutcome", "probe_homing", "HOMING_MODE", "HOMING_METHODS",
           "HOMING_TIMEOUT_S"]

log = logging.getLogger("drivers.cia402")

HOMING_MODE, CSP_MODE = 6, 8
HOMING_METHODS = (37, 35)              # CiA 402-2: homing on the current position (35: the old number)
HOMING_TIMEOUT_S = 5.0                 # from bit 4 to homing attained (no motion with 35/37)
CW_HOMING_START = 0x0010
SW_TARGET_REACHED, SW_ATTAINED, SW_ERROR = 0x0400, 0x1000, 0x2000
SUPPORTS_HOMING = 0x0020               # 0x6502 bit 5


class HomingOutcome(NamedTuple):
    """One drive's run: ok, its position actual after it (counts; None if not read), method, text."""

    ok: bool
    counts: int | None
    method: int | None
    text: str


def probe_homing(sdo) -> tuple[bool, str]:
    """Whether the drive offers CiA 402 homing mode, by SDO (``sdo.upload``): (offered, why)."""
    try:
        modes = int.from_bytes(bytes(sdo.upload(0x6502, 0))[:4], "little")
    except Exception as e:  # canopen's SDO errors, and KeyError for an object the EDS lacks
        return False, f"0x6502 (supported drive modes) not readable ({e})"
    if not modes & SUPPORTS_HOMING:
        return False, f"0x6502 = 0x{modes:08X}: no homing mode (bit 5 clear)"
    for index in (0x6098, 0x607C):
        try:
            sdo.upload(index, 0)
        except Exception as e:
            return False, f"0x6502 says homing mode but 0x{index:04X} is not readable ({e})"
    return True, "CiA 402 homing mode (0x6502 bit 5, 0x6098, 0x607C)"


def _configure(sdo, od, plan, home_offset: int) -> int:
    """Worker: homing mode, a current-position method, the home offset; each read back. The method."""
    n = _Node(sdo, od, plan, None)

    def put(index: int, value: int, check: int | None = None) -> None:
        n.write(index, 0, value)
        got = n.read(check or index, 0)
        if got != value:
            raise _Abort(0, f"0x{check or index:04X} reads {got} after writing {value} to 0x{index:04X}")

    put(0x6060, HOMING_MODE, 0x6061)
    method = None
    for m in HOMING_METHODS:
        try:
            put(0x6098, m)
            method = m
            break
        except _Abort:
            continue
    if method is None:
        raise _Abort(0, f"the drive takes none of the homing methods {list(HOMING_METHODS)} in 0x6098")
    put(0x607C, home_offset)
    return method


def _restore(sdo, od, plan) -> int:
    """Worker: back to CSP (read back on 0x6061); the position actual 0x6064."""
    n = _Node(sdo, od, plan, None)
    n.write(0x6060, 0, CSP_MODE)
    got = n.read(0x6061, 0)
    if got != CSP_MODE:
        raise _Abort(0, f"0x6061 reads {got} after writing CSP ({CSP_MODE}) to 0x6060")
    return n.read(0x6064, 0)


class _Run:
    __slots__ = ("want", "phase", "t0", "tpdo0", "error", "method", "counts", "job")

    def __init__(self, want: int, now_s: float) -> None:
        self.want, self.phase, self.t0, self.tpdo0 = want, "configure", now_s, 0
        self.error: str | None = None
        self.method: int | None = None
        self.counts: int | None = None
        self.job = False


class DriveHomingMode:
    """The CiA 402 homing mode runs of Cia402Master (mixin: uses the master's state)."""

    def _homing_mode_init(self) -> None:
        self._hm: list[_Run | None] = [None] * self._n
        self._hm_cw = [0] * self._n
        self.drive_homing_results: list[HomingOutcome | None] = [None] * self._n

    def drive_homing_offered(self) -> tuple[bool, ...]:
        return tuple(fb.homing_mode for fb in self.feedback)

    @property
    def drive_homing_busy(self) -> bool:
        return any(r is not None for r in self._hm)

    def start_drive_homing(self, position_counts: Sequence[int | None]) -> None:
        """Home drive i with its own homing mode so that its position actual reads
        position_counts[i] where it is now (None: that drive is left alone). The drives must be
        disabled and still; DriveError (nothing started) otherwise."""
        if len(position_counts) != self._n:
            raise DriveError(f"start_drive_homing(): need {self._n} values, got {len(position_counts)}",
                             step="homing")
        why = ("the drives are not started" if not self.started else
               f"the power target is {self._target}, not disabled" if self._target != "disabled" else
               "a drive homing run is active" if self.drive_homing_busy else None)
        for i, p in enumerate(position_counts):
            if why is None and p is not None and not self.feedback[i].homing_mode:
                why = f"{self._who(i)} offers no CiA 402 homing mode"
        if why:
            raise DriveError(f"drive homing refused: {why}", step="homing", code="E_STATE")
        now = self._clock()
        for i, p in enumerate(position_counts):
            self.drive_homing_results[i] = None
            if p is not None:
                self._hm[i] = _Run(int(p), now)
                self._event(now, self._nodes[i].node_id, "drive_homing", f"{self._who(i)}: CiA 402 homing "
                            f"(mode 6, current position) to read {int(p)} counts here")

    def _hm_interrupt(self, target: str) -> None:
        """A power request while runs are active: they end (disabled, CSP restored), failed."""
        now = self._clock()
        for i, run in enumerate(self._hm):
            if run is not None and run.phase in ("configure", "enable", "start"):
                self._hm_fail(now, i, run, f"interrupted: power {target} requested")

    def _hm_fail(self, now_s: float, i: int, run: _Run, text: str) -> None:
        run.error = run.error or text
        self._hm_cw[i] = 0
        run.phase = "stop"
        self._seq[i].request("disabled", now_s)

    def _homing_mode_step(self, now_s: float) -> None:
        """Loop thread, every poll: advance every active run by what its drive reports."""
        for i, run in enumerate(self._hm):
            if run is None or run.job:
                continue
            fb, seq = self.feedback[i], self._seq[i]
            if seq.error and run.phase in ("enable", "stop"):
                self._hm_fail(now_s, i, run, f"power: {seq.error}")
                if run.phase == "stop" and fb.state != pw.OPERATION_ENABLED:
                    run.phase = "restore"
            if run.phase == "configure":
                self._hm_job(i, run, "configure", lambda r=run, i=i: _configure(
                    self._csdo[i], self._ods[i], self._plans[i], -r.want))
            elif run.phase == "enable":
                seq.request("enabled", now_s) if seq.target != "enabled" else None
                if fb.state == pw.OPERATION_ENABLED:
                    self._hm_cw[i] = CW_HOMING_START
                    run.phase, run.t0, run.tpdo0 = "start", now_s, fb.tpdo_count
            elif run.phase == "start":
                sw = fb.statusword or 0
                fresh = fb.tpdo_count >= run.tpdo0 + 2           # a statusword sent after the edge
                if fresh and sw & SW_ERROR:
                    self._hm_fail(now_s, i, run, "the drive reports a homing error (statusword bit 13)")
                elif fresh and sw & (SW_ATTAINED | SW_TARGET_REACHED) == SW_ATTAINED | SW_TARGET_REACHED:
                    self._hm_cw[i] = 0
                    run.phase = "stop"
                    seq.request("disabled", now_s)
                elif now_s - run.t0 > HOMING_TIMEOUT_S:
                    self._hm_fail(now_s, i, run, f"homing not attained within {HOMING_TIMEOUT_S:g} s "
                                                 f"(statusword 0x{sw:04X})")
            elif run.phase == "stop":
                if fb.state == pw.SWITCH_ON_DISABLED:
                    run.phase = "restore"
            elif run.phase == "restore":
                self._hm_job(i, run, "restore", lambda i=i: _restore(self._csdo[i], self._ods[i], self._plans[i]))

    def _hm_job(self, i: int, run: _Run, what: str, fn) -> None:
        def run_it():
            try:
                return "ok", fn()
            except (_Abort, _NoAnswer) as e:
                return "error", f"{what}: {e}"
            except Exception as e:  # noqa: BLE001 - a run must always end (the drive restored)
                return "error", f"{what}: {e!r}"

        def done(now_s: float, res) -> None:
            run.job = False
            kind, value = res
            if what == "configure":
                if kind == "ok" and run.error is None:
                    run.method, run.phase = value, "enable"
                else:                                   # failed, or interrupted meanwhile
                    run.error = run.error or value
                    run.phase = "stop"
                    self._seq[i].request("disabled", now_s)
                return
            if kind == "ok":
                run.counts = value
            else:
                run.error = run.error or value
            self._hm_done(now_s, i, run)

        run.job = True
        self._submit(i, f"homing mode {what}", run_it, done)

    def _hm_done(self, now_s: float, i: int, run: _Run) -> None:
        self._hm[i] = None
        node = self._nodes[i].node_id
        if run.error is None and run.counts is not None and abs(run.counts - run.want) > 1:
            run.error = (f"position actual reads {run.counts} after homing with 0x607C = {-run.want}, expected "
                         f"{run.want} (CiA 402: zero = home + home offset): does this drive take the offset "
                         f"the other way?")
        ok = run.error is None
        text = (f"{self._who(i)}: CiA 402 homing (method {run.method}) done, position actual {run.counts}"
                if ok else f"{self._who(i)}: CiA 402 homing failed: {run.error}")
        self.drive_homing_results[i] = HomingOutcome(ok, run.counts, run.method, text)
        self._event(now_s, node, "drive_homing", text, logging.INFO if ok else logging.ERROR)
