"""A move's life in the Controller (part of runtime.loop.Controller): started from its
validated plan, retargeted, ended (arrived, stopped, fault), and what the status and the log
say about it: the time since the move started (a re-plan or the braking of a stop does not
restart it), how it ended and where, in deg and mm.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from controller.control import commands as C
from controller.control.states import State
from controller.runtime.status import pose_dict
from controller.runtime.validator import MoveJob
from controller.units import pose_text

__all__ = ["Moves", "move_end_text", "move_view"]

log = logging.getLogger("controller.runtime.loop")


def move_end_text(mv: dict, pose: Sequence[float]) -> str:
    """How move ``mv`` ended and where (the planned pose at rest, SI in, units out):
    ``move 4 stopped at roll 2.62 deg, ... after 2.75 s (3.70 s planned; target roll 0.00 deg, ...)``."""
    head = f"move {mv['id']} {mv['result']} at {pose_text(pose)} after {mv['elapsed_s']:.2f} s"
    if mv["result"] == "arrived":
        return head
    tgt = mv.get("target") or {}
    where = pose_text([tgt[k] for k in ("roll_rad", "pitch_rad", "yaw_rad", "lift_m")]) if tgt else "n/a"
    return f"{head} ({mv.get('planned_s', 0.0):.2f} s planned; target {where})"


def move_view(mv: dict, now_s: float, remaining_s: float) -> dict:
    """The status's copy of the move: while it runs, ``elapsed_s`` counts from its start and
    ``duration_s`` is that plus what the current plan (or braking) has left (s)."""
    out = dict(mv)
    out.pop("t0_s", None)
    if mv["active"]:
        out["elapsed_s"] = max(0.0, now_s - mv["t0_s"])
        out["duration_s"] = out["elapsed_s"] + max(0.0, remaining_s)
    return out


class Moves:
    """The move side of the Controller (mixin: uses the Controller's state)."""

    def _start_move(self, job: MoveJob) -> None:
        self._pending = None
        res = job.result
        if self.planner.state != job.start:
            # a move executes exactly the trajectory that was validated, or none
            return job.reply.resolve(C.refused("move refused: the planned state changed while the move "
                                               "was checked (it was validated from another start); "
                                               "send it again"))
        # settle the answer first (a requester that gave up meanwhile cancels the move), make
        # the move visible in the status, then wake the requester: whoever reads the status
        # after an accepted move sees it MOVING, never the READY of before
        if not job.reply.resolve(C.Result(True, "", {"move_id": job.job_id, "duration_s": res.duration_s,
                                                     "target": pose_dict(res.target)}), deliver=False):
            log.warning("move %s not started: its requester gave up waiting (%s)", job.job_id,
                        job.reply.wait(0).error if job.reply.wait(0) else "answered")
            return
        old = self._move
        if old["active"]:  # a retarget: the move in flight ends here, from the predicted state
            log.info("move %s superseded by move %s at %s after %.2f s", old["id"], job.job_id,
                     pose_text(self.planner.state.pose), self._now - old["t0_s"])
        self._begin_motion(res, job.speed)
        self._move = {"id": job.job_id, "active": True, "owner": job.owner, "result": None,
                      "duration_s": res.duration_s, "planned_s": res.duration_s,
                      "elapsed_s": 0.0, "target": pose_dict(res.target), "t0_s": self._now}
        self._event("move_start", f"move {job.job_id} to {pose_text(res.target)}, "
                                  f"{res.duration_s:.2f} s planned")    # publishes the status
        job.reply.deliver()

    def _begin_motion(self, checked, speed: float) -> None:
        """The one place a motion starts: a validated plan (validation.Checked) handed to the
        planner, which executes exactly that trajectory."""
        self.planner.follow(checked.plan, checked.target, speed)

    def _motion_ended(self) -> None:
        mv = self._move
        text = f"move {mv['id']} {mv['result']}"
        if mv["active"]:
            mv["active"] = False
            if mv["result"] is None:
                mv["result"] = "arrived"
            mv["elapsed_s"] = mv["duration_s"] = max(0.0, self._now - mv["t0_s"])
            text = move_end_text(mv, self.planner.state.pose)
            if self.state is not State.MOVING:   # e.g. the braking of a soft fault: FAULT already
                log.info("%s", text)
        if self.state is State.MOVING:
            self._event("move_end", text)         # the state change logs it
        if self._disable_after_stop:
            self._do_disable("disable after stop")
