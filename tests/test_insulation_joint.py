"""The joint's insulation check: trend with plate thickness, config errors, CLI and JSON."""

import json
import math

import numpy as np
import pytest
import yaml

from insulation import cli
from insulation.analysis import line_result, solve_joint, sweep
from insulation.config import DEFAULT_PATH, InsulationConfigError, load_insulation_config, parse_insulation_config


@pytest.fixture(scope="module")
def cfg():
    return load_insulation_config()


@pytest.fixture(scope="module")
def swept(cfg):
    return sweep(cfg)


def test_default_config_values(cfg):
    g = cfg.geometry
    assert g.platform_radius_m == pytest.approx(0.074)
    assert g.platform_separation_m == pytest.approx(0.100)
    assert cfg.sweep_thickness_m == pytest.approx((0.005, 0.010, 0.015))
    assert cfg.electrical.applied_voltage_v == pytest.approx(35e3)
    assert cfg.electrical.air_strength_rms_v_per_m == pytest.approx(2.1e6)
    assert cfg.evaluation.distance_m == pytest.approx(0.010)
    assert 3.0 < g.plate_eps_r < 6.0


def test_field_falls_with_plate_thickness(swept):
    results, _ = swept
    e = [r["max_field_v_per_m"] for r in results]
    assert e[0] > e[1] > e[2] > 0


def test_results_are_physical(swept, cfg):
    results, sols = swept
    for r, sol in zip(results, sols):
        # floating spring sits between ground and the energised platform
        assert 0.0 < r["spring_potential_rms_v"] < cfg.electrical.electrode_rms_v
        # the spring's net free charge is zero (relative to the upper platform's charge)
        q_up = abs(sol.conductor_charge_c("upper_platform"))
        assert abs(sol.conductor_charge_c("spring")) < 1e-6 * q_up
        # boundary conditions hold between contour points away from the singular corners
        acc = r["accuracy"]
        assert acc["conductor_potential_rel_away_from_corners"] < 2e-3
        assert acc["interface_potential_rel_away_from_corners"] < 2e-3
        # maximum is on the line, in air, and the verdict is consistent with the margin
        assert r["max_location_m"]["r"] == pytest.approx(0.084)
        assert (r["verdict"] == "pass") == (r["margin_v_per_m"] > 0)
        assert r["max_field_peak_v_per_m"] == pytest.approx(math.sqrt(2) * r["max_field_v_per_m"])


def test_line_field_converges_with_spacing(cfg):
    t = 0.010
    coarse = line_result(cfg, solve_joint(cfg, t), t)["max_field_v_per_m"]
    fine = line_result(cfg, solve_joint(cfg, t, spacing_m=cfg.solver.contour_spacing_m / 2), t)["max_field_v_per_m"]
    assert abs(coarse - fine) / fine < 5e-3


def test_voltage_meaning_scales_the_field(cfg):
    from dataclasses import replace
    t = 0.015
    base = line_result(cfg, solve_joint(cfg, t), t)["max_field_v_per_m"]
    cfg_ll = replace(cfg, electrical=replace(cfg.electrical, voltage_meaning="line_to_line_rms"))
    ll = line_result(cfg_ll, solve_joint(cfg_ll, t), t)
    assert ll["max_field_v_per_m"] == pytest.approx(base / math.sqrt(3), rel=1e-9)
    assert "line-to-line" in ll["voltage_interpretation"]


def _data():
    return yaml.safe_load(DEFAULT_PATH.read_text())


@pytest.mark.parametrize("section,key,value,needle", [
    ("geometry", "platform_radius", "74", "has no unit"),
    ("geometry", "platform_radius", "74 kV", "length"),
    ("geometry", "plate_thickness", "-5 mm", "> 0"),
    ("geometry", "platform_separation", "20 mm", "air between them"),
    ("geometry", "spring_mean_radius", "80 mm", "inside the plate radius"),
    ("materials", "plate_relative_permittivity", "4.2", "plain number"),
    ("materials", "plate_relative_permittivity", 0.5, "[1, 100]"),
    ("electrical", "applied_voltage", "35 kV/mm", "voltage"),
    ("electrical", "voltage_meaning", "avg", "rms, peak, line_to_line_rms"),
    ("electrical", "air_strength", "2.1 kV", "field"),
    ("evaluation", "line", "diagonal", "axial, radial"),
    ("evaluation", "points", 3, "[11, 20001]"),
    ("solver", "contour_spacing", "0 mm", "> 0"),
])
def test_config_errors_name_key_value_and_expectation(section, key, value, needle):
    data = _data()
    data[section][key] = value
    with pytest.raises(InsulationConfigError) as ei:
        parse_insulation_config(data)
    msg = str(ei.value)
    assert f"{section}.{key}" in msg or key in msg
    assert repr(value) in msg or str(value) in msg
    assert needle in msg


def test_config_unknown_and_missing_keys():
    data = _data()
    data["geometry"]["plate_radus"] = "74 mm"
    with pytest.raises(InsulationConfigError, match="geometry.plate_radus"):
        parse_insulation_config(data)
    data = _data()
    del data["electrical"]["applied_voltage"]
    with pytest.raises(InsulationConfigError, match="electrical.applied_voltage.*missing"):
        parse_insulation_config(data)
    data = _data()
    data["sweep"]["plate_thickness"] = ["5 mm", "60 mm"]
    with pytest.raises(InsulationConfigError, match=r"sweep.plate_thickness\[1\]"):
        parse_insulation_config(data)


def test_cli_json_sweep(capsys):
    rc = cli.main(["--json", "--thickness", "5mm", "--thickness", "15 mm"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [r["thickness_m"] for r in doc["results"]] == pytest.approx([0.005, 0.015])
    for r in doc["results"]:
        assert {"thickness_m", "max_field_v_per_m", "max_location_m", "voltage_interpretation"} <= r.keys()
        assert "profile" not in r
    assert "RMS" in doc["voltage_interpretation"]
    assert doc["results"][0]["max_field_v_per_m"] > doc["results"][1]["max_field_v_per_m"]


def test_cli_plot_writes_pngs(tmp_path, capsys):
    rc = cli.main(["run", "--thickness", "10mm", "--plot", str(tmp_path), "--line", "radial"])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["insulation_line.png", "insulation_map_10mm.png"]
    for p in tmp_path.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "radial line" in out


def test_cli_radial_line_excludes_metal(cfg):
    t = 0.010
    from dataclasses import replace
    c = replace(cfg, evaluation=replace(cfg.evaluation, line="radial"))
    r = line_result(c, solve_joint(c, t), t)
    prof = r["profile"]
    in_air = np.array(prof["in_air"])
    rr = np.array(prof["r_m"])
    assert not in_air[(rr > 0.0181) & (rr < 0.0219)].any()      # the spring wall is metal
    assert r["max_location_m"]["z"] == pytest.approx(0.05 - t - 0.01)


@pytest.mark.parametrize("argv,needle", [
    (["--thickness", "5"], "has no unit"),
    (["--thickness", "60 mm"], "air between them"),
    (["--distance", "-1 mm"], "--distance"),
    (["--config", "/nonexistent/ins.yaml"], "readable YAML"),
])
def test_cli_bad_input_exit_2(argv, needle, capsys):
    assert cli.main(argv) == 2
    assert needle in capsys.readouterr().err


def test_cli_validate_json(capsys):
    rc = cli.main(["validate", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["passed"] is True
    assert len({c["case"] for c in doc["cases"]}) >= 6
    for c in doc["cases"]:
        assert c["rel_error"] <= c["tolerance"]
        assert {"measured", "exact", "rel_error", "tolerance", "passed"} <= c.keys()


def test_cli_validate_fails_nonzero(monkeypatch, capsys):
    from insulation import validation
    bad = validation.Check("fake", "q", 2.0, 1.0, 1e-4)
    monkeypatch.setattr(validation, "CASES", (lambda: [bad],))
    assert cli.main(["validate"]) == 1
    assert "FAIL" in capsys.readouterr().out
