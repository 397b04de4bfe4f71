"""tools/soak: a short run produces a sane report (no timing asserted), and a fault during the
run makes it exit non-zero with the fault in the table."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOAK = ROOT / "tools" / "soak"


def run(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([str(SOAK), *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def test_short_soak_reports_cycles_misses_rss_and_drift(tmp_path):
    # --miss-limit: the tool's report is under test here, not the CI host's scheduling
    p = run("--minutes", "0.2", "--seed", "11", "--json", "--out", str(tmp_path / "soak"), "--miss-limit", "1000")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    r = json.loads(p.stdout)
    assert r == json.loads((tmp_path / "soak" / "report.json").read_text())
    assert r["failed"] == [] and r["faults"] == [] and r["daemon_exit"] == 0
    assert r["cycles"] > 1000 and r["rate_hz"] == 500.0
    assert 0 <= r["misses_total"] <= r["cycles"]
    assert math.isclose(r["misses_per_10k"], r["misses_total"] / r["cycles"] * 1e4)
    assert r["moves_accepted"] >= 2 and r["arrived"] + r["stopped"] >= 1
    assert r["elapsed_s"] >= 12.0                      # ran for the requested 0.2 min (+ homing)
    rss = r["rss_mb"]
    assert 10 < rss["start"] < 4096 and 10 < rss["end"] < 4096
    assert rss["growth_after_warmup"] is not None and rss["growth_after_warmup"] < rss["bound_growth"]
    assert rss["samples"] >= 3
    d = r["drift"]
    assert d is not None and abs(d["roll_deg"]) < 0.05 and abs(d["pitch_deg"]) < 0.05 and abs(d["yaw_deg"]) < 0.05
    assert abs(d["lift_mm"]) < 0.1 and d["tension_max_dev_n"] < 2.0 and len(d["tensions_n"]) == 4
    assert (tmp_path / "soak" / "cdpsd.log").exists()


def test_a_fault_during_the_soak_exits_non_zero_and_is_reported(tmp_path):
    p = run("--minutes", "0.1", "--seed", "3", "--inject", "emcy:2", "--inject-at", "0.2", "--stop-on-fault",
            "--out", str(tmp_path / "soak"), "--miss-limit", "1000")
    assert p.returncode == 1, p.stdout[-3000:] + p.stderr[-3000:]
    assert "FAIL" in p.stdout and "emcy" in p.stdout
    for row in ("cycles run", "deadline misses", "faults", "RSS growth after warm-up", "end-pose drift"):
        assert row in p.stdout, row
    r = json.loads((tmp_path / "soak" / "report.json").read_text())
    assert r["faults"] and r["faults"][0]["code"] == "emcy" and r["faults"][0]["drive"] == 2
    assert r["daemon_exit"] == 0                       # the daemon itself shut down cleanly


def test_bad_arguments_are_refused_with_the_option_named():
    p = run("--minutes", "-1")
    assert p.returncode == 2 and "--minutes" in p.stderr
    p = run("--minutes", "1", "--rate", "0")
    assert p.returncode == 2 and "--rate" in p.stderr
