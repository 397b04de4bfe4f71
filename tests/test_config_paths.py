"""Configuration lookup order, the packaged default, path resolution, per-drive overrides,
`--version` and `cdpsd --check-config`."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from controller import config_paths
from controller.config import DEFAULT_CONFIG_PATH, load_config, load_config_from, parse_config
from controller.service.api import PROTOCOL_VERSION

ROOT = Path(__file__).resolve().parent.parent
BASE = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())


def test_packaged_files_are_the_checkout_config():
    """controller/data carries config/ (the source of truth) byte for byte."""
    for name in ("joint.yaml", "drive_cia402.eds", "insulation.yaml", "cdpsd@.service",
                 "cdps-sysusers.conf", "99-cdps-cpu-latency.rules"):
        assert config_paths.packaged(name).read_bytes() == (ROOT / "config" / name).read_bytes(), name


def test_lookup_order(tmp_path):
    system = tmp_path / "etc-joint.yaml"
    envf = tmp_path / "env.yaml"
    packaged = config_paths.packaged("joint.yaml")
    f = config_paths.find_config
    assert f(None, env={}, system=system) == config_paths.ConfigSource(packaged, "packaged default")
    system.write_text("x")
    assert f(None, env={}, system=system).path == system
    assert f(None, env={"CDPS_CONFIG": str(envf)}, system=system) == config_paths.ConfigSource(envf, "$CDPS_CONFIG")
    got = f("rel.yaml", env={"CDPS_CONFIG": str(envf)}, system=system)
    assert got.origin == "--config" and got.path == Path("rel.yaml").absolute()
    assert f("", env={}, system=system).path == system  # an empty --config is no choice


def test_env_config_that_does_not_exist_is_an_error_not_a_fallthrough(tmp_path, monkeypatch):
    monkeypatch.setenv("CDPS_CONFIG", str(tmp_path / "nosuch.yaml"))
    with pytest.raises(Exception) as e:
        load_config_from(None)
    assert "nosuch.yaml" in str(e.value)


def test_load_config_from_records_origin(tmp_path, monkeypatch):
    monkeypatch.delenv("CDPS_CONFIG", raising=False)
    p = tmp_path / "j.yaml"
    p.write_text(DEFAULT_CONFIG_PATH.read_text().replace("eds: drive_cia402.eds",
                                                         f"eds: {config_paths.packaged('drive_cia402.eds')}"))
    monkeypatch.setenv("CDPS_CONFIG", str(p))
    c = load_config_from(None)
    assert (c.source, c.origin) == (str(p), "$CDPS_CONFIG")
    assert load_config_from(str(p)).origin == "--config"


@pytest.mark.parametrize("env,euid,want", [
    ({"STATE_DIRECTORY": "/var/lib/cdps:/var/lib/other"}, 1000, "/var/lib/cdps"),
    ({}, 0, "/var/lib/cdps"),
    ({"XDG_STATE_HOME": "/home/u/.st", "HOME": "/home/u"}, 1000, "/home/u/.st/cdps"),
    ({"HOME": "/home/u"}, 1000, "/home/u/.local/state/cdps"),
])
def test_state_dir(env, euid, want):
    assert config_paths.state_dir(env=env, euid=euid) == Path(want)


def test_paths_resolve_relative_to_the_config_file(tmp_path, monkeypatch):
    """bus.trace, telemetry.postmortem_dir and drives.units.eds: one rule (relative to the
    file, or absolute; default -> the state directory), whatever the working directory."""
    d = tmp_path / "etc"
    d.mkdir()
    (d / "my.eds").write_bytes(config_paths.packaged("drive_cia402.eds").read_bytes())
    tree = copy.deepcopy(BASE)
    tree["drives"]["units"]["eds"] = "my.eds"
    tree["bus"]["trace"] = "traces"
    tree["telemetry"]["postmortem_dir"] = "pm"
    (d / "j.yaml").write_text(yaml.safe_dump(tree))
    monkeypatch.chdir(tmp_path)
    c = load_config(d / "j.yaml")
    assert c.drives.nodes[0].eds_path == str(d / "my.eds")
    assert c.bus.trace_dir == str(d / "traces")
    assert c.telemetry.postmortem_dir == str(d / "pm")
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "state"))
    tree["bus"]["trace"] = "default"
    tree["telemetry"]["postmortem_dir"] = "default"
    (d / "j.yaml").write_text(yaml.safe_dump(tree))
    c = load_config(d / "j.yaml")
    assert c.bus.trace_dir == str(tmp_path / "state" / "trace")
    assert c.telemetry.postmortem_dir == str(tmp_path / "state" / "postmortem")


def test_default_config_writes_to_the_state_dir_not_next_to_itself(monkeypatch, tmp_path):
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path))
    c = load_config()
    assert c.telemetry.postmortem_dir == str(tmp_path / "postmortem")
    assert not c.telemetry.postmortem_dir.startswith(str(DEFAULT_CONFIG_PATH.resolve().parent.parent))


def test_per_drive_units_override(cfg):
    tree = copy.deepcopy(BASE)
    tree["drives"]["nodes"][2]["units"] = {"gear_ratio": 3, "counts_per_rev": 4096, "zero_length": "150 mm"}
    c = parse_config(tree, base_dir=DEFAULT_CONFIG_PATH.parent)
    n = c.drives.nodes
    assert (n[2].gear_ratio, n[2].counts_per_rev, n[2].zero_length_m) == (3.0, 4096, pytest.approx(0.150))
    assert n[2].rated_torque_nm == cfg.drives.nodes[2].rated_torque_nm      # not overridden: shared
    for i in (0, 1, 3):
        assert n[i] == cfg.drives.nodes[i]


def _run(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-c", "import sys; from controller.daemon import run; sys.exit(run(sys.argv[1:]))",
                           *args], capture_output=True, text=True, timeout=60, env=env, cwd=cwd)


def test_check_config_prints_resolved_and_exits_0():
    r = _run("--check-config")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "(packaged default)" in out or "$CDPS_CONFIG" in out or "/etc/cdps" in out
    assert "limits.max_tilt_rad = 18 deg" in out
    assert "spring free length l0 = 134.9" in out                     # derived, in mm
    assert "bus budget: load 57.3 % of 1 Mbit/s at 500 Hz" in out      # drivers.busload
    assert out.rstrip().endswith("configuration valid")


def test_check_config_refuses_with_key_and_exit_2(tmp_path):
    tree = copy.deepcopy(BASE)
    tree["limits"]["max_tilt"] = "60 deg"
    tree["drives"]["units"]["eds"] = str(config_paths.packaged("drive_cia402.eds"))
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(tree))
    r = _run("--check-config", str(p))
    assert r.returncode == 2
    assert "limits.max_tilt" in r.stderr and "Traceback" not in r.stderr


def test_check_config_reports_bus_budget_refusal(tmp_path):
    tree = copy.deepcopy(BASE)
    tree["control"]["rate"] = "2000 Hz"
    tree["drives"]["units"]["eds"] = str(config_paths.packaged("drive_cia402.eds"))
    p = tmp_path / "fast.yaml"
    p.write_text(yaml.safe_dump(tree))
    r = _run("--check-config", str(p))
    assert r.returncode == 2 and "control.rate" in r.stderr and "maximum 612 Hz" in r.stderr


@pytest.mark.parametrize("module,prog,protocol", [
    ("controller.daemon", "cdpsd", True), ("controller.cli.offline", "cdpsctl", True),
    ("drivers.sim.cli", "cdps-drive-sim", False), ("insulation.cli", "cdps-insulation", False)])
def test_version(module, prog, protocol):
    from importlib import metadata
    code = f"import sys; from {module} import main; sys.exit(main(['--version']))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"{prog} (cdps-joint) {metadata.version('cdps-joint')}")
    assert (f"API protocol {PROTOCOL_VERSION}" in r.stdout) == protocol
