"""The homing file: the zero of every drive found by ``cdpsctl home``, with the drives' identities.

YAML in the state directory (``homing.yaml``; ``homing-sim.yaml`` for ``cdpsd --sim``), written
atomically. A stored zero is used only for the drives it was found on: per node the identity
0x1018 (vendor, product, revision, serial) must be the one the drive reports at start-up
(:func:`check_stored` names every drive that differs). SI inside; lengths printed with units.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Sequence
from pathlib import Path

import yaml

from controller.config_paths import state_dir

__all__ = ["FORMAT", "homing_path", "homing_document", "write_homing", "read_homing", "check_stored"]

FORMAT = "cdps-homing/1"
_ID_KEYS = ("vendor", "product", "revision", "serial")


def homing_path(sim: bool = False) -> Path:
    """Where the daemon keeps its homing result (the state directory, config_paths.state_dir)."""
    return state_dir() / ("homing-sim.yaml" if sim else "homing.yaml")


def homing_document(method: str, node_ids: Sequence[int], cables: Sequence[str], identities: Sequence,
                    zero_lengths_m: Sequence[float], counts: Sequence[int]) -> dict:
    """The file's content: method, date, and per drive its identity, zero (m) and the counts at home."""
    drives = []
    for i, nid in enumerate(node_ids):
        ident = identities[i] or (None,) * 4
        d = {"cable": str(cables[i]), "node_id": int(nid)}
        d.update({k: None if v is None else int(v) for k, v in zip(_ID_KEYS, ident)})
        d.update({"zero_length": f"{zero_lengths_m[i]:.9f} m", "counts_at_home": int(counts[i])})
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
        doc["zero_lengths_m"] = [_metres(d["zero_length"]) for d in doc["drives"]]
        for d in doc["drives"]:
            int(d["node_id"])
    except (OSError, yaml.YAMLError, ValueError, KeyError, TypeError) as e:
        return None, f"homing file {p} unusable: {e}"
    return doc, ""


def check_stored(doc: dict, node_ids: Sequence[int], identities: Sequence) -> list[str]:
    """Every reason the stored homing does not fit these drives (empty: it fits)."""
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
    return out
