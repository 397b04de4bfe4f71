"""SDO jobs of the CiA 402 master in cyclic operation (part of drivers.cia402.Cia402Master, a
mixin): one job at a time per node, run in a worker thread on a drivers.cyclic_sdo.CyclicSdo
client and carried by the loop thread's ``poll``; the result is applied in the loop thread.

- **re-commissioning**: a drive that sends a boot-up frame while the master is cyclic lost every
  written object (PDO configuration, heartbeats, mode, limits, the integrator's writes) and maybe
  its zero. The same plan as at start-up (drivers.startup, read before write, read back) runs
  again on that node, then its identity (0x1018), its consumer heartbeat last, then NMT start.
  The drive comes back in Switch on disabled: it is powered again only by the operator (a
  reset, then the usual power requests); it is not homed (the controller's business), and its
  0x607D is the start-up one (from the configured zero) until it is.
- **limits from the homed zero**: after homing (``set_zero_lengths``) the software position limits
  0x607D are recomputed from the rest-length range with the new zero, written and read back.
"""
from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Sequence

from . import pdo
from .cyclic_sdo import CyclicSdo, SdoJob
from .homing_mode import probe_homing
from .identity import read_identity
from .pdo import sdo_tx_cob_id
from .pdo_layout import drive_limits
from .startup import Ensure, _Abort, _ensure, _NoAnswer, _Node, commission, hold_consumer

__all__ = ["MasterJobs", "ensure_objects", "LIMIT_LABELS"]

log = logging.getLogger("drivers.cia402")

LIMIT_LABELS = ("software position limit min (counts)", "software position limit max (counts)")


def ensure_objects(sdo, od, plan, ensures: Sequence[Ensure]) -> tuple[tuple, tuple, tuple]:
    """Hold each object (read before write, read back; drivers.startup's rule), in order:
    (written, kept, problems)."""
    n = _Node(sdo, od, plan, None)
    try:
        for en in ensures:
            _ensure(n, en)
    except _NoAnswer as exc:
        n.problem(f"no SDO answer ({exc})")
    except _Abort as a:
        n.problem(f"SDO abort {a}")
    return tuple(n.written), tuple(n.kept), tuple(n.problems + n.notes)


class MasterJobs:
    """The cyclic SDO jobs of Cia402Master (mixin: uses the master's state)."""

    def _jobs_init(self) -> None:
        self._csdo = tuple(CyclicSdo(d.node_id, self._bus.send, self._settings.sdo_timeout_s) for d in self._nodes)
        self._sdo_of = {sdo_tx_cob_id(d.node_id): i for i, d in enumerate(self._nodes)}
        self._ods: list = [None] * self._n          # the nodes' object dictionaries (start-up)
        self._job: list[SdoJob | None] = [None] * self._n
        self._job_done: list[Callable | None] = [None] * self._n
        self._job_queue: list[deque] = [deque() for _ in range(self._n)]
        self._rest_ranges_m: tuple | None = None
        self._max_tension_n: float | None = None
        self.recommissions = [0] * self._n          # drives re-commissioned after a boot-up

    @property
    def jobs_busy(self) -> bool:
        """Whether an SDO job is running or queued on any node."""
        return any(j is not None for j in self._job) or any(self._job_queue)

    def _submit(self, i: int, name: str, fn: Callable[[], object], done: Callable[[float, object], None]) -> None:
        self._job_queue[i].append((name, fn, done))

    def _jobs_poll(self, now_s: float) -> None:
        """Loop thread, every poll: carry the SDO requests, apply finished jobs, start queued ones."""
        for i in range(self._n):
            job = self._job[i]
            if job is not None:
                if not job.done:
                    self._csdo[i].pump(now_s)
                    continue
                done, self._job[i], self._job_done[i] = self._job_done[i], None, None
                if job.error is not None:
                    self._event(now_s, self._nodes[i].node_id, "sdo_job",
                                f"{self._who(i)}: {job.name} failed: {job.error}", logging.ERROR)
                else:
                    done(now_s, job.result)
            if self._job_queue[i]:
                name, fn, done = self._job_queue[i].popleft()
                self._job[i], self._job_done[i] = SdoJob(f"{name} node {self._nodes[i].node_id}", fn), done
                self._csdo[i].pump(now_s)

    def _sdo_answer(self, i: int, data) -> None:
        if not self._csdo[i].on_response(bytes(data)):
            self.frames_ignored += 1           # not ours (another master's, or a stale answer)

    # ------------------------------------------------------------------ re-commissioning
    def _booted(self, now_s: float, i: int) -> None:
        """A boot-up frame in cyclic operation: re-commission node i (queued behind a running job)."""
        od = self._ods[i]
        if od is None:
            return                                 # started without commissioning (tests, benchmarks)
        run = self._hm[i]
        if run is not None:                        # a homing mode run on it ends (disabled, CSP), failed
            self._hm_fail(now_s, i, run, "the drive rebooted during its CiA 402 homing")
        sdo, plan = self._csdo[i], self._plans[i]

        def run():
            r = commission(sdo, od, plan, None)
            problems = r.problems or hold_consumer(sdo, od, plan, None)
            return r, problems, read_identity(sdo), probe_homing(sdo)[0]

        self._event(now_s, self._nodes[i].node_id, "recommission",
                    f"{self._who(i)}: re-commissioning after its boot-up (the same plan as at start-up)",
                    logging.WARNING)
        self._submit(i, "re-commissioning", run, lambda t, res: self._recommissioned(t, i, *res))

    def _recommissioned(self, now_s: float, i: int, r, problems, identity, homing_mode: bool) -> None:
        node = self._nodes[i].node_id
        for note in r.notes:
            self._event(now_s, node, "info", note, logging.WARNING)
        if problems:
            self._event(now_s, node, "recommission", f"{self._who(i)}: re-commissioning failed (left "
                        f"pre-operational): " + "; ".join(problems), logging.ERROR)
            return
        self._apply_layout(i, r)
        old, self.feedback[i].identity = self.feedback[i].identity, identity
        self.feedback[i].homing_mode = homing_mode
        self._force_heartbeat(now_s)               # arms its consumer heartbeat at once
        self._nmt(pdo.NMT_START, node)
        self.recommissions[i] += 1
        swapped = "" if old is None or tuple(old) == tuple(identity) else (
            f"; ANOTHER DRIVE: identity {identity.text()} (was {old.text()})")
        self._event(now_s, node, "recommission", f"{self._who(i)}: re-commissioned ({len(r.written)} "
                    f"written, {len(r.kept)} already held), NMT start{swapped}; powered again only "
                    f"after a reset; homing required")
        # 0x607D as at start-up (the configured zero): its counter restarted, so the zero the master
        # held for it is as unknown as the configured one, until it is homed again
        held = {en.sub: en.value for en in self._plans[i].ensures if en.index == 0x607D}
        self._limits_counts[i] = (held[1], held[2]) if len(held) == 2 else None

    # ------------------------------------------------------------------ limits
    def _rewrite_limits(self, now_s: float, i: int) -> None:
        """0x607D of node i from the rest-length range and the master's zero of that drive."""
        if self._rest_ranges_m is None or self._ods[i] is None:
            return
        try:
            (lo, hi), _ = drive_limits(self._scales[i], self._rest_ranges_m[i], self._max_tension_n)
        except ValueError as e:
            self.feedback[i].drive_limits = False
            self._event(now_s, self._nodes[i].node_id, "drive_limits",
                        f"{self._who(i)}: 0x607D not re-written: {e}", logging.ERROR)
            return
        old = self._limits_counts[i]
        self._limits_counts[i] = (lo, hi)
        en = [Ensure(0x607D, 1, lo, LIMIT_LABELS[0], required=False),
              Ensure(0x607D, 2, hi, LIMIT_LABELS[1], required=False)]
        if old is not None and lo > old[1]:
            en.reverse()                           # the new window above the old: max first (min <= max)
        sdo, od, plan = self._csdo[i], self._ods[i], self._plans[i]
        self._submit(i, "drive limits", lambda: ensure_objects(sdo, od, plan, en),
                     lambda t, res: self._limits_written(t, i, (lo, hi), *res))

    def _limits_written(self, now_s: float, i: int, limits, written, kept, problems) -> None:
        fb = self.feedback[i]
        fb.drive_limits = not problems and len(written) + len(kept) == 2
        if problems:
            self._event(now_s, fb.node_id, "drive_limits", f"{self._who(i)}: software position limits "
                        f"0x607D not held: " + "; ".join(problems), logging.ERROR)
            return
        self._event(now_s, fb.node_id, "drive_limits", f"{self._who(i)}: software position limits 0x607D "
                    f"{limits[0]}..{limits[1]} counts from the zero now held ({len(written)} written, "
                    f"{len(kept)} already held, read back)")
