"""The wheel works outside the checkout: built for real, installed into a fresh venv (pip's
cache is reused; about a minute), then `cdpsctl ik`, `cdpsd --check-config` and a `cdpsd --sim`
start/status/SIGTERM run there with the working directory outside the checkout."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ("joint.yaml", "drive_cia402.eds", "insulation.yaml", "cdpsd@.service", "cdps-sysusers.conf",
        "99-cdps-cpu-latency.rules")


def _env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "CDPS_CONFIG", "CDPS_SOCKET", "VIRTUAL_ENV", "PYTHONHOME")}
    env["STATE_DIRECTORY"] = str(tmp / "state")
    env["XDG_RUNTIME_DIR"] = str(tmp / "run")
    (tmp / "run").mkdir(mode=0o700, exist_ok=True)
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    env = _env(tmp)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w", str(tmp / "dist"),
                            str(ROOT)], capture_output=True, text=True, timeout=600, env=env, cwd=tmp)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    wheels = list((tmp / "dist").glob("cdps_joint-*.whl"))
    assert len(wheels) == 1
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    pip = subprocess.run([str(venv / "bin/python"), "-m", "pip", "install", "-q", str(wheels[0])],
                         capture_output=True, text=True, timeout=900, env=env, cwd=tmp)
    assert pip.returncode == 0, pip.stdout[-3000:] + pip.stderr[-3000:]
    work = tmp / "elsewhere"
    work.mkdir()
    return {"wheel": wheels[0], "build_log": build.stdout + build.stderr, "bin": venv / "bin",
            "env": env, "cwd": work, "tmp": tmp}


def _run(inst, *cmd, timeout=120):
    return subprocess.run([str(inst["bin"] / cmd[0]), *cmd[1:]], capture_output=True, text=True,
                          timeout=timeout, env=inst["env"], cwd=inst["cwd"])


def test_wheel_carries_the_package_data(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for n in DATA:
        assert f"controller/data/{n}" in names, n
    with zipfile.ZipFile(installed["wheel"]) as z:
        assert z.read("controller/data/joint.yaml") == (ROOT / "config/joint.yaml").read_bytes()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: Apache-2.0" in meta


def test_build_has_no_license_deprecation_warning(installed):
    log = installed["build_log"]
    assert "running bdist_wheel" in log or "Building wheel" in log     # the verbose log was captured
    assert "SetuptoolsDeprecationWarning" not in log
    assert "License classifiers are deprecated" not in log and "project.license` as a TOML table" not in log


def test_installed_code_is_not_the_checkout(installed):
    r = _run(installed, "python", "-c", "import controller, controller.config as c; print(controller.__file__); "
             "print(c.DEFAULT_CONFIG_PATH)")
    assert r.returncode == 0, r.stderr
    pkg, default = r.stdout.split()
    assert str(ROOT) not in pkg and "site-packages" in pkg
    assert default.endswith("site-packages/controller/data/joint.yaml")


def test_cdpsctl_ik_outside_the_checkout(installed):
    r = _run(installed, "cdpsctl", "ik", "--roll", "5deg", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert "Traceback" not in r.stderr
    assert json.dumps(out).count("tension") >= 1
    v = _run(installed, "cdpsctl", "--version")
    assert v.returncode == 0 and v.stdout.startswith("cdpsctl (cdps-joint) 0.1.0")


def test_check_config_packaged_default(installed):
    r = _run(installed, "cdpsd", "--check-config")
    assert r.returncode == 0, r.stderr
    assert "site-packages/controller/data/joint.yaml (packaged default)" in r.stdout
    # written files go to the state directory, never into site-packages
    assert f"telemetry.postmortem_dir = {installed['tmp'] / 'state' / 'postmortem'}" in r.stdout
    assert "drive_cia402.eds" in r.stdout


def test_cdpsd_sim_start_status_sigterm(installed):
    sock = installed["tmp"] / "run" / "w.sock"
    p = subprocess.Popen([str(installed["bin"] / "cdpsd"), "--sim", "--socket", str(sock)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=installed["env"], cwd=installed["cwd"])
    try:
        state = None
        end = time.monotonic() + 60
        while time.monotonic() < end and state != "DISABLED":
            assert p.poll() is None, p.stdout.read()
            r = subprocess.run([str(installed["bin"] / "cdpsctl"), "status", "--json"],
                               capture_output=True, text=True, timeout=30, cwd=installed["cwd"],
                               env=dict(installed["env"], CDPS_SOCKET=str(sock)))
            if r.returncode == 0:
                state = json.loads(r.stdout)["state"]
            time.sleep(0.3)
        assert state == "DISABLED"
        p.send_signal(signal.SIGTERM)
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, out
    assert "(packaged default)" in out and "Traceback" not in out
