"""tools/bench_loop runs end to end in each layout of the simulated drives and reports what it
promises (figures per rate, each miss broken down, the host floor, the bus-budget refusal)."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
import bench_loop  # noqa: E402  (tools/bench_loop.py: a benchmark, not a library module)


@pytest.mark.parametrize("sim", ["process", "thread", "cycle"])
def test_bench_loop_reports_every_figure(sim, capsys):
    rc = bench_loop.main(["--seconds", "1.5", "--rates", "250", "--floor-seconds", "0.5",
                          "--no-rt", "--sim", sim])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "250 Hz (period 4000 us)" in out and "ERROR" not in out
    for row in ("compute (whole cycle)", "move validation slice", "controller + master", "wake lateness"):
        line = next(ln for ln in out.splitlines() if row in ln)
        assert re.search(r"median\s+[\d.]+ us\s+p99\s+[\d.]+ us\s+p99.9\s+[\d.]+ us\s+max\s+[\d.]+ us", line), line
    assert ("sim.poll" in out) == (sim == "cycle")
    m = re.search(r"cycles (\d+), moves (\d+)", out)
    assert m and int(m.group(1)) >= 300 and int(m.group(2)) >= 1, out
    assert re.search(r"deadline misses \d+ \([\d.]+ per 10 000 cycles\)", out)
    assert "host floor" in out and re.search(r"deadline misses \d+ in \d+ cycles", out)
    assert "beyond this host's floor" in out
    assert re.search(r"not explained by the host: \d+ \([\d.]+ per 10 000 cycles\)", out) or "witness" not in out
    assert "busy-wait 200 us before each deadline" in out


def test_bench_loop_busy_wait_override_and_its_bounds(capsys):
    rc = bench_loop.main(["--seconds", "1", "--rates", "250", "--floor-seconds", "0", "--no-rt",
                          "--busy-wait", "1.5ms", "--no-witness"])
    out = capsys.readouterr().out
    assert rc == 0 and "busy-wait 1500 us before each deadline" in out, out
    assert "witness" not in out
    assert bench_loop.main(["--busy-wait", "3ms"]) == 2
    assert bench_loop.main(["--busy-wait", "fast"]) == 2
    err = capsys.readouterr().err
    assert "shorter than the shortest period (1621 us)" in err and "a time with a unit" in err


def test_bench_loop_rate_refused_by_the_bus_budget_and_bad_arguments(capsys):
    assert bench_loop.main(["--seconds", "1", "--rates", "617", "--floor-seconds", "0", "--no-rt"]) == 0
    out = capsys.readouterr().out
    assert "refused at start by the bus budget" in out and "maximum 612 Hz" in out
    assert bench_loop.main(["--rates", "fast"]) == 2
    assert bench_loop.main(["--seconds", "0"]) == 2
    assert bench_loop.main(["--cpus", "x"]) == 2
    err = capsys.readouterr().err
    assert "--rates must be numbers" in err and "--cpus must be CPU numbers" in err
