"""Layering: drivers/ (and the simulated plant in drivers/sim/) import nothing from controller/.

The simulated joint must stay independent of the controller's model it is there to check."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _controller_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    bad = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        bad += [f"{path.relative_to(ROOT)}:{node.lineno} imports {n}" for n in names
                if n == "controller" or n.startswith("controller.")]
    return bad


# A benchmark's composition root that loads the configuration (older than this test); it
# belongs under tools/. Nothing in drivers/sim/ is exempt.
EXEMPT = {"drivers/bench_can.py"}


def test_drivers_and_the_sim_import_nothing_from_the_controller():
    files = sorted((ROOT / "drivers").rglob("*.py"))
    assert any(f.parent.name == "sim" for f in files)
    bad = [b for f in files if str(f.relative_to(ROOT)) not in EXEMPT for b in _controller_imports(f)]
    assert bad == []


def test_the_checker_sees_an_import(tmp_path, monkeypatch):
    f = ROOT / "drivers" / "sim" / "_layering_probe.py"
    f.write_text("def f():\n    from controller.statics import solve_statics\n", encoding="utf-8")
    try:
        assert _controller_imports(f) == ["drivers/sim/_layering_probe.py:2 imports controller.statics"]
    finally:
        f.unlink()
