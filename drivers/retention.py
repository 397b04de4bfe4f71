"""Bounded disk use: keep only the newest files of a kind in a directory (bus traces,
post-mortems). Pure file-system policy, shared by drivers/bus.py and controller telemetry."""
from __future__ import annotations

import glob
import logging
import os
from collections.abc import Iterable

__all__ = ["prune_oldest"]

log = logging.getLogger(__name__)


def prune_oldest(directory: str, pattern: str | tuple[str, ...], keep: int, *,
                 exclude: Iterable[str] = ()) -> list[str]:
    """Remove the oldest files (by modification time, then name) of ``directory`` matching
    the glob ``pattern`` (or any of a tuple of them) so that at most ``keep`` remain; files in
    ``exclude`` (e.g. the one being written) always stay and count. Returns the removed paths; errors are logged."""
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep!r}")
    excl = {os.path.abspath(p) for p in exclude}
    found = []
    paths = {p for pat in ((pattern,) if isinstance(pattern, str) else pattern)
             for p in glob.glob(os.path.join(glob.escape(directory), pat))}
    for p in paths:
        try:
            found.append((os.stat(p).st_mtime, os.path.basename(p), os.path.abspath(p)))
        except OSError:
            continue
    found.sort()
    removable = [p for _, _, p in found if p not in excl]
    excess = len(found) - keep
    removed = []
    for p in removable[:max(0, excess)]:
        try:
            os.unlink(p)
            removed.append(p)
        except OSError as e:
            log.warning("cannot remove old file %s: %s", p, e.strerror)
    return removed
