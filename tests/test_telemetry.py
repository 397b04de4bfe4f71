"""Telemetry ring, CSV recording with units, post-mortem names."""

import math
import os

import pytest

from controller.runtime.telemetry import COLUMNS, Ring, postmortem_path, read_csv, write_csv


def fill(r, n, t0=0):
    for k in range(t0, t0 + n):
        x = float(k)
        r.put(x * 0.002, 1e-6 * k, 2e-5, 4, k % 7 == 0, (x, 0.0, 0.0, 0.05),
              None if k % 2 else (x, 0.1, 0.2, 0.05), (x,) * 4, (0.14,) * 4, (0.141,) * 4,
              (23.5,) * 4, (23.0 + k,) * 4, (0.235,) * 4, (0.23,) * 4)


def test_ring_wraps_and_snapshots_newest_rows_in_order():
    r = Ring(100)
    fill(r, 250)
    s = r.snapshot(50)
    t = list(s.column("t_s"))
    assert s.rows == 50 and t[0] == pytest.approx(200 * 0.002) and t[-1] == pytest.approx(249 * 0.002)
    assert all(b > a for a, b in zip(t, t[1:]))
    assert list(s.column("tension_meas_3_N"))[-1] == 23.0 + 249
    # bounded to 90 % of the ring, never more than written
    assert r.snapshot(1000).rows == 90
    assert Ring(10).snapshot(5).rows == 0
    r2 = Ring(10)
    fill(r2, 3)
    assert r2.snapshot(5).rows == 3
    # a past end
    s = r.snapshot(10, end=240)
    assert list(s.column("t_s"))[-1] == pytest.approx(239 * 0.002)
    mp = list(r.snapshot(2).column("measured_roll_rad"))
    assert math.isnan(mp[1]) and mp[0] == 248.0


def test_put_allocates_nothing_new():
    r = Ring(10)
    ids = [id(c) for c in r._cols]
    fill(r, 25)
    assert [id(c) for c in r._cols] == ids and all(len(c) == 10 for c in r._cols)


def test_csv_roundtrip_with_units(tmp_path):
    r = Ring(100)
    fill(r, 30)
    p = str(tmp_path / "sub" / "rec.csv")
    assert write_csv(p, r.snapshot(20), title="record", meta={"rate_hz": 500}) == 20
    meta, cols = read_csv(p)
    assert meta["rate_hz"] == "500"
    assert "t_s [s]" in meta["units"] and "tension_meas_1_N [N]" in meta["units"]
    assert "torque_ff_1_Nm [N*m]" in meta["units"] and "planned_lift_m [m]" in meta["units"]
    assert set(cols) == {n for n, _ in COLUMNS}
    assert len(cols["t_s"]) == 20 and cols["t_s"][0] == pytest.approx(10 * 0.002)
    assert cols["miss"][4] == 1.0 and cols["state"][0] == 4.0
    assert not os.path.exists(p + ".part")


def test_postmortem_path_unique_and_safe(tmp_path):
    a = postmortem_path(str(tmp_path), "tension_low", 1_800_000_000.123)
    b = postmortem_path(str(tmp_path), "bad/code x", 1_800_000_000.456)
    assert a != b and a.endswith("-tension_low.csv") and os.path.dirname(b) == str(tmp_path)
    assert "/" not in os.path.basename(b).replace(".csv", "")[:-10]


def test_set_timing_completes_the_newest_row_after_the_cycle():
    r = Ring(10)
    r.set_timing(1.0, True)                  # nothing written yet: no row to complete, no error
    fill(r, 12)
    r.set_timing(3.5e-4, True)
    s = r.snapshot(3)
    comp, miss = list(s.column("compute_s")), list(s.column("miss"))
    assert comp[-1] == 3.5e-4 and miss[-1] == 1.0
    assert comp[:2] == [2e-5, 2e-5]          # older rows keep what they had


def test_loop_records_compute_time_and_misses_in_the_ring():
    """The controller's CSV columns compute_s and miss carry each cycle's figures (they were
    written as 0 before the cycle's end was known)."""
    from sim_rig import sim_controller

    from controller.config import load_config
    with sim_controller(load_config(), "ringtiming") as (ctl, _sim, _m, _cfg):
        ctl.run_cycles(50)
        s = ctl.ring.snapshot(40)
        comp = list(s.column("compute_s"))
        _, comp_acct, _, _ = ctl.accounting()
        assert all(c > 0.0 for c in comp), comp
        n = ctl.cycle_count
        assert comp[-1] == comp_acct[(n - 1) % len(comp_acct)]
        assert set(s.column("miss")) <= {0.0, 1.0}
