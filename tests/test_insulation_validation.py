"""CSM solver against analytic answers (issue 6 tolerances) and the kernels' coefficients."""

import math

import numpy as np
import pytest

from insulation import validation
from insulation.kernels import coefficients, line_coefficients, point_coefficients, ring_coefficients
from insulation.solver import Conductor, Medium, Problem, arc_edge, discretize, solve


@pytest.mark.parametrize("case", validation.CASES, ids=lambda c: c.__name__)
def test_analytic_case_within_tolerance(case):
    checks = case()
    assert checks
    for c in checks:
        assert c.tolerance in (validation.CAP_TOL, validation.FIELD_TOL)
        assert c.rel_error <= c.tolerance, (c.case, c.quantity, c.measured, c.exact, c.rel_error)


def test_tolerances_are_the_issue_targets():
    assert validation.CAP_TOL == 1e-4
    assert validation.FIELD_TOL == 5e-3


def test_too_shallow_charges_are_detected_as_inaccurate():
    # the check must be able to fail: assignment factor 0.7 is far too small
    checks = validation.coated_sphere(2e-3, 0.7)
    assert any(not c.passed for c in checks)


def _ring_by_quadrature(r, z, a, z0, n=40000):
    th = (np.arange(n) + 0.5) * 2 * np.pi / n
    x = r - a * np.cos(th)
    y = -a * np.sin(th)
    dz = z - z0
    d = np.sqrt(x**2 + y**2 + dz**2)
    return np.mean(1 / d), np.mean(x / d**3), np.mean(dz / d**3)


@pytest.mark.parametrize("pt", [(0.05, 0.02), (0.031, 0.011), (0.02, 0.01), (0.001, -0.04), (0.2, 0.3)])
def test_ring_coefficients_match_quadrature(pt):
    r, z = pt
    got = ring_coefficients(r, z, 0.03, 0.01)
    ref = _ring_by_quadrature(r, z, 0.03, 0.01)
    for g, e in zip(got, ref):
        assert g == pytest.approx(e, rel=1e-9, abs=1e-9 * abs(ref[0]) / 0.03)


def test_ring_on_axis_limits():
    a, z0, z = 0.03, 0.0, 0.04
    g, gr, gz = ring_coefficients(0.0, z, a, z0)
    s = math.hypot(a, z - z0)
    assert g == pytest.approx(1 / s, rel=1e-14)
    assert gr == 0.0
    assert gz == pytest.approx((z - z0) / s**3, rel=1e-14)
    # near-axis series branch is continuous with the full formula
    g1 = ring_coefficients(1e-5, z, a, z0)[1]
    g2 = ring_coefficients(1e-3, z, a, z0)[1]
    assert g1 == pytest.approx(g2 * 1e-2, rel=1e-3)


def test_field_is_minus_gradient_of_potential():
    h = 1e-7
    for fn, args in ((ring_coefficients, (0.03, 0.01)), (line_coefficients, (-0.01, 0.02)),
                     (point_coefficients, (0.01,))):
        r, z = 0.017, 0.043
        g, gr, gz = fn(r, z, *args)
        dr = -(fn(r + h, z, *args)[0] - fn(r - h, z, *args)[0]) / (2 * h)
        dzz = -(fn(r, z + h, *args)[0] - fn(r, z - h, *args)[0]) / (2 * h)
        assert gr == pytest.approx(dr, rel=1e-6)
        assert gz == pytest.approx(dzz, rel=1e-6)


def test_line_charge_on_axis_and_near_axis():
    z0, z1 = -0.01, 0.02
    g, gr, gz = line_coefficients(0.0, 0.05, z0, z1)
    assert g == pytest.approx(math.log(0.06 / 0.03) / 0.03, rel=1e-12)
    assert gr == 0.0
    assert gz == pytest.approx((1 / 0.03 - 1 / 0.06) / 0.03, rel=1e-12)
    # just off the axis extension: radial coefficient ~ r * (1/u0^2 - 1/u1^2)/(2 L), no cancellation
    r = 1e-9
    gr_small = line_coefficients(r, -0.05, z0, z1)[1]
    assert gr_small == pytest.approx(r * (1 / 0.04**2 - 1 / 0.07**2) / 2 / 0.03, rel=1e-6)


def test_image_plane_makes_the_plane_zero_potential():
    g, _, _ = coefficients(np.array([0.0, 0.02, 0.1]), np.zeros(3), np.array([0, 1, 2]),
                           np.array([0.03, 0.0, 0.0]), np.array([0.02, 0.05, 0.01]),
                           np.array([0.02, 0.05, 0.04]), ground_z=0.0)
    assert np.max(np.abs(g)) < 1e-12


def test_near_axis_charges_become_point_charges():
    p = Problem((Conductor("s", 1.0),), (Medium("air", 1.0),), (arc_edge("s", "air", 0.0, 0.05),))
    d = discretize(p, 2e-3, 2.0)
    from insulation.kernels import POINT, RING
    assert np.sum(d.kind == POINT) == 2          # one behind each pole
    assert np.all(d.qa[d.kind == RING] > 0)


def test_check_point_errors_are_reported_and_small_for_the_sphere():
    p = Problem((Conductor("s", 1000.0),), (Medium("air", 1.0),), (arc_edge("s", "air", 0.0, 0.05),))
    err = solve(p, 2e-3, 2.0).check_errors()
    assert 0 < err["conductor_potential_rel"] < 1e-5
    err_bad = solve(p, 2e-3, 1.0).check_errors()
    assert err_bad["conductor_potential_rel"] > 10 * err["conductor_potential_rel"]
