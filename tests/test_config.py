"""Configuration: the default file is docs/model.md's prototype; every bad value is named."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import yaml

from controller.config import ConfigError, load_config


def test_default_is_the_model_md_prototype(cfg):
    j, lim = cfg.joint, cfg.limits
    assert (j.p_m, j.q_m, j.d1_m, j.home_lift_m) == pytest.approx((0.074, 0.074, 0.05, 0.05))
    assert j.pretension_n == 23.5
    assert j.spring_rate_n_per_m == pytest.approx(2000.0)
    assert j.platform_mass_kg == 0.5 and j.payload.mass_kg == 0.0
    assert j.gravity_m_s2 == pytest.approx((0, 0, -9.81))
    assert j.free_length_solved and 0.1 < j.free_length_m < 0.2
    assert [(c.base_hole, c.platform_hole) for c in j.cables] == [
        ("P1", "Q2"), ("P1", "Q1"), ("P2", "Q2"), ("P2", "Q1")]
    for c in j.cables:
        assert c.drum_radius_m == pytest.approx(0.010)
        assert c.motor_torque_nm / c.drum_radius_m == pytest.approx(212.0)
    assert lim.tension_floor_n == 5.0
    assert (lim.lift_min_m, lim.lift_max_m) == pytest.approx((0.030, 0.070))
    assert lim.max_tilt_rad == pytest.approx(math.radians(18))


def _err(parse, tree) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        parse(tree)
    return e.value


def test_unknown_key(parse, raw_config):
    raw_config["joint"]["spring"]["colour"] = "red"
    e = _err(parse, raw_config)
    assert e.key == "joint.spring.colour" and "unknown" in str(e)


def test_unknown_top_level_key(parse, raw_config):
    raw_config["jiont"] = {}
    assert _err(parse, raw_config).key == "jiont"


def test_missing_key(parse, raw_config):
    del raw_config["joint"]["lower_shaft"]
    e = _err(parse, raw_config)
    assert e.key == "joint.lower_shaft" and "missing" in str(e)


def test_wrong_unit(parse, raw_config):
    raw_config["joint"]["base_hole_radius"] = "74 N"
    e = _err(parse, raw_config)
    assert e.key == "joint.base_hole_radius" and "74 N" in str(e) and "length" in str(e) and "mm" in str(e)


def test_bare_number_refused(parse, raw_config):
    raw_config["limits"]["tension_floor"] = 5
    e = _err(parse, raw_config)
    assert e.key == "limits.tension_floor" and "unit" in str(e)


@pytest.mark.parametrize("path,value", [
    (("joint", "spring", "rate"), "-2 N/mm"),
    (("joint", "spring", "rate"), "0 N/mm"),
    (("joint", "pretension"), "0 N"),
    (("joint", "lower_shaft"), "0 mm"),
    (("limits", "tension_floor"), "-1 N"),
])
def test_non_positive(parse, raw_config, path, value):
    node = raw_config
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    assert _err(parse, raw_config).key == ".".join(path)


def test_ceiling_below_floor(parse, raw_config):
    raw_config["limits"]["tension_ceiling"] = "4 N"
    e = _err(parse, raw_config)
    assert e.key == "limits.tension_ceiling" and "floor" in str(e)


def test_ceiling_above_motor(parse, raw_config):
    raw_config["limits"]["tension_ceiling"] = "250 N"
    e = _err(parse, raw_config)
    assert e.key == "limits.tension_ceiling"


def test_pretension_unreachable_in_lift_range(parse, raw_config):
    raw_config["joint"]["spring"]["free_length"] = "101 mm"  # barely compressed spring
    e = _err(parse, raw_config)
    assert e.key == "joint.spring.free_length" and "unreachable" in str(e) and "lift" in str(e)


def test_explicit_free_length_consistent(parse, cfg, raw_config):
    raw_config["joint"]["spring"]["free_length"] = f"{cfg.joint.free_length_m * 1e3:.9f} mm"
    c = parse(raw_config)
    assert not c.joint.free_length_solved
    assert c.joint.free_length_m == pytest.approx(cfg.joint.free_length_m, abs=1e-9)
    raw_config["joint"]["spring"]["free_length"] = f"{cfg.joint.free_length_m * 1e3 + 3:.6f} mm"
    e = _err(parse, raw_config)
    assert e.key == "joint.spring.free_length" and "home_lift" in str(e)


@pytest.mark.parametrize("key", ["base_hole_radius", "platform_hole_radius"])
def test_coincident_holes(parse, raw_config, key):
    raw_config["joint"][key] = "0 mm"
    e = _err(parse, raw_config)
    assert e.key == f"joint.{key}" and "coincide" in str(e)


def test_duplicate_cable_topology(parse, raw_config):
    raw_config["cables"][1]["platform_hole"] = "Q2"
    e = _err(parse, raw_config)
    assert "base_hole" in e.key and "exactly once" in str(e)


def test_bad_hole_name(parse, raw_config):
    raw_config["cables"][0]["base_hole"] = "P3"
    e = _err(parse, raw_config)
    assert e.key == "cables[0].base_hole" and "P1" in str(e)


def test_gravity_shape(parse, raw_config):
    raw_config["joint"]["gravity"] = ["0 m/s^2", "-9.81 m/s^2"]
    assert _err(parse, raw_config).key == "joint.gravity"


def test_home_lift_outside_range(parse, raw_config):
    raw_config["joint"]["home_lift"] = "80 mm"
    assert _err(parse, raw_config).key == "joint.home_lift"


def test_load_config_file_errors(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("joint: [unclosed")
    with pytest.raises(ConfigError, match="valid YAML"):
        load_config(p)
    with pytest.raises(ConfigError, match="readable"):
        load_config(tmp_path / "missing.yaml")


def test_cli_bad_config_exits_nonzero(tmp_path, raw_config):
    raw_config["joint"]["base_hole_radius"] = "74 N"
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw_config))
    # the EDS path is relative to the config file: point it back at the shipped one
    r = subprocess.run([sys.executable, "-m", "controller.cli.offline", "ik", "--config", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "joint.base_hole_radius" in r.stderr and "Traceback" not in r.stderr


def test_cpu_wakeup_latency(parse, raw_config, cfg):
    assert cfg.control.realtime.cpu_wakeup_latency_s == 0.0
    raw_config["control"]["realtime"]["cpu_wakeup_latency"] = "off"
    assert parse(raw_config).control.realtime.cpu_wakeup_latency_s is None
    raw_config["control"]["realtime"]["cpu_wakeup_latency"] = "50 us"
    assert parse(raw_config).control.realtime.cpu_wakeup_latency_s == pytest.approx(50e-6)
    for bad in ("-1 us", "20 ms", "fast", 5):
        raw_config["control"]["realtime"]["cpu_wakeup_latency"] = bad
        e = _err(parse, raw_config)
        assert e.key == "control.realtime.cpu_wakeup_latency" and "or off" in e.expected, (bad, e)


def test_keys_added_this_round_are_optional_with_their_declared_defaults(parse, raw_config):
    """A configuration written before interlocks.tension_samples, bus.trace_keep/trace_max_size and
    telemetry.postmortem_keep existed loads with the declared defaults (a slots dataclass has no
    class attribute holding them: before, the loader put the slot's descriptor there)."""
    for sec, k in (("interlocks", "tension_samples"), ("bus", "trace_keep"), ("bus", "trace_max_size"),
                   ("telemetry", "postmortem_keep")):
        raw_config[sec].pop(k, None)
    c = parse(raw_config)
    assert c.interlocks.tension_samples == 3 and isinstance(c.interlocks.tension_samples, int)
    assert isinstance(c.bus.trace_keep, int) and c.bus.trace_keep >= 1
    assert c.bus.trace_max_bytes > 0
    assert isinstance(c.telemetry.postmortem_keep, int) and c.telemetry.postmortem_keep >= 1
