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
    # the witness runs whenever the host has a CPU the loop is not pinned to (default cpus [1])
    from controller.config import load_config
    if bench_loop._other_cpus(tuple(load_config().control.realtime.cpus)):
        assert re.search(r"of which \d+ while the witness on CPU \d+ was stalled too", out), out
        assert re.search(r"not explained by the host: \d+ \([\d.]+ per 10 000 cycles\)", out), out
    else:
        assert "witness" not in out, out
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


def test_bench_loop_json_figures_with_units_and_the_same_run_yardsticks(capsys):
    """--json: one line of figures per rate, keys named with their units, the reference loop,
    the host floor and the wake-up probe measured in the same run, CPU holding and moving."""
    import json
    rc = bench_loop.main(["--seconds", "1.5", "--rates", "250", "--floor-seconds", "0.5", "--no-rt",
                          "--no-witness", "--reference-seconds", "0.5", "--wake-seconds", "0.3",
                          "--hold-seconds", "0.3", "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    figs = json.loads(out.strip().splitlines()[-1])
    f = figs["250"]
    for key in ("compute_median_us", "compute_p99_us", "cycle_p99_us", "reference_median_us",
                "misses_per_10k", "host_floor_misses_per_10k", "cpu_percent_holding", "cpu_percent_moving",
                "wake_late_p999_us", "spin_covering_p999_us", "compute_median_per_reference"):
        assert isinstance(f[key], (int, float)) and f[key] >= 0, (key, f)
    assert f["reference_median_us"] > 0 and f["compute_median_us"] > 0
    assert abs(f["compute_median_per_reference"] - f["compute_median_us"] / f["reference_median_us"]) < 0.01
    assert 0 < f["cpu_percent_moving"] < 400
    assert 50 <= f["spin_covering_p999_us"] <= 1000     # p99.9 rounded up to 50 us, <= period / 4
    assert "reference loop" in out and "sleep wake-up, no spin" in out and "CPU of the controller" in out


def test_bench_loop_load_ceiling_argument(capsys):
    assert bench_loop.main(["--load-ceiling", "150%"]) == 2
    assert bench_loop.main(["--load-ceiling", "fast"]) == 2
    err = capsys.readouterr().err
    assert "--load-ceiling must be in (0, 100] %" in err and "a percentage" in err


def test_bench_cycle_profiles_every_phase(capsys):
    """tools/bench_cycle: each phase of the cycle timed, beside the reference, and the
    allocation check holding READY (no growth beyond the status snapshots it replaces)."""
    import json

    import bench_cycle
    assert bench_cycle.main(["--cycles", "200", "--alloc-cycles", "100", "--json"]) == 0
    out = capsys.readouterr().out
    figs = json.loads(out.strip().splitlines()[-1])
    for ph in ("read", "fk", "estimate", "interlocks", "commands_procedures", "plan", "map", "check", "send",
               "record", "validation", "cycle"):
        assert figs[f"{ph}_median_us"] >= 0 and figs[f"{ph}_p99_us"] >= figs[f"{ph}_median_us"], ph
    assert figs["fk_median_us"] > 0 and figs["map_median_us"] > 0 and figs["send_median_us"] > 0
    parts = sum(figs[f"{ph}_median_us"] for ph in ("fk", "map", "send"))
    assert parts < figs["cycle_median_us"] * 1.5
    assert figs["alloc_cycles"] == 100 and figs["alloc_cycle_peak_max_no_status_bytes"] < 8192
    assert bench_cycle.main(["--cycles", "5"]) == 2
    assert "--cycles and --alloc-cycles must be >= 10" in capsys.readouterr().err


def test_bench_cycle_profiles_the_real_time_loop(capsys):
    """tools/bench_cycle --loop-seconds: the same phases timed in the loop as bench_loop runs it
    (drives in their own process): every phase present, the frame I/O phases non-zero, the
    parts within the whole cycle; bad values refused."""
    import json

    import bench_cycle
    assert bench_cycle.main(["--cycles", "20", "--alloc-cycles", "10", "--loop-seconds", "1.5",
                             "--loop-rate", "250", "--loop-cpu", "--json"]) == 0
    out = capsys.readouterr().out
    assert "real-time loop at 250 Hz" in out and "thread CPU" in out
    figs = json.loads(out.strip().splitlines()[-1])
    for ph in ("read", "fk", "map", "send", "record", "cycle"):
        assert figs[f"loop_{ph}_p99_us"] >= figs[f"loop_{ph}_median_us"] > 0, ph
    parts = sum(figs[f"loop_{ph}_median_us"] for ph in ("read", "fk", "map", "send"))
    assert parts < figs["loop_cycle_median_us"] * 1.5
    assert bench_cycle.main(["--loop-seconds", "-1"]) == 2
    assert "--loop-seconds must be >= 0" in capsys.readouterr().err


def test_bench_loop_run_without_cycles_is_reported_not_a_traceback(monkeypatch, capsys):
    """A rate whose run faulted before its moves (no cycle measured): said, exit 1, no host
    floor or reference computed from an empty list."""
    def no_cycles(rate_hz, seconds, **kw):
        return {"rate_hz": rate_hz, "cycles": 0, "late": [], "comp": [], "work": [], "sim": [],
                "misses": 0, "miss_detail": [], "witness": None, "missing_tpdo": 0, "moves": 0, "refused": 0,
                "state": "FAULT", "faults": ["tpdo_timeout: drive 1 (cable 1) missed 25 consecutive TPDOs"],
                "realtime": "off", "busy_wait_s": 200e-6, "cpu_percent_holding": None,
                "cpu_percent_moving": 1.0, "tpdo_timeout_cycles": 25}
    monkeypatch.setattr(bench_loop, "bench_rate", no_cycles)
    assert bench_loop.main(["--seconds", "1", "--rates", "250", "--no-rt", "--json"]) == 1
    out = capsys.readouterr().out
    assert "no cycle measured" in out and "tpdo_timeout" in out
    assert '"error": "no cycle measured: tpdo_timeout' in out
