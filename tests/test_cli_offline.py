"""cdpsctl ik / fk / workspace (offline): outputs, JSON keys, unit errors."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from controller.cli.offline import main


def run(capsys, *argv):
    try:
        rc = main(list(argv))
    except SystemExit as e:  # argparse errors
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_ik_json_keys_and_values(capsys):
    rc, out, _ = run(capsys, "ik", "--roll", "5deg", "--json")
    assert rc == 0
    d = json.loads(out)
    for k in ("lengths_m", "tensions_n", "lift_m", "roll_rad", "pitch_rad", "yaw_rad", "theta_m_rad",
              "theta_b_rad", "theta_r_rad", "spring_force_n", "feasible"):
        assert k in d
    assert d["roll_rad"] == pytest.approx(math.radians(5))
    assert d["theta_b_rad"] == pytest.approx(math.radians(5))
    assert d["theta_m_rad"] == pytest.approx(-math.pi / 2)
    assert d["feasible"] is True and len(d["tensions_n"]) == 4


def test_ik_drive_quantities_follow_the_drum_and_gear(capsys, raw_config, tmp_path):
    # Oracle: the drum/gear relations written out from the configuration, not the code's scale;
    # a gear ratio other than 1 and a zero length other than home tell gear from 1/gear.
    from controller.config import DEFAULT_CONFIG_PATH, load_config

    units = raw_config["drives"]["units"]
    units.update(gear_ratio=7, zero_length="120 mm", eds=str(DEFAULT_CONFIG_PATH.parent / units["eds"]))
    path = tmp_path / "geared.yaml"
    path.write_text(yaml.safe_dump(raw_config))
    cfg = load_config(path)
    rc, out, _ = run(capsys, "ik", "--roll", "6deg", "--pitch", "-4deg", "--json", "--config", str(path))
    d = json.loads(out)
    assert rc == 0
    for i, n in enumerate(cfg.drives.nodes):
        assert n.gear_ratio == 7
        L, T, ea = d["lengths_m"][i], d["tensions_n"][i], cfg.joint.cables[i].axial_rigidity_n
        rest = L * ea / (ea + T)
        assert d["rest_lengths_m"][i] == pytest.approx(rest, rel=1e-12)
        drum_turn_rad = (rest - 0.120) / n.drum_radius_m
        assert d["motor_angles_rad"][i] == pytest.approx(n.direction * 7 * drum_turn_rad, rel=1e-9)
        assert d["motor_torques_nm"][i] == pytest.approx(T * n.drum_radius_m / 7, rel=1e-12)


def test_ik_reports_the_workspace_box_of_the_interlocks(capsys, cfg):
    rc, out, _ = run(capsys, "ik", "--yaw", f"{math.degrees(cfg.limits.yaw_max_rad) + 1:g}deg", "--json")
    d = json.loads(out)
    assert rc == 1 and not d["feasible"] and any("limits.yaw max" in r for r in d["reasons"])


def test_ik_table_is_readable(capsys):
    rc, out, _ = run(capsys, "ik")
    assert rc == 0
    assert "23.500" in out and "144.748" in out and "FEASIBLE" in out


@pytest.mark.parametrize("units", ["-3 deg", "-3deg", "0.1rad"])
def test_ik_accepts_units(capsys, units):
    rc, out, _ = run(capsys, "ik", "--pitch", units, "--json")
    assert rc == 0 and json.loads(out)["feasible"]


@pytest.mark.parametrize("arg", ["5", "5 furlong", "5mm"])
def test_ik_unit_errors(capsys, arg):
    rc, out, err = run(capsys, "ik", "--roll", arg)
    assert rc == 2 and out == ""
    assert "--roll" in err and "deg" in err and "rad" in err


def test_ik_lift_and_payload_units(capsys):
    rc, out, _ = run(capsys, "ik", "--lift", "45mm", "--payload", "0.5kg", "--json")
    d = json.loads(out)
    assert rc == 0 and d["lift_m"] == pytest.approx(0.045) and d["payload_kg"] == 0.5
    rc, _, err = run(capsys, "ik", "--payload", "0.5N")
    assert rc == 2 and "kg" in err


def test_ik_auto_lift_keeps_pretension(capsys):
    rc, out, _ = run(capsys, "ik", "--roll", "8deg", "--pitch", "-5deg", "--auto-lift", "--json")
    d = json.loads(out)
    assert rc == 0 and min(d["tensions_n"]) == pytest.approx(23.5, abs=1e-6)


def test_ik_out_of_workspace_names_limit(capsys):
    rc, out, _ = run(capsys, "ik", "--roll", "40deg", "--json")
    d = json.loads(out)
    assert rc == 1 and not d["feasible"] and any("max_tilt" in r for r in d["reasons"])


def test_fk_round_trip(capsys):
    rc, out, _ = run(capsys, "ik", "--roll", "4deg", "--pitch", "2deg", "--yaw", "10deg", "--json")
    L = json.loads(out)["lengths_m"]
    rc, out, _ = run(capsys, "fk", "--lengths", ",".join(f"{x * 1e3:.12f}mm" for x in L), "--json")
    d = json.loads(out)
    assert rc == 0
    assert d["roll_rad"] == pytest.approx(math.radians(4), abs=1e-9)
    assert d["yaw_rad"] == pytest.approx(math.radians(10), abs=1e-9)


def test_fk_home(capsys):
    rc, out, _ = run(capsys, "fk", "--lengths", "144.748mm,144.748mm,144.748mm,144.748mm", "--json")
    d = json.loads(out)
    assert rc == 0 and d["lift_m"] == pytest.approx(0.05, abs=1e-5) and abs(d["roll_rad"]) < 1e-9


@pytest.mark.parametrize("arg,msg", [("144mm,144mm,144mm", "four"), ("144mm,144,144mm,144mm", "cable 2"),
                                     ("144mm,-1mm,144mm,144mm", "cable 2")])
def test_fk_bad_lengths(capsys, arg, msg):
    rc, _, err = run(capsys, "fk", "--lengths", arg)
    assert rc == 2 and msg in err


def test_fk_inconsistent(capsys):
    rc, out, _ = run(capsys, "fk", "--lengths", "300mm,50mm,144mm,144mm", "--json")
    assert rc == 1 and "inconsistent" in json.loads(out)["error"]["message"]


def test_workspace_plot(capsys, tmp_path):
    png = tmp_path / "ws.png"
    rc, out, _ = run(capsys, "workspace", "--auto-lift", "--grid", "11", "--plot", str(png), "--json")
    d = json.loads(out)
    assert rc == 0 and png.stat().st_size > 10_000
    assert 0.3 < d["feasible_fraction"] < 0.8  # the tilt circle inside the square grid
