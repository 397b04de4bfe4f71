"""README's Layout section names every module of controller/ and drivers/, and names none that
is gone (issue 10: "README's Layout section matches the tree"). The expected set is the file
tree itself, walked here; the README is read as text, not imported."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("controller", "drivers")
SKIP = {"__init__.py", "__main__.py"}


def _layout_block(readme: str) -> str:
    sec = readme[readme.index("\n## Layout"):]
    sec = sec[:sec.index("\n## ", 1)]
    start = sec.index("```\n") + 4
    return sec[start:sec.index("```", start)]


def _tree_modules() -> set[str]:
    return {p.name for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
            if p.name not in SKIP and "__pycache__" not in p.parts}


def _named(block: str) -> set[str]:
    return set(re.findall(r"\b(\w+\.py)\b", block))


def test_readme_layout_names_every_module_and_only_existing_ones() -> None:
    block = _layout_block((ROOT / "README.md").read_text())
    # tools/ and tests/ lines name scripts there (bench_ref.py, oracles.py, ...): only the
    # controller/ and drivers/ part of the block is compared with those packages
    pkg_part = block[:block.index("\nconfig/")]
    named, tree = _named(pkg_part), _tree_modules()
    assert not tree - named, f"modules missing from README's Layout: {sorted(tree - named)}"
    assert not named - tree, f"README's Layout names modules that do not exist: {sorted(named - tree)}"


def test_the_layout_check_fails_on_a_missing_and_on_a_stale_name() -> None:
    block = _layout_block((ROOT / "README.md").read_text())
    pkg_part = block[:block.index("\nconfig/")]
    tree = _tree_modules()
    assert _named(pkg_part) == tree
    dropped = pkg_part.replace("linalg4.py", "linalg.txt")
    assert tree - _named(dropped) == {"linalg4.py"}
    stale = pkg_part + "\n  gone_module.py  a module that was removed\n"
    assert _named(stale) - tree == {"gone_module.py"}
