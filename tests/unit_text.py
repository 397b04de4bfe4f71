"""The units rule for printed text, as a checker (tests/test_cli_walk.py): every number a person
reads is followed by its unit, or is a count or an identifier the text says it is.

``unitless(text)`` returns the numbers (with their line) that break the rule. Allowed without a
unit, and only these:
- a number followed by a unit (``5 deg``, ``t=1.2s``, ``23.5 N``) or one of a run of numbers that
  ends with one (``23.1  23.2  23.0  23.1  N``);
- a count: followed by what it counts (``1500 cycles``, ``3 samples``, ``1 in history``);
- an identifier: after the word that says what it identifies (``move #3``, ``node 2``,
  ``drive 1``, ``cable 4``, ``pid 123``, ``protocol 1``, ``SCHED_FIFO 80``), a node list
  (``nodes 1, 2, 3, 4``, ``[1, 2]``, ``1:Operation enabled``), a version, a wall clock time,
  a date, a hexadecimal code, a path, a configuration key;
- the rows of a table whose header names one unit per number column (``length mm``).
"""

from __future__ import annotations

import re

UNITS = ("deg", "rad", "mm", "m", "um", "nm", "N", "N/m", "N*m", "N/mm", "s", "ms", "us", "Hz", "kg", "g",
         "%", "bytes", "KiB", "MiB", "V", "A", "deg/s", "mm/s", "rad/s", "m/s", "kbit/s", "bit/s")
# what a bare number may count (the word after it)
COUNT_NOUNS = ("cycles", "cycle", "samples", "sample", "poses", "pose", "periods", "period", "points", "point",
               "iterations", "bytes", "deadline", "consecutive", "missed", "undecodable", "in", "measurement", "measurements",
               "measurement(s)", "written", "already", "faults", "fault", "drives", "clients", "rows", "lines",
               "frames", "times", "files", "x", "TPDOs", "value", "values", "retries", "attempts", "parameters", "entries")
# a bare number may be a ratio where the word before says so
RATIO_WORDS = ("condition", "fraction", "ratio", "factor")
# what a bare number may identify (the word before it)
ID_WORDS = ("#", "move", "moves", "node", "nodes", "drive", "drives", "cable", "cables", "pid", "protocol",
            "SCHED_FIFO", "priority", "fd", "pose", "version", "v", "id", "ids", "line", "lines", "cpus", "cpu",
            "format", "python", "Python", "client", "index", "step", "nodeid", "COB-ID", "emcy", "EMCY", "sub",
            "bit", "bits")

_UNIT_RE = "|".join(re.escape(u) for u in sorted(UNITS, key=len, reverse=True))
_NUM = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"
# spans that hold digits but are no quantities
_SKIP = [
    r"\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d(?:[,.]\d+)?",     # timestamps
    r"\d{8}-\d{6}(?:\.\d+)?",                            # file-name stamps
    r"\b\d\d:\d\d:\d\d\b",                               # wall clock
    r"\b\d{4}-\d\d-\d\d\b",                              # dates
    r"\b0x[0-9A-Fa-f]+\b",                               # hex codes
    r"\b\d+\.\d+\.\d+(?:[.\w+-]*)\b",                    # versions
    # paths (not the / of a unit: N/mm, deg/s, kbit/s)
    r"(?<!\bN)(?<!\bdeg)(?<!\bmm)(?<!\brad)(?<!\bm)(?<!\bbit)(?<!\bkbit)(?:~|\.{0,2})/[^\s,;)'\"]*",
    r"\b[a-z_]+(?:\.[a-z_0-9]+)+\b",                     # configuration keys, module names
    r"\b[A-Za-z_]+\d[\w]*\b",                            # words with digits (p99, d2, can0, axial_rigidity_1)
    r"\b\d+x\d+\b",                                      # grid sizes (5x5)
    r"\bnode\s+\d+(?:\s*\(cable\s+\d+\))?",
    r"\bnodes\s+\[?\d+(?:,\s*\d+)*\]?",
    r"\b(?:cpus|nodes|drives|ids)\s+\[\d+(?:,\s*\d+)*\]",      # id lists
    r"(?<![\w.])\d+:(?=[A-Z])",                          # 1:Operation enabled
    r"'[^']*'",                                          # quoted names
    r"\bposes? \d+/\d+",                                 # pose 3/12 (of a plan)
    r"\bCiA \d+",                                        # the standard's name
    r"\[Errno \d+\]",
    r"\bmode 0[0-7]{3}\b",                               # file modes
    r"\b[A-Za-z]\w*(?:-\w+)+\b",                          # hyphenated names with digits (cdps-sim-123, bit-7)
    r"\bcables\s+\d+(?:,\s*\d+)*",                       # cable names
]
_SKIP_RE = re.compile("|".join(f"(?:{s})" for s in _SKIP))
_TOKEN_RE = re.compile(rf"(?<![\w.]){_NUM}(?:\.\.{_NUM})?(?![\w.])")   # a number or a range a..b


def _header_units(line: str) -> int:
    """How many column units a table header names (``length mm  rest mm  tension N``)."""
    return len(re.findall(rf"(?<![\w/*])(?:{_UNIT_RE})(?![\w/*])", line)) if re.search(r"[A-Za-z]", line) else 0


def unitless(text: str) -> list[tuple[str, str]]:
    """The (number, line) pairs of ``text`` that have no unit and are no count or identifier."""
    bad: list[tuple[str, str]] = []
    header_units = 0
    for raw in text.splitlines():
        line = _SKIP_RE.sub(lambda m: "_" * len(m.group(0)), raw)   # no quantity, and it breaks a run
        nums = list(_TOKEN_RE.finditer(line))
        hu = _header_units(raw) if not nums else 0
        if hu >= 2:
            header_units = hu
            continue
        if header_units and nums and len(nums) <= header_units + 1 and not re.search(r"\b[a-z]{3,}\b", line):
            continue  # a row of the table above (its first column may be a name)
        if not nums:
            continue
        header_units = 0  # the table (if any) ended
        for m in nums:
            after = line[m.end():]
            before = line[:m.start()].rstrip()
            if re.match(rf"[\])]?\s?(?:{_UNIT_RE})(?![\w])", after):
                continue
            # one of a run of numbers ending in a unit
            run = re.match(rf"(?:\s+{_NUM})*\s+(?:{_UNIT_RE})(?![\w])", after)
            if run:
                continue
            # ranges and lists: 30..70 mm, [12, 40] N, (0, 1] kg
            if re.match(rf"(?:\s*(?:\.\.|,|-)\s*{_NUM})+\]?\)?\s?(?:{_UNIT_RE})(?![\w])", after):
                continue
            if re.match(r"\s+has no unit", after):
                continue  # the message is that the user's number lacks one
            word_after = re.match(r"\s+([\w()#%-]+)", after)
            if word_after and (word_after.group(1) in COUNT_NOUNS or word_after.group(1).rstrip(")") in COUNT_NOUNS):
                continue
            word_before = re.search(r"([#\w-]+)[\s:=]*$", before)
            wb = word_before.group(1) if word_before else ""
            if wb in ID_WORDS or wb in RATIO_WORDS or before.endswith("#"):
                continue
            if wb.startswith("--"):
                continue  # the user's own input, echoed after its option
            bad.append((m.group(0), raw.strip()))
    return bad
