"""One-way layers: the import graph of controller/, drivers/ and tools/insulation has no cycle
and no edge the layering rule below does not allow.

Every import counts, wherever it is written: module level, inside a function, under
``if TYPE_CHECKING:``; relative imports are resolved. Only imports of the project's own
packages (controller, drivers, insulation) are edges; the standard library and third-party
packages are not. tests/ and tools/*.py (benchmarks, reports) are not walked.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Package name -> directory (tools/insulation is installed as the package `insulation`).
PACKAGES = {"controller": ROOT / "controller", "drivers": ROOT / "drivers",
            "insulation": ROOT / "tools" / "insulation"}

# ------------------------------------------------------------------------------ the rule
# For each layer (a module-name prefix; the longest matching prefix decides), the module-name
# prefixes it may import. Imports inside one's own layer are always allowed. A prefix matches
# the module itself and everything below it ("controller.model" matches controller.model.statics).
ALLOWED: dict[str, tuple[str, ...]] = {
    # The CAN side: nothing from controller/ (configuration arrives as plain arguments or the
    # drivers' own dataclasses, drivers.settings); never the simulator.
    "drivers": (),
    # The simulated drives: the CAN side's codecs and buses, nothing from controller/ ...
    "drivers.sim": ("drivers",),
    # ... except its composition root, which reads the one configuration file.
    "drivers.sim.cli": ("drivers", "controller.config", "controller.config_paths", "controller.version"),
    # Pure physics: kinematics, statics, linear algebra, the joint's physical types. No config, no I/O.
    "controller.model": (),
    "controller.units": (),
    # Leaves at the edges: the package version, where the configuration file is, the YAML reader.
    "controller.version": (),
    "controller.config_paths": (),
    "controller.config_yaml": (),
    "controller.config_reader": ("controller.config_paths", "controller.config_types", "controller.units"),
    # The configuration's frozen dataclasses: physical types come from the physics.
    "controller.config_types": ("controller.model", "controller.units"),
    # YAML -> config_types, and the builders from a config to the model and to the drivers' settings.
    "controller.config": ("controller.config_types", "controller.model", "controller.units",
                          "controller.config_paths", "controller.config_yaml", "controller.model_build",
                          "controller.config_homing", "controller.config_reader",
                          "drivers.pdo", "drivers.settings",
                          # the ROS bridge owns its naming rules (namespace, endpoints); the loader applies them
                          "controller.service.ros.config", "controller.service.ros.keys"),
    # The joint model from the configuration (the load-time glue to the physics).
    "controller.model_build": ("controller.config_types", "controller.model"),
    # cdpsd --check-config: the configuration resolved, with derived values and the bus budget.
    "controller.check_config": ("controller.config", "controller.config_types", "controller.model",
                                "controller.units", "drivers.busload"),
    # Pure decisions: states, trajectories, interlocks, workspace; on the physics and plain config data.
    "controller.control": ("controller.model", "controller.units", "controller.config_types"),
    # The loop thread's shell: decisions, physics, configuration, and the drives through the
    # DriveSet interface (drivers.base) and the CAN side's plain codecs; never a concrete drive set.
    "controller.runtime": ("controller.control", "controller.model", "controller.units", "controller.config",
                           "controller.config_types", "drivers.base", "drivers.busload", "drivers.pdo", "drivers.retention",
                           "controller.homing_file"),
    # The API, server, dispatcher and client: the wire protocol; no loop, no drivers.
    "controller.service": ("controller.control", "controller.model", "controller.units", "controller.config",
                           "controller.config_types", "controller.runtime", "controller.version"),
    # The command line: offline (model, workspace) and online (through the service's client).
    "controller.cli": ("controller.service", "controller.control", "controller.model", "controller.units",
                       "controller.config", "controller.config_types", "controller.runtime.telemetry",
                       "drivers.pdo", "controller.version", "controller.calibration_file"),
    # The composition root: the only module that names a concrete drive set (drivers.cia402, drivers.sim).
    "controller.daemon": ("controller", "drivers"),
    # Its helper for the simulator's truth: the configuration read as the simulator's own Truth.
    "controller.sim_truth": ("controller.config", "controller.config_types", "drivers.sim.truth"),
    # The calibration file: read, checked against the configuration's identity, applied to it.
    "controller.calibration_file": ("controller.config", "controller.config_types", "controller.model"),
    # The homing section of the configuration.
    "controller.config_homing": ("controller.config_types",),
    # The homing file: the drives' zeros and identities in the state directory (runtime.homing_ops).
    "controller.homing_file": (),
    # The insulation (CSM) tool: its own package and the unit parser.
    "insulation": ("controller.units", "controller.version", "controller.config_paths"),
}

# Edges that break the rule today and have an issue that removes them. The test fails when one
# of them no longer exists, so that the list is emptied as the work lands.
PENDING: set[tuple[str, str]] = set()


# ------------------------------------------------------------------------------ the checker
def module_files(packages: dict[str, Path]) -> dict[str, Path]:
    """Module name -> file for every .py under each package directory."""
    mods: dict[str, Path] = {}
    for pkg, root in packages.items():
        for f in sorted(root.rglob("*.py")):
            rel = f.relative_to(root).with_suffix("")
            parts = [pkg, *rel.parts]
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = f
    return mods


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module an imported name refers to (itself or its nearest known parent)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules imported anywhere in one file (``from pkg import mod`` names the module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [f"{prefix}.{a.name}" for a in node.names] + [prefix]
            # `from pkg import name`: an edge to pkg.name when it is a module, else to pkg.
            sub = [n for n in names[:-1] if n in modules]
            names = sub if len(sub) == len(node.names) else sub + [prefix]
        else:
            continue
        for n in names:
            target = _resolve(n, modules)
            if target is not None and target != module:
                found.add(target)
    return found


def import_graph(packages: dict[str, Path]) -> dict[str, set[str]]:
    modules = module_files(packages)
    return {m: imports_of(m, f, modules) for m, f in modules.items()}


def _matches(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def layer_of(module: str, allowed: dict[str, tuple[str, ...]]) -> str | None:
    hits = [p for p in allowed if _matches(module, p)]
    return max(hits, key=len) if hits else None


def forbidden_edges(graph: dict[str, set[str]], allowed: dict[str, tuple[str, ...]]) -> set[tuple[str, str]]:
    """Edges whose importer has no layer, or whose target is neither in the importer's layer
    nor under one of the layer's allowed prefixes."""
    bad = set()
    for src, targets in graph.items():
        layer = layer_of(src, allowed)
        for dst in targets:
            if layer is None:
                bad.add((src, dst))
            elif not (_matches(dst, layer) and layer_of(dst, allowed) == layer) and \
                    not any(_matches(dst, p) for p in allowed[layer]):
                bad.add((src, dst))
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


# ------------------------------------------------------------------------------ the tests
GRAPH = import_graph(PACKAGES)


def test_the_walk_sees_the_project():
    # A checker that walks nothing passes everything: pin a few known modules and edges.
    assert "controller.model.statics" in GRAPH and "drivers.cia402" in GRAPH and "insulation.cli" in GRAPH
    assert "controller.model.kinematics" in GRAPH["controller.model.statics"]
    assert "drivers.pdo" in GRAPH["drivers.cia402"]          # relative import resolved
    assert "controller.units" in GRAPH["insulation.cli"]


def test_no_module_cycle():
    assert cycles(GRAPH) == []


def test_every_edge_is_allowed_by_the_layering_rule():
    bad = forbidden_edges(GRAPH, ALLOWED) - PENDING
    assert not bad, "imports the layering rule does not allow:\n" + "\n".join(
        f"  {a} -> {b}" for a, b in sorted(bad))


def test_pending_exceptions_still_exist():
    gone = {e for e in PENDING if e[1] not in GRAPH.get(e[0], set())}
    assert not gone, f"PENDING edges that no longer exist (remove them from PENDING): {sorted(gone)}"
    assert PENDING <= forbidden_edges(GRAPH, ALLOWED), "a PENDING edge the rule allows anyway"


def test_only_the_daemon_names_a_concrete_drive_set():
    users = {src for src, targets in GRAPH.items() if src.startswith("controller")
             for dst in targets if _matches(dst, "drivers.cia402") or _matches(dst, "drivers.sim")}
    assert users <= {"controller.daemon", "controller.sim_truth"}, users  # the root and its sim glue


# ------------------------------------------------------------------------------ the checker checked
def _tree(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    return {"pkg": tmp_path / "pkg"}


_RULE = {"pkg.low": (), "pkg.high": ("pkg.low",)}


def test_checker_finds_a_cycle_hidden_in_a_function(tmp_path):
    pkgs = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low/__init__.py": "",
        "pkg/low/a.py": "from . import b\n",
        "pkg/low/b.py": "def f():\n    from pkg.low.c import g\n    return g\n",
        "pkg/low/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..low import a\n",
        "pkg/high/__init__.py": "",
        "pkg/high/h.py": "import pkg.low.a\n",
    })
    g = import_graph(pkgs)
    assert g["pkg.low.a"] == {"pkg.low.b"} and g["pkg.low.b"] == {"pkg.low.c"}
    assert g["pkg.low.c"] == {"pkg.low.a"}
    assert cycles(g) == [["pkg.low.a", "pkg.low.b", "pkg.low.c"]]
    assert forbidden_edges(g, _RULE) == set()
    (tmp_path / "pkg/low/c.py").write_text("x = 1\n")
    assert cycles(import_graph(pkgs)) == []


def test_checker_finds_a_forbidden_edge(tmp_path):
    pkgs = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low/__init__.py": "",
        "pkg/low/a.py": "import math\n",
        "pkg/high/__init__.py": "",
        "pkg/high/h.py": "from pkg.low import a\n",
        "pkg/stray.py": "",
    })
    g = import_graph(pkgs)
    assert g["pkg.high.h"] == {"pkg.low.a"}
    assert forbidden_edges(g, _RULE) == set()
    (tmp_path / "pkg/low/a.py").write_text("def f():\n    from ..high.h import x\n    return x\n")
    (tmp_path / "pkg/stray.py").write_text("import pkg.low.a\n")
    g = import_graph(pkgs)
    # low -> high is against the rule; stray has no layer at all.
    assert forbidden_edges(g, _RULE) == {("pkg.low.a", "pkg.high.h"), ("pkg.stray", "pkg.low.a")}
    assert cycles(g) == [["pkg.high.h", "pkg.low.a"]]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


MAX_MODULE_LINES = 600      # one module, one responsibility: a longer one is doing two jobs


def test_no_module_over_the_line_limit():
    long = {str(p.relative_to(ROOT)): n for top in ("controller", "drivers")
            for p in (ROOT / top).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"
