"""Render the HIL fault matrix's per-scenario results as a Markdown report.

    python tools/fault_report.py [--run] [--results DIR] [--out FILE] [-- extra pytest args]

``--run`` first runs ``tools/hil -- tests/hil/test_fault_matrix.py`` (the guest path on a host
without SocketCAN) and times it. The test writes one JSON per scenario into the results
directory (default ``out/fault-matrix/results``); this script turns them into a table (fault,
phase, detection time, bound, reaction, final state, recovery, setpoints checked, pass) in
``docs/fault-report.md``. A scenario without a result file is listed as "not run". Exit
status: the test run's (with ``--run``), else 0 if every scenario passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FAULTS = ("heartbeat_stop", "emcy", "snap", "spike", "stall", "tpdo_stop", "garbage", "flood",
          "disconnect", "sigkill", "cpu_hog")
PHASES = ("holding", "moving")
WHAT = {
    "heartbeat_stop": "drive 2 stops its heartbeat (sim `inject heartbeat_stop 2`)",
    "emcy": "drive 2 sends EMCY 0x2310 and goes to Fault (sim `inject emcy 2 0x2310`)",
    "snap": "cable 2 snaps: tension 0 (sim `inject snap 2`)",
    "spike": "tension spike +150 N on cable 2, above the 150 N ceiling (sim `inject spike 2 150`)",
    "stall": "motor 2 stalls (sim `inject stall 2`): following error once it must move",
    "tpdo_stop": "drive 2 stops its TPDOs, heartbeat and EMCY go on (sim `inject tpdo_stop 2`)",
    "garbage": "malformed/wrong-length frames on every drive's TPDO/EMCY/heartbeat/SDO ids",
    "flood": "another node floods vcan0 with id 0x010 (above NMT, wins every arbitration)",
    "disconnect": "a client sends half a request / a whole request and disconnects",
    "sigkill": "cdpsd killed with SIGKILL, then restarted (drive EMCYs from the bus trace)",
    "cpu_hog": "a SCHED_FIFO 90 hog (above the loop's 80) on each CPU, busy 65 ms of every 75 ms; "
               "on the restarted daemon, control.deadline_miss_limit 8",
}
EXPECTED = {
    "heartbeat_stop": "hard: heartbeat_lost -> quick stop, FAULT",
    "emcy": "hard: emcy/drive_fault -> quick stop, FAULT",
    "snap": "hard: tension_low (interlocks.tension_samples consecutive samples) -> quick stop, FAULT; "
            "`clear` replaces the cable (fitted slack, drawn in: docs/plant.md)",
    "spike": "hard: tension_high (interlocks.tension_samples consecutive samples) -> quick stop, FAULT",
    "stall": "hard: following_error (or the drive's own 0x8611 Fault) -> quick stop, FAULT",
    "tpdo_stop": "hard: tpdo_timeout -> quick stop, FAULT",
    "garbage": "counted (daemon log), never a fault; moves arrive",
    "flood": "survived, never a fault: vcan has no arbitration (the flood cannot delay a frame) and "
             "kernel filters keep the ids out of the daemon's socket; on a real bus the same flood "
             "would starve SYNC/TPDOs and be caught as tpdo_timeout (hard), tested above",
    "disconnect": "half request ignored, whole request executed, reply dropped; no fault",
    "sigkill": "drives quick-stop by consumer heartbeat (EMCY 0x8130); restart DISABLED, nothing moves",
    "cpu_hog": "a race the host's load decides, each valid first cause judged by its reaction: soft "
               "deadline_misses/stall -> hold (drives enabled; if the starved loop cannot send the master "
               "heartbeat for longer than the consumer timeout, the drives then quick-stop by themselves), "
               "or hard: the drives' consumer-heartbeat EMCY 0x8130 / heartbeat_lost first -> every drive "
               "quick-stopped; FAULT and a clean bus trace either way",
}


def _fmt_s(x) -> str:
    return "-" if x is None else f"{x:.3f} s"


def _load(results: Path) -> tuple[dict, dict, dict]:
    rows = {}
    for p in sorted(results.glob("*.json")):
        if p.name.startswith("_"):
            continue
        d = json.loads(p.read_text())
        rows[(d["fault"], d["phase"])] = d
    run = json.loads((results / "_run.json").read_text()) if (results / "_run.json").is_file() else {}
    trace = json.loads((results / "_trace.json").read_text()) if (results / "_trace.json").is_file() else {}
    return rows, run, trace


def _junit(path: Path) -> str:
    if not path.is_file():
        return ""
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
    n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
    t = sum(float(s.get("time", 0)) for s in suites)
    return (f"pytest in the guest: {n['tests']} tests, {n['failures']} failed, {n['errors']} errors, "
            f"{n['skipped']} skipped, {t:.0f} s")


def render(results: Path, wall_s: float | None = None, junit: Path | None = None) -> tuple[str, bool]:
    rows, run, trace = _load(results)
    out = ["# Fault matrix report", "",
           "Generated by `tools/fault_report` from `tests/hil/test_fault_matrix.py` (run through "
           "`tools/hil`: the daemon `cdpsd` and the simulated drives `cdps-drive-sim` in separate "
           "processes on a real kernel's vcan0). Do not edit by hand.", ""]
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(run["started"])) if run.get("started") else "?"
    out.append(f"- Run: {when}; kernel {run.get('kernel', '?')} "
               f"({'qemu guest, software emulation' if run.get('guest') else 'host'}); "
               f"control rate {run.get('rate_hz', '?')} Hz; scheduling allowance S = "
               f"{run.get('allowance_s', '?')} s; config `{run.get('config', '?')}`.")
    if run.get("daemon_startup_s") is not None:
        out.append(f"- Daemon start-up (imports + CANopen configuration of 4 drives): "
                   f"{run['daemon_startup_s']:.1f} s.")
    if wall_s is not None:
        out.append(f"- Wall time of the whole run (guest boot + pytest): {wall_s:.0f} s.")
    j = _junit(junit) if junit else ""
    if j:
        out.append(f"- {j}.")
    if trace:
        out.append(f"- Bus trace of the whole run: {trace.get('frames', '?')} frames recorded "
                   f"({trace.get('kernel_drops', '?')} dropped by the kernel), "
                   f"{trace.get('rpdo_frames', '?')} RPDO setpoints decoded, "
                   f"{trace.get('violation_count', '?')} outside the limits.")
    out += ["", "Detection time = the fault's cycle time in the daemon minus the injection time "
            "(one CLOCK_MONOTONIC for all processes), with the daemon's state at that moment. "
            "Bounds: T = cycle, S = scheduling allowance; formulas in the test's docstring and per "
            "row. Setpoints checked: every RPDO the daemon sent during the scenario, decoded from "
            "the bus trace (rest length in the workspace range, step per cycle, torque offset).", "",
            "| fault | phase | detection | bound | reaction (first code, class) | final state | "
            "back to READY | setpoints checked | pass |",
            "|---|---|---|---|---|---|---|---|---|"]
    all_pass = True
    for f in FAULTS:
        for ph in PHASES:
            d = rows.get((f, ph))
            if d is None:
                out.append(f"| {f} | {ph} | - | - | not run | - | - | - | **NOT RUN** |")
                all_pass = False
                continue
            ok = bool(d.get("passed"))
            all_pass &= ok
            det = _fmt_s(d.get("detection_s"))
            if d.get("state_at_fault"):
                det += f" (in {d['state_at_fault']})"
            if d.get("detection_s") is None and d.get("observed_s") is not None:
                det = f"none in {d['observed_s']:.1f} s"
            bound = _fmt_s(d.get("bound_s")) if d.get("bound_s") is not None else (
                "no fault expected" if d.get("bound_formula") == "no fault expected" else "-")
            if d.get("bound_formula") and d.get("bound_s") is not None:
                bound += f" ({d['bound_formula']})"
            if d.get("first_code"):
                reaction = f"{d['first_code']}, {d.get('fault_class', '?')} -> {d.get('reaction', '?')}"
            else:
                reaction = d.get("reaction", "-")
                extra = []
                if d.get("garbage_logged"):
                    extra.append(f">= {d['garbage_logged']['max_count']} garbage frames counted (daemon log)")
                if d.get("flood_rate_hz"):
                    extra.append(f"flood {d['flood_rate_hz']:.0f} frames/s")
                if d.get("move_result"):
                    extra.append(f"move {d['move_result']}")
                if d.get("disconnect"):
                    extra.append(d["disconnect"])
                if extra:
                    reaction += "; " + "; ".join(extra)
            if d.get("misses_total") is not None:
                reaction += f"; {d['misses_total']} misses counted"
            rec = d.get("recovered") or {}
            back = rec.get("state", "-")
            if rec.get("seconds") is not None:
                back += f" in {rec['seconds']:.1f} s"
            tr = d.get("trace") or {}
            sp = f"{tr.get('rpdo_frames', '-')} RPDO, {tr.get('violations', '-')} outside" if tr else "-"
            verdict = "pass" if ok else "**FAIL**"
            if not ok and d.get("error"):
                verdict += ": " + d["error"].splitlines()[0].replace("|", "/")[:160]
            out.append(f"| {f} | {ph} | {det} | {bound} | {reaction} | {d.get('final_state', '-')} | "
                       f"{back} | {sp} | {verdict} |")
    out += ["", "## Faults and the reaction asserted", "", "| fault | how it is injected | expected |",
            "|---|---|---|"]
    for f in FAULTS:
        out.append(f"| {f} | {WHAT[f]} | {EXPECTED[f]} |")
    notes = [(k, d["note"]) for k, d in sorted(rows.items()) if d.get("note")]
    if notes:
        out += ["", "## Notes", ""] + [f"- {k[0]} ({k[1]}): {n}" for k, n in notes]
    return "\n".join(out) + "\n", all_pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/fault_report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="store_true", help="run the matrix through tools/hil first")
    ap.add_argument("--results", default=str(ROOT / "out" / "fault-matrix" / "results"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "fault-report.md"))
    ap.add_argument("--wall-s", type=float, default=None,
                    help="without --run: the measured wall time (s) of the run being rendered")
    ap.add_argument("pytest_args", nargs="*", help="extra pytest args (after --)")
    a = ap.parse_args(argv)
    if a.wall_s is not None and (a.run or not a.wall_s > 0):
        ap.error("--wall-s takes a positive number of seconds, and only without --run (--run measures it)")
    results = Path(a.results)
    wall = a.wall_s
    rc = None
    if a.run:
        t0 = time.monotonic()
        rc = subprocess.call([str(ROOT / "tools" / "hil"), "--", "tests/hil/test_fault_matrix.py",
                              *a.pytest_args], cwd=ROOT)
        wall = time.monotonic() - t0
    if not results.is_dir():
        print(f"fault_report: no results in {results} (run with --run)", file=sys.stderr)
        return rc if rc else 1
    text, ok = render(results, wall, ROOT / "out" / "hil" / "junit.xml")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    print(f"fault_report: wrote {out}" + (f" (run {wall:.0f} s, tools/hil rc={rc})" if wall else ""))
    if rc is not None:
        return rc
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
