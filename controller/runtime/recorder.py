"""Telemetry files off the loop thread: recordings on request and post-mortems after faults.

The loop hands snapshot jobs to the "cdps-writer" thread (bounded queue; never blocks the
cycle) and collects the results once per cycle (``finished``). A post-mortem is written
POSTMORTEM_DELAY_S after its fault so that it shows the reaction too, as CSV (write_csv) or in
a format whose writer the composition root injects (telemetry.postmortem_format mcap: cdpsd
passes a controller.service.ros.mcap_io.SnapshotWriter; the runtime does not import the service).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import NamedTuple

from controller.control.states import FaultRecord
from controller.runtime.telemetry import Ring, Snapshot, postmortem_path, prune_postmortems, unique_path, write_csv

__all__ = ["Recorder", "Written", "POSTMORTEM_DELAY_S", "SnapshotWriter"]

# (path, snapshot, metadata, pause) -> rows written; ``pause`` is called now and then (yield to the loop)
SnapshotWriter = Callable[[str, Snapshot, dict, Callable[[], None]], int]

log = logging.getLogger(__name__)

POSTMORTEM_DELAY_S = 0.5     # the post-mortem includes this much of the reaction
_QUEUE_LEN = 16


class _Job(NamedTuple):
    kind: str                 # "record" | "postmortem"
    path: str
    rows: int
    end: int                  # ring count at the request
    token: object             # the requester's handle (a reply), or None
    fault: FaultRecord | None


class Written(NamedTuple):
    """A finished file: its job's kind, path, rows written, token, fault, and error (or None)."""

    kind: str
    path: str
    rows: int
    token: object
    fault: FaultRecord | None
    error: str | None


class Recorder:
    """The writer thread and the post-mortem schedule of one loop."""

    def __init__(self, ring: Ring, *, rate_hz: float, config_source: str, postmortem_dir: str,
                 postmortem_s: float, postmortem_keep: int = 50, pause: Callable[[], None] = lambda: None,
                 postmortem_format: str = "csv", writers: Mapping[str, SnapshotWriter] | None = None):
        self.ring = ring
        if postmortem_format != "csv" and postmortem_format not in (writers or {}):
            raise ValueError(f"telemetry.postmortem_format {postmortem_format!r}: no writer given for it "
                             "(cdpsd injects the MCAP writer; an embedding passes writers={'mcap': ...})")
        self.postmortem_format = postmortem_format
        self._pm_writer = (writers or {}).get(postmortem_format)
        self.rate_hz = rate_hz
        self.config_source = config_source
        self.postmortem_dir = postmortem_dir
        self.postmortem_s = postmortem_s
        self.postmortem_keep = postmortem_keep
        self._pause = pause
        self._q: queue.Queue = queue.Queue(maxsize=_QUEUE_LEN)
        self._done: deque = deque()
        self._due: list = []                 # (due_s, fault record)
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="cdps-writer", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        if self._thread is not None:
            try:
                self._q.put_nowait(None)
            except queue.Full:
                pass

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait until every queued file is written (tests)."""
        end = time.monotonic() + timeout_s
        while self._q.unfinished_tasks and time.monotonic() < end:
            time.sleep(0.001)

    def record(self, path: str, rows: int, token) -> bool:
        """Queue a recording of the last ``rows`` rows; False when the writer is busy."""
        return self._submit(_Job("record", path, rows, self.ring.count, token, None))

    def fault(self, rec: FaultRecord, now_s: float) -> None:
        """Schedule the post-mortem of ``rec``."""
        self._due.append((now_s + POSTMORTEM_DELAY_S, rec))

    def step(self, now_s: float, entries, stopping: bool) -> None:
        """Queue the post-mortems that are due (all of them when ``stopping``); ``entries``:
        the fault history (the record as it is now is written)."""
        if not self._due:
            return
        keep = []
        for due, rec in self._due:
            if now_s >= due or stopping:
                cur = next((e for e in entries if e.time_s == rec.time_s and e.code == rec.code
                            and e.drive == rec.drive), rec)
                path = postmortem_path(self.postmortem_dir, rec.code, rec.wall_time, drive=rec.drive,
                                       ext=self.postmortem_format)
                rows = min(int(self.postmortem_s * self.rate_hz), self.ring.max_rows())
                self._submit(_Job("postmortem", path, rows, self.ring.count, None, cur))
            else:
                keep.append((due, rec))
        self._due = keep

    def finished(self):
        """The files written since the last call (Written, oldest first; the loop asks every
        cycle: an empty tuple, nothing made, when there are none)."""
        if not self._done:
            return ()
        out = []
        while self._done:
            out.append(self._done.popleft())
        return out

    def _submit(self, job: _Job) -> bool:
        try:
            self._q.put_nowait(job)
            return True
        except queue.Full:
            log.warning("telemetry writer busy: %s %s dropped", job.kind, job.path)
            return False

    def _run(self) -> None:
        while True:
            job = self._q.get()
            try:
                if job is None:
                    return
                snap = self.ring.snapshot(job.rows, job.end)
                meta = {"rate_hz": self.rate_hz, "kind": job.kind, "config": self.config_source}
                rec = job.fault
                if rec is not None:
                    meta.update({"fault": rec.code, "class": rec.cls.value, "cause": rec.cause,
                                 "fault_time_s": rec.time_s})
                path = unique_path(job.path) if job.kind == "postmortem" else job.path
                if job.kind == "postmortem" and self._pm_writer is not None:
                    n = self._pm_writer(path, snap, meta, self._pause)
                else:
                    n = write_csv(path, snap, title=job.kind, meta=meta, pause=self._pause)
                if job.kind == "postmortem":  # bounded disk use: telemetry.postmortem_keep files
                    prune_postmortems(path, self.postmortem_keep)
                self._done.append(Written(job.kind, path, n, job.token, rec, None))
            except Exception as e:
                self._done.append(Written(job.kind, job.path, 0, job.token, job.fault, str(e)))
            finally:
                self._q.task_done()
