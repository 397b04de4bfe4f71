"""The homing file: the zero of every drive found by ``cdpsctl home``, with the drives' identities.

YAML at ``homing.file`` (default: ``homing.yaml`` in the state directory; ``cdpsd --sim`` keeps
its own, ``homing-sim.yaml``), written atomically. A stored zero is used only for the drives it
was found on: per node the identity 0x1018 (vendor, product, revision, serial) must be the one
the drive reports at start-up, and its position must be where it was when the daemon last
stopped (``last_counts``, rewritten at every stop by :func:`update_last_counts`): a drive
powered off meanwhile answers with the same identity but an incremental encoder restarts its
count, which only this catches. :func:`check_stored` names every drive that differs. SI inside;
lengths printed with units.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Sequence
from pathlib import Path

import yaml

__all__ = ["FORMAT", "sim_path", "homing_document", "write_homing", "read_homing", "check_stored",
           "update_last_counts", "invalidate", "MAX_POWER_OFF_MOTION_M"]

# how far (rest length) a drive may be from where the daemon left it and still keep its zero:
# more means it moved while nothing watched it or its counter restarted (a power cycle)
MAX_POWER_OFF_MOTION_M = 0.002

FORMAT = "cdps-homing/1"
_ID_KEYS = ("vendor", "product", "revision", "serial")


def sim_path(path: str | os.PathLike) -> Path:
    """The embedded simulator's homing file next to ``path`` (``homing.yaml`` -> ``homing-sim.yaml``):
    a homing of simulated drives never stands in for the real ones'."""
    p = Path(path)
    return p.with_name(p.stem + "-sim" + p.suffix)


def homing_document(method: str, node_ids: Sequence[int], cables: Sequence[str], identities: Sequence,
                    zero_lengths_m: Sequence[float], counts: Sequence[int]) -> dict:
    """The file's content: method, date, and per drive its identity, zero (m) and the counts at home."""
    drives = []
    for i, nid in enumerate(node_ids):
        ident = identities[i] or (None,) * 4
        d = {"cable": str(cables[i]), "node_id": int(nid)}
        d.update({k: None if v is None else int(v) for k, v in zip(_ID_KEYS, ident)})
        d.update({"zero_length": f"{zero_lengths_m[i]:.9f} m", "counts_at_home": int(counts[i]),
                  "last_counts": int(counts[i])})
        drives.append(d)
    return {"format": FORMAT, "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "method": method, "drives": drives}


def write_homing(path: str | os.PathLike, doc: dict) -> None:
    """Write atomically (a temporary file renamed over it); OSError if the directory is not writable."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    os.replace(tmp, p)


def _metres(text) -> float:
    num, _, unit = str(text).partition(" ")
    if unit.strip() != "m":
        raise ValueError(f"zero_length {text!r}: expected '<number> m'")
    return float(num)


def read_homing(path: str | os.PathLike) -> tuple[dict | None, str]:
    """(document with ``zero_lengths_m`` added, "") or (None, why not: missing, unreadable, malformed)."""
    p = Path(path)
    if not p.exists():
        return None, f"no homing file {p}"
    try:
        doc = yaml.safe_load(p.read_text())
        if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("drives"), list):
            raise ValueError(f"expected format {FORMAT} with a drives list")
        if doc.get("invalid"):
            return None, f"homing file {p}: {doc['invalid']}"
        doc["zero_lengths_m"] = [_metres(d["zero_length"]) for d in doc["drives"]]
        for d in doc["drives"]:
            int(d["node_id"])
    except (OSError, yaml.YAMLError, ValueError, KeyError, TypeError) as e:
        return None, f"homing file {p} unusable: {e}"
    return doc, ""


def update_last_counts(path: str | os.PathLike, counts: Sequence[int]) -> None:
    """Rewrite ``last_counts`` (the daemon stops: where every drive was left); OSError, ValueError."""
    doc, why = read_homing(path)
    if doc is None:
        raise ValueError(why)
    doc.pop("zero_lengths_m")
    for d, c in zip(doc["drives"], counts):
        d["last_counts"] = int(c)
    write_homing(path, doc)


def invalidate(path: str | os.PathLike, why: str) -> None:
    """Mark the stored homing invalid (a drive rebooted: its zero is gone); OSError if not written."""
    p = Path(path)
    doc = yaml.safe_load(p.read_text()) if p.exists() else None
    if isinstance(doc, dict):
        doc["invalid"] = why
        write_homing(p, doc)


def check_stored(doc: dict, node_ids: Sequence[int], identities: Sequence, counts: Sequence[int] | None = None,
                 counts_per_m: Sequence[float] | None = None) -> list[str]:
    """Every reason the stored homing does not fit these drives (empty: it fits): another node
    set, another identity, or (``counts`` given) a position more than MAX_POWER_OFF_MOTION_M
    from ``last_counts``."""
    drives = doc["drives"]
    if [int(d["node_id"]) for d in drives] != [int(n) for n in node_ids]:
        return [f"the homing file is for nodes {[d['node_id'] for d in drives]}, the drives are {list(node_ids)}"]
    out = []
    for d, ident in zip(drives, identities):
        now = tuple(ident) if ident is not None else (None,) * 4
        stored = tuple(d.get(k) for k in _ID_KEYS)
        if now != stored:
            diff = ", ".join(f"{k} {'-' if a is None else hex(a)} -> {'-' if b is None else hex(b)}"
                             for k, a, b in zip(_ID_KEYS, stored, now) if a != b)
            out.append(f"drive node {d['node_id']} (cable {d['cable']}) is another drive than the one homed ({diff})")
    if counts is None or counts_per_m is None:
        return out
    for d, c, cpm in zip(drives, counts, counts_per_m):
        moved_m = abs(int(c) - int(d.get("last_counts", d["counts_at_home"]))) / abs(cpm)
        if moved_m > MAX_POWER_OFF_MOTION_M:
            out.append(f"drive node {d['node_id']} (cable {d['cable']}) reads {int(c)} counts, {moved_m * 1e3:.1f} mm "
                       f"from where cdpsd left it ({d.get('last_counts')}): it was power-cycled (an incremental "
                       f"encoder restarts its count) or moved unobserved")
    return out
