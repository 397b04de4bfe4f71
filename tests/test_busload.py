"""Bus-load budget: worst-case stuffed frame sizes, cycle load, max rate and the guard."""
import pytest

from drivers.busload import (
    BusLoadError,
    background_bits_per_s,
    bus_load,
    check_cycle_rate,
    cycle_bits,
    frame_bits,
    max_cycle_rate_hz,
)


def test_frame_bits_known_sizes():
    assert frame_bits(8) == 135
    assert frame_bits(0) == 55
    assert frame_bits(1) == 65


@pytest.mark.parametrize("n", range(9))
def test_frame_bits_formula_matches_stuffing_count(n):
    stuffed = 34 + 8 * n                  # SOF..CRC
    worst_stuff = 1 + (stuffed - 5) // 4  # first after 5 bits, then every 4
    assert frame_bits(n) == stuffed + worst_stuff + 13
    assert frame_bits(n) > 47 + 8 * n     # always longer than the unstuffed frame


@pytest.mark.parametrize("bad", [-1, 9, 2.0, "8"])
def test_frame_bits_rejects_bad_length(bad):
    with pytest.raises(ValueError, match="0..8"):
        frame_bits(bad)


def test_cycle_and_max_rate_of_the_prototype():
    assert cycle_bits(4) == 55 + 8 * 135
    rate = max_cycle_rate_hz(1_000_000, 4, 0.70)
    assert 616 < rate < 618
    assert bus_load(rate, 1_000_000, 4) == pytest.approx(0.70)


def test_heartbeats_amortised():
    bg = background_bits_per_s(4, 0.05, 0.1)
    assert bg == pytest.approx(65 * (4 / 0.05 + 1 / 0.1))
    with_hb = max_cycle_rate_hz(1_000_000, 4, 0.70, drive_heartbeat_period_s=0.05,
                                master_heartbeat_period_s=0.1)
    assert with_hb == pytest.approx((700_000 - bg) / 1135)
    assert with_hb < max_cycle_rate_hz(1_000_000, 4, 0.70)


def test_guard_accepts_500_hz_and_refuses_1_khz_with_numbers():
    b = check_cycle_rate(500, 1_000_000, 4, 0.70)
    assert b.load == pytest.approx(500 * 1135 / 1e6)
    with pytest.raises(BusLoadError) as e:
        check_cycle_rate(1000, 1_000_000, 4, 0.70)
    msg = str(e.value)
    assert "113.5 %" in msg and "70 %" in msg and "617 Hz" in msg and "1000 Hz" in msg


def test_guard_refuses_at_lower_bitrate():
    with pytest.raises(BusLoadError, match="500 Hz"):
        check_cycle_rate(500, 500_000, 4, 0.70)


@pytest.mark.parametrize("ceiling", [0, -0.1, 1.5])
def test_bad_ceiling(ceiling):
    with pytest.raises(ValueError, match="ceiling"):
        max_cycle_rate_hz(1e6, 4, ceiling)
