"""Frame codecs and the contract's unit conversions."""
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.pdo import EMCY, RPDO, TPDO, DriveScale, SetpointError


def scale(direction=1, gear=1.0):
    return DriveScale(node_id=2, direction=direction, counts_per_rev=65536, gear_ratio=gear,
                      drum_radius_m=0.010, zero_length_m=0.144748, rated_torque_nm=2.12)


def test_rpdo_layout_little_endian():
    assert RPDO.size == 8 and TPDO.size == 8 and EMCY.size == 8
    assert RPDO.pack(0x000F, -2, 111) == bytes([0x0F, 0, 0xFE, 0xFF, 0xFF, 0xFF, 111, 0])
    assert TPDO.unpack(bytes([0x37, 0x16, 1, 0, 0, 0, 0x9C, 0xFF])) == (0x1637, 1, -100)


def test_emcy_layout():
    code, reg, e603f, manu = EMCY.unpack(bytes([0x30, 0x81, 0x11, 0x30, 0x81, 0, 0, 0]))
    assert (code, reg, e603f) == (0x8130, 0x11, 0x8130)


def test_counts_one_drum_turn():
    s = scale()
    circumference = 2 * math.pi * 0.010
    assert s.counts_from_length(0.144748 + circumference) == 65536
    assert scale(direction=-1).counts_from_length(0.144748 + circumference) == -65536
    assert scale(gear=2.0).counts_from_length(0.144748 + circumference) == 131072
    assert s.counts_from_length(0.144748) == 0


@given(st.floats(min_value=0.05, max_value=0.4), st.sampled_from([1, -1]), st.sampled_from([1.0, 3.5]))
def test_length_round_trip_within_one_count(length, direction, gear):
    s = scale(direction, gear)
    back = s.length_from_counts(s.counts_from_length(length))
    assert abs(back - length) <= 0.5 / abs(s.counts_per_m) + 1e-15


def test_torque_permille_and_tension():
    s = scale()
    # 23.5 N on a 10 mm drum = 0.235 N*m = 110.85 per mille of 2.12 N*m
    assert s.torque_from_tension(23.5) == pytest.approx(0.235)
    assert s.rated_torque_mnm == 2120
    # CiA 402: the wire torque is positive toward increasing counts. With direction 1 increasing
    # counts pay cable out, the way a taut cable pulls: holding it is a negative motor torque.
    assert s.permille_from_torque(0.235) == -111
    assert s.tension_from_permille(-111) == pytest.approx(111 * 2.12 / 1000 / 0.010)
    assert s.torque_from_permille(-111) == pytest.approx(111 * 2.12 / 1000)
    # direction -1: increasing counts wind the cable in, holding it is a positive torque
    assert scale(direction=-1).permille_from_torque(0.235) == 111
    assert scale(direction=-1).tension_from_permille(111) == pytest.approx(111 * 2.12 / 1000 / 0.010)
    # the gear divides the motor torque
    assert scale(gear=2.0).torque_from_tension(23.5) == pytest.approx(0.1175)
    assert scale(gear=2.0).tension_from_permille(-1000) == pytest.approx(2.12 * 2 / 0.010)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e6])
def test_unencodable_setpoints_refused_with_node(bad):
    s = scale()
    with pytest.raises(SetpointError, match="node 2"):
        s.counts_from_length(bad)
    with pytest.raises(SetpointError, match="0x60B2"):
        s.permille_from_torque(bad if bad != 1e6 else 1e3)


def test_emcy_decoding_names_codes_and_register_bits():
    from drivers.emcy import decode_emcy, error_name
    assert error_name(0x8130) == "Life guard error or heartbeat error"
    assert error_name(0x8131).startswith("Life guard") and "class of 0x8131" in error_name(0x8131)
    assert error_name(0x4321).startswith("Temperature")
    assert error_name(0xA000) == "unknown error code"
    e = decode_emcy(1.5, bytes([0x10, 0x23, 0x03, 0x10, 0x23, 0xAA, 0xBB, 0xCC]))
    assert (e.error_code, e.error_register, e.drive_error_code) == (0x2310, 0x03, 0x2310)
    assert e.register_bits == ("generic", "current") and e.manufacturer == b"\xaa\xbb\xcc"
    assert "0x2310 Continuous over-current" in e.text() and "0x603F = 0x2310" in e.text()
    with pytest.raises(ValueError, match="8 data bytes"):
        decode_emcy(0.0, b"\x00\x00")
