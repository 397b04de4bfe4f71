"""The code base stays clean under ruff (rules and line length in pyproject.toml)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name("ruff")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ruff")
    if found:
        return [found]
    pytest.fail("ruff is not installed: pip install -e '.[test]' (it is in the test extras)")


def test_ruff_check_is_clean():
    r = subprocess.run([*_ruff(), "check", "--no-cache", "controller", "drivers", "tools", "tests"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_sees_a_violation(tmp_path):
    # The check above is only worth something if ruff, configured from pyproject.toml, reports.
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n")
    r = subprocess.run([*_ruff(), "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 1 and "F401" in r.stdout
