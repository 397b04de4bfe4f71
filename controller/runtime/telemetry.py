"""Telemetry: a preallocated ring buffer of every control cycle, recordings and post-mortems.

The loop thread calls ``Ring.put`` once per cycle (no allocation: float arrays preallocated
for ``ring_s`` seconds of cycles). ``Ring.snapshot(seconds)`` copies the newest rows (C-level
array slices; safe from another thread as long as the rows are not overwritten during the copy,
which the seconds <= 90 % of the ring bound guarantees). ``write_csv`` writes a snapshot as
CSV with a commented header giving every column's unit; ``read_csv`` reads it back.

Units: SI (s, rad, m, N, N*m). Cable columns are in the cable order of docs/model.md.
"""

from __future__ import annotations

import math
import os
import time
from array import array
from collections.abc import Sequence

__all__ = ["COLUMNS", "Ring", "Snapshot", "write_csv", "read_csv", "postmortem_path", "unique_path",
           "prune_postmortems", "POSTMORTEM_PATTERN", "POSTMORTEM_PATTERNS"]

POSTMORTEM_PATTERN = "postmortem-*.csv"
POSTMORTEM_PATTERNS = (POSTMORTEM_PATTERN, "postmortem-*.mcap")  # telemetry.postmortem_format csv | mcap

_POSE = (("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"), ("lift", "m"))


def _cables(prefix: str, unit: str) -> list[tuple[str, str]]:
    return [(f"{prefix}{i}_{unit.replace('*', '')}", unit) for i in (1, 2, 3, 4)]


# (column name, unit); names carry the unit suffix too
COLUMNS: tuple[tuple[str, str], ...] = tuple(
    [("t_s", "s"), ("lateness_s", "s"), ("compute_s", "s"), ("state", "code"),
     ("miss", "1")]
    + [(f"planned_{n}_{u}", u) for n, u in _POSE]
    + [(f"measured_{n}_{u}", u) for n, u in _POSE]
    + _cables("length_planned_", "m")
    + _cables("rest_cmd_", "m")
    + _cables("rest_meas_", "m")
    + _cables("tension_planned_", "N")
    + _cables("tension_meas_", "N")
    + _cables("torque_ff_", "N*m")
    + _cables("torque_meas_", "N*m"))

_NC = len(COLUMNS)

STATE_CODES = {"OFF": 0, "CONNECTING": 1, "DISABLED": 2, "PRETENSIONING": 3, "READY": 4,
               "MOVING": 5, "FAULT": 6, "HOLDING": 7, "HOMING": 8}


class Snapshot:
    """Copied rows: ``columns`` (names), ``data`` (one array per column), ``rows``."""

    __slots__ = ("columns", "data", "rows")

    def __init__(self, data: list[array]):
        self.columns = tuple(n for n, _ in COLUMNS)
        self.data = data
        self.rows = len(data[0]) if data else 0

    def column(self, name: str) -> array:
        return self.data[self.columns.index(name)]


class Ring:
    """Preallocated ring of ``capacity`` cycles (columns of doubles)."""

    def __init__(self, capacity: int):
        if capacity < 2:
            raise ValueError("telemetry ring needs at least 2 rows")
        self.capacity = int(capacity)
        self._cols = [array("d", bytes(8 * self.capacity)) for _ in range(_NC)]
        self.count = 0          # rows ever written; the newest is (count - 1) % capacity

    def put(self, t_s: float, lateness_s: float, compute_s: float, state: int, miss: bool,
            pose_planned: Sequence[float], pose_measured: Sequence[float] | None,
            lengths_planned: Sequence[float], rest_cmd: Sequence[float], rest_meas: Sequence[float],
            tension_planned: Sequence[float], tension_meas: Sequence[float],
            torque_ff: Sequence[float], torque_meas: Sequence[float]) -> None:
        """Store one cycle (the loop thread only)."""
        i = self.count % self.capacity
        c = self._cols
        c[0][i] = t_s
        c[1][i] = lateness_s
        c[2][i] = compute_s
        c[3][i] = state
        c[4][i] = 1.0 if miss else 0.0
        k = 5
        for v in pose_planned:
            c[k][i] = v
            k += 1
        if pose_measured is None:
            for _ in range(4):
                c[k][i] = math.nan
                k += 1
        else:
            for v in pose_measured:
                c[k][i] = v
                k += 1
        for seq in (lengths_planned, rest_cmd, rest_meas, tension_planned, tension_meas,
                    torque_ff, torque_meas):
            c[k][i] = seq[0]
            c[k + 1][i] = seq[1]
            c[k + 2][i] = seq[2]
            c[k + 3][i] = seq[3]
            k += 4
        self.count += 1

    def set_timing(self, compute_s: float, miss: bool) -> None:
        """Complete the newest row with its cycle's compute time (s) and deadline miss, known
        only once the cycle has ended (the loop thread only, after put)."""
        if self.count:
            i = (self.count - 1) % self.capacity
            self._cols[2][i] = compute_s
            self._cols[4][i] = 1.0 if miss else 0.0

    def max_rows(self) -> int:
        """The most rows a snapshot may take (90 % of the ring: safe against overwrite)."""
        return max(1, int(self.capacity * 0.9))

    def snapshot(self, rows: int, end: int | None = None) -> Snapshot:
        """Copy of the newest ``rows`` rows (up to ``end`` = a past ``count``), oldest first."""
        end = self.count if end is None else min(end, self.count)
        n = max(0, min(rows, self.max_rows(), end))
        start = end - n
        a, b = start % self.capacity, end % self.capacity
        out = []
        for col in self._cols:
            if n == 0:
                out.append(array("d"))
            elif a < b:
                out.append(col[a:b])
            else:
                out.append(col[a:] + col[:b])
        return Snapshot(out)


def write_csv(path: str, snap: Snapshot, *, title: str = "telemetry", meta: dict | None = None,
              pause=None) -> int:
    """Write a snapshot as CSV with a commented header (units per column). Returns the rows.
    ``pause`` (if given) is called every 100 rows (a worker yields to the control loop)."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = path + ".part"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(f"# cdps-joint {title}, format v1, written {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n")
        for k, v in (meta or {}).items():
            f.write(f"# {k}: {v}\n")
        f.write("# units: " + ", ".join(f"{n} [{u}]" for n, u in COLUMNS) + "\n")
        f.write("# state codes: " + ", ".join(f"{v}={k}" for k, v in STATE_CODES.items()) + "\n")
        f.write(",".join(n for n, _ in COLUMNS) + "\n")
        cols = snap.data
        for r in range(snap.rows):
            if pause is not None and r % 100 == 0:
                pause()
            f.write(",".join(repr(col[r]) for col in cols))
            f.write("\n")
    os.replace(tmp, path)
    return snap.rows


def read_csv(path: str) -> tuple[dict[str, str], dict[str, list[float]]]:
    """(header comments as key: value, columns by name) of a file written by ``write_csv``."""
    meta: dict[str, str] = {}
    names: list[str] | None = None
    cols: dict[str, list[float]] = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.rstrip("\n")
            if line.startswith("#"):
                k, _, v = line[1:].strip().partition(": ")
                meta[k] = v
            elif names is None:
                names = line.split(",")
                cols = {n: [] for n in names}
            elif line:
                for n, v in zip(names, line.split(",")):
                    cols[n].append(float(v))
    return meta, cols


def postmortem_path(directory: str, code: str, wall_time: float | None = None, *,
                    drive: int | None = None, ext: str = "csv") -> str:
    """The post-mortem file name (extension ``ext``) in ``directory`` for fault ``code`` (of drive
    node ``drive``): faults of one cycle differ by code or drive; ``unique_path`` settles any remaining tie."""
    t = time.time() if wall_time is None else wall_time
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(t)) + f".{int((t % 1) * 1000):03d}"
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in code)
    node = f"-node{int(drive)}" if drive is not None else ""
    return os.path.join(directory, f"postmortem-{stamp}-{safe}{node}.{ext}")


def unique_path(path: str) -> str:
    """``path``, or ``<stem>-2<ext>``, ``-3``, ... if taken: one file per fault, never an
    overwrite (called by the single writer thread, so the check and the write do not race)."""
    stem, ext = os.path.splitext(path)
    n, out = 1, path
    while os.path.exists(out) or os.path.exists(out + ".part"):
        n += 1
        out = f"{stem}-{n}{ext}"
    return out


def prune_postmortems(written: str, keep: int) -> list[str]:
    """After writing the post-mortem ``written``: keep it and the newest others of its directory,
    ``keep`` files in all (telemetry.postmortem_keep; CSV and MCAP ones counted together, so that
    a change of telemetry.postmortem_format keeps the bound). Returns the removed paths."""
    from drivers.retention import prune_oldest
    return prune_oldest(os.path.dirname(os.path.abspath(written)), POSTMORTEM_PATTERNS, keep, exclude=(written,))
