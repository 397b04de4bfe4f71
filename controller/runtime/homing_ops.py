"""Homing in the loop (part of runtime.loop.Controller, a mixin like runtime.operations): the
``home`` command, the tension-homing procedure's intents (control.homing), the homed state and
its file (controller.homing_file).

Where drives offer CiA 402 homing mode (drivers.homing_mode), the zero found (fixture or tension)
is then moved into those drives' own counters (method 37/35 and home offset 0x607C, from DISABLED,
the joint where it is): afterwards their configured zero (drives.units.zero_length) is right, and
the master's zero is taken from the counts they then read; the other drives keep the master's own.

Homed means: the zero of every drive is known for the drives connected now. It is lost when a
drive sends a boot-up frame while the daemon runs (it may have lost its counter) and is not
taken from the file for a drive with another identity (0x1018). Motion and pretension are
refused until homed (code ``not_homed``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from controller.control import commands as C
from controller.control.homing import HomingDone, HomingFailed, HomingParams, TensionHoming, fixture_zero
from controller.control.interlocks import rest_length_compliance
from controller.control.states import State
from controller.homing_file import (
    check_stored,
    homing_document,
    invalidate,
    read_homing,
    update_last_counts,
    write_homing,
)
from controller.model.joint import rest_length_m
from controller.model.kinematics import cable_vectors
from controller.model.statics import solve_statics
from drivers.base import DriveError

__all__ = ["HomingSetup", "HomingOps", "NOT_HOMED_HINT"]

log = logging.getLogger("controller.runtime.loop")

NOT_HOMED_HINT = ("run `cdpsctl home --fixture` with the joint pinned at home, or `cdpsctl home` "
                  "(tension homing)")


@dataclass(frozen=True, slots=True)
class HomingSetup:
    """Where the homing result is kept (None: not kept) and, when the configured zero
    (drives.units.zero_length) is known to be right without homing, why (e.g. the simulated
    drives' absolute encoders); None: homing required."""

    path: Path | None = None
    trusted: str | None = None


class HomingOps:
    """The homing side of the Controller (mixin: uses the Controller's state)."""

    def _homing_init(self, setup: HomingSetup | None) -> None:
        setup = setup or HomingSetup(trusted="drives.units.zero_length as configured (no homing store given)")
        self._homing_setup = setup
        self._homing: TensionHoming | None = None
        self._to_drives: tuple | None = None      # (method, rest lengths, reply, data): CiA 402 homing running
        self._to_drives_after_disable: tuple | None = None   # (method, reply, data): tension homing done
        self._stored: dict | None = None          # the homing file's content, until checked
        self.homed = False
        self.homed_how = "not homed: the drives are not connected"
        self._boots_at_home: tuple = ()
        m, home = self.model, self.model.home
        res = solve_statics(m, home)
        self._home_unloaded = tuple(cable_vectors(m.geo, home).lengths)
        self._home_loaded = tuple(rest_length_m(res.lengths_m[i], res.tensions_n[i], self.ea[i]) for i in range(4))
        self._counts_per_m = tuple(s.counts_per_m for s in self.scales)
        h = self.cfg.homing
        self._homing_params = HomingParams(
            self._home_unloaded, self._home_loaded, self._counts_per_m, self.cfg.joint.pretension_n,
            rest_length_compliance(m, home), self.names, self.cfg.limits.tension_ceiling_n,
            tolerance_n=h.tolerance_n, contact_n=h.contact_tension_n, sweep_n=h.sweep_tension_n,
            sweep_speed_m_s=h.sweep_speed_m_s, speed_m_s=h.speed_m_s, max_travel_m=h.max_travel_m,
            settle_s=h.settle_s, timeout_s=h.timeout_s)

    # ------------------------------------------------------------------ state
    def _feedback(self):
        return getattr(self.drives, "feedback", ())

    def _homing_connected(self) -> None:
        """After start-up: the configured zero if trusted, else the stored one if it fits the drives."""
        fb = self._feedback()
        self._boots_at_home = tuple(f.boots for f in fb)
        st = self._homing_setup
        if st.trusted is not None:
            self.homed, self.homed_how = True, f"zero trusted: {st.trusted}"
            return
        if st.path is None:
            self.homed, self.homed_how = False, "not homed (no homing file)"
            return
        doc, why = read_homing(st.path)
        self._stored = doc
        self.homed, self.homed_how = False, "not homed: checking the homing file against the drives' positions"
        if doc is None:
            self._stored_checked([why])

    def _stored_checked(self, problems) -> None:
        """The stored homing checked against the drives (identities, positions): applied or not."""
        doc, self._stored = self._stored, None
        st = self._homing_setup
        if problems:
            self.homed, self.homed_how = False, "not homed: " + "; ".join(problems)
            log.warning("%s; %s", self.homed_how, NOT_HOMED_HINT)
            return
        self._apply_zero(doc["zero_lengths_m"])
        self.homed, self.homed_how = True, f"homed ({doc.get('method')}, {doc.get('date')}; {st.path})"
        log.info("%s", self.homed_how)

    def _homing_stopped(self) -> None:
        """The daemon stops: keep where every drive was left (the next start checks it)."""
        path = self._homing_setup.path
        if not self.homed or path is None or self._homing_setup.trusted is not None:
            return
        try:
            update_last_counts(path, [f.position_counts for f in self._feedback()])
        except (OSError, ValueError) as e:
            log.warning("homing file %s: last positions not kept (%s): homing required at the next start", path, e)

    def _homing_check(self) -> None:
        """Every cycle: the stored homing checked once every drive reported its position; a
        drive that booted since the zero was found is not homed any more."""
        fb = self._feedback()
        self._drive_homing_step()
        if self._stored is not None and fb and all(f.tpdo_count > 0 for f in fb):
            self._stored_checked(check_stored(self._stored, self.node_ids, [f.identity for f in fb],
                                              [f.position_counts for f in fb], self._counts_per_m))
        if not self.homed:
            return
        for i, f in enumerate(fb):
            if i < len(self._boots_at_home) and f.boots != self._boots_at_home[i]:
                self.homed = False
                self.homed_how = (f"not homed: drive node {f.node_id} (cable {f.cable}) rebooted (boot-up frame) "
                                  f"and may have lost its zero")
                self.pretensioned = False
                log.error("%s; %s", self.homed_how, NOT_HOMED_HINT)
                if self._homing_setup.path is not None and self._homing_setup.trusted is None:
                    try:       # once per reboot: the stored zero of that drive is gone too
                        invalidate(self._homing_setup.path, self.homed_how[len("not homed: "):])
                    except (OSError, ValueError) as e:
                        log.warning("homing file %s not marked invalid: %s", self._homing_setup.path, e)
                self._publish()
                return

    def _not_homed(self) -> C.Result | None:
        """The refusal of motion and pretension while not homed."""
        if self.homed:
            return None
        return C.Result(False, f"{self.homed_how}; {NOT_HOMED_HINT}", {"homing": self._homing_status()},
                        "not_homed")

    def _apply_zero(self, zero_lengths_m) -> None:
        self.drives.set_zero_lengths(tuple(zero_lengths_m))
        self._zero_lengths = tuple(float(z) for z in zero_lengths_m)
        self._boots_at_home = tuple(f.boots for f in self._feedback())

    def _homing_status(self) -> dict:
        d = {"homed": self.homed, "how": self.homed_how, "running": self._homing is not None}
        if self._homing is not None:
            d["progress"] = self._homing.progress(self._now)
        return d

    def _store_homing(self, method: str, zero, counts) -> str:
        """Apply the new zero, keep it in the homing file; '' or why the file was not written."""
        self._apply_zero(zero)
        fb = self._feedback()
        path = self._homing_setup.path
        self.homed, self.homed_how = True, f"homed ({method}, this run)"
        if path is None:
            return ""
        try:
            write_homing(path, homing_document(method, self.node_ids, self.names, [f.identity for f in fb],
                                               zero, counts))
        except OSError as e:
            log.warning("homing file %s not written: %s", path, e)
            return f"homing file {path} not written: {e}"
        self.homed_how = f"homed ({method}, this run; {path})"
        return ""

    # ------------------------------------------------------------------ the command
    def _cmd_home(self, cmd: C.Home, reply: C.Reply, now: float) -> None:
        why = None
        if self.state is not State.DISABLED:
            why = (f"home refused in {self.state.value}: homing starts from DISABLED "
                   f"(`cdpsctl disable` first{'; `cdpsctl reset` in FAULT' if self.state is State.FAULT else ''})")
        elif self._homing is not None or self._to_drives is not None:
            why = "homing already running"
        lim = self.cfg.interlocks.tpdo_timeout_cycles
        stale = [f"drive node {f.node_id}" for f in self._feedback()
                 if not f.tpdo_count or f.missed_consecutive >= lim]
        if why is None and stale:
            why = f"home refused: no current position from {', '.join(stale)} (TPDOs missing)"
        if why:
            return reply.resolve(C.refused(why))
        counts = [f.position_counts for f in self._feedback()]
        if cmd.fixture:
            rest = self._home_unloaded if cmd.unloaded else self._home_loaded
            zero = fixture_zero(counts, self._counts_per_m, rest)
            method = "fixture-unloaded" if cmd.unloaded else "fixture-loaded"
            err = self._store_homing(method, zero, counts)
            log.info("homed by fixture (%s): zero lengths %s m", method, [f"{z:.6f}" for z in zero])
            data = {"method": method, "zero_lengths_m": list(zero), "counts": counts, "file_error": err or None}
            if self._zero_to_drives(method, reply, data):
                self._event("homing_start", "fixture zero into the drives (CiA 402 homing mode)")
                return None
            self._event("homed", method)
            return reply.resolve(C.Result(True, "", {**data, "homing": self._homing_status()}))
        self._homing = TensionHoming(self._homing_params, now, reply)
        self.homed, self.homed_how = False, "not homed: tension homing running"
        self._event("homing_start", "tension homing")
        self._request_power("enabled")

    # ------------------------------------------------------------------ the procedure
    def _homing_step(self, now: float) -> None:
        h = self._homing
        m = self._meas
        v = h.step(now, faulted=self.state is State.FAULT, enabled=self.power.target == "enabled"
                   and not self.power.pending, rest_m=m.rest_m, tensions_n=m.tensions_n,
                   counts=[f.position_counts for f in self._feedback()])
        if isinstance(v, HomingDone):
            self._homing = None
            counts = [f.position_counts for f in self._feedback()]
            err = self._store_homing("tension", v.zero_lengths_m, counts)
            self._request_power("disabled")
            log.info("homed by tension: zero lengths %s m", [f"{z:.6f}" for z in v.zero_lengths_m])
            data = {**v.data, "zero_lengths_m": list(v.zero_lengths_m), "counts": counts, "file_error": err or None}
            if any(self._drive_homing_offered()):      # once disabled: the zero into those drives
                self._to_drives_after_disable = ("tension", h.reply, data)
                return
            self._event("homed", "tension homing")
            h.reply.resolve(C.Result(True, "", {**data, "homing": self._homing_status()}))
        elif isinstance(v, HomingFailed):
            self._homing_fail(v.why)

    def _homing_fail(self, why: str) -> None:
        h, self._homing = self._homing, None
        if h is None:
            return
        self.homed_how = f"not homed: {why}"
        if self.state is not State.FAULT:
            self._request_power("disabled")
            self._event("homing_failed", why)
        h.reply.resolve(C.refused(why))

    def _homing_send(self, now: float) -> bool:
        """While the procedure drives: its setpoints (no feed-forward); True if it sent."""
        h = self._homing
        if h is None or not h.driving or self.state is State.FAULT:
            return False
        cmd = list(h.setpoints)
        self._cmd_rest, self._cmd_tq = cmd, [0.0] * 4
        self.drives.send(now, cmd, self._cmd_tq)
        return True

    # ------------------------------------------------------------------ CiA 402 homing mode
    def _drive_homing_offered(self) -> tuple:
        off = tuple(self.drives.drive_homing_offered())
        return off if len(off) == 4 else (False,) * 4

    def _zero_to_drives(self, method: str, reply, data: dict) -> bool:
        """Start the drives' own homing (those that offer it) so that their configured zero is
        right where they are now; True if started (the reply is answered when it ends)."""
        offered = self._drive_homing_offered()
        if not any(offered):
            return False
        counts = [f.position_counts for f in self._feedback()]
        rest = [self._zero_lengths[i] + counts[i] / self._counts_per_m[i] for i in range(4)]
        want = [round((rest[i] - self.scales[i].zero_length_m) * self._counts_per_m[i]) if offered[i] else None
                for i in range(4)]
        try:
            self.drives.start_drive_homing(want)
        except DriveError as e:
            log.warning("the zero stays the master's own: %s", e)
            data["drive_homing"] = [str(e)]
            return False
        self._to_drives = (method, tuple(rest), reply, data)
        self.homed, self.homed_how = False, "not homed: CiA 402 homing of the drives running"
        return True

    def _drive_homing_step(self) -> None:
        """Every cycle: start the pending run once disabled; take the zero when the run ended."""
        pend = self._to_drives_after_disable
        if pend is not None and (self.state is State.FAULT or self.power.target == "disabled"
                                 and not self.power.pending):
            method, reply, data = pend
            self._to_drives_after_disable = None
            if self.state is State.FAULT:        # the master's zero stands; not into the drives now
                data["drive_homing"] = ["not done: a fault occurred before the drives were disabled"]
            if self.state is State.FAULT or not self._zero_to_drives(method, reply, data):
                self._event("homed", method)
                reply.resolve(C.Result(True, "", {**data, "homing": self._homing_status()}))
        if self._to_drives is None or self.drives.drive_homing_busy:
            return
        method, rest, reply, data = self._to_drives
        self._to_drives = None
        results = list(self.drives.drive_homing_results)
        fb = self._feedback()
        # a run's own read of 0x6064 after it (also when it failed after changing the counter)
        counts = [r.counts if r is not None and r.counts is not None else f.position_counts
                  for r, f in zip(results, fb)]
        zero = fixture_zero(counts, self._counts_per_m, rest)
        err = self._store_homing(method, zero, counts)
        used = [f.node_id for r, f in zip(results, fb) if r is not None and r.ok]
        failed = [r.text for r in results if r is not None and not r.ok]
        if used:
            self.homed_how += f"; CiA 402 homing mode on drive node(s) {used}"
        for text in failed:
            log.warning("%s: that drive keeps the master's own zero", text)
        log.info("zero into the drives (CiA 402 homing mode) on nodes %s: zero lengths %s m", used,
                 [f"{z:.6f}" for z in zero])
        self._event("homed", method)
        reply.resolve(C.Result(True, "", {**data, "zero_lengths_m": list(zero), "counts": counts,
                                          "file_error": err or data.get("file_error"),
                                          "drive_homing": [r.text for r in results if r is not None],
                                          "homing": self._homing_status()}))
