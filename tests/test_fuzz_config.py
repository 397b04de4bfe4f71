"""Property-based: random config files either load or raise ConfigError naming a key;
never another exception (issue 5, 'random config files')."""

from __future__ import annotations

import copy
import re

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.config import DEFAULT_CONFIG_PATH, ConfigError, parse_config

BASE = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["74 mm", "-5 N", "0 mm", "1e308 m", "nan mm", "inf N", "2.0 N/mm", "18 deg",
                     "solve", "home", "virtual", "socketcan", "P1", "Q2", "5", "74 N", "1 Mbit/s",
                     "70 %", "500 Hz", "10 ms", "[1, 2]"]),
)
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                    st.dictionaries(st.text(max_size=8), c, max_size=4)),
                      max_leaves=8)


def _paths(tree, prefix=()):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


PATHS = list(_paths(BASE))


def _set(tree, path, value, delete=False):
    node = tree
    for k in path[:-1]:
        if not isinstance(node, (dict, list)):
            return  # an earlier edit replaced a parent by a scalar: this edit has no place
        node = node[k]
    if not isinstance(node, (dict, list)):
        return
    if delete:
        if isinstance(node, dict):
            del node[path[-1]]
        else:
            node.pop(path[-1])
    else:
        node[path[-1]] = value


def _check(tree):
    try:
        parse_config(tree, base_dir=DEFAULT_CONFIG_PATH.parent)
    except ConfigError as e:
        assert e.key and isinstance(e.key, str)
        assert e.expected
        assert str(e).startswith("config key '")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(PATHS), values, st.booleans()), min_size=1, max_size=3))
def test_mutated_default_config_loads_or_names_key(edits):
    tree = copy.deepcopy(BASE)
    for path, value, delete in edits:
        try:
            _set(tree, path, value, delete)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed or replaced the parent
    _check(tree)


@settings(max_examples=100, deadline=None)
@given(values)
def test_random_trees(tree):
    _check(tree)


def _dotted(path):
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else str(k))
    return out


def _leaf(tree, path):
    for k in path:
        tree = tree[k]
    return tree


# leaves of the default file that are a quantity with a unit ("74 mm", "2.0 N/mm", "70 %")
QUANTITY_PATHS = [p for p in PATHS if isinstance(_leaf(BASE, p), str)
                  and re.fullmatch(r"-?\d+(\.\d+)? ?[A-Za-z%/^*]+[A-Za-z0-9%/^*]*", _leaf(BASE, p))]


def _invalid_for(default: str):
    """Values no quantity key accepts: not a number, non-finite, a unit of another dimension,
    the wrong type."""
    unit = default.split()[-1] if " " in default else ""
    other = "5 kg" if unit != "kg" else "5 Hz"
    return st.sampled_from([f"nan {unit}", f"inf {unit}", f"-inf {unit}", f"abc {unit}", other,
                            "", None, [], {}, True])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(QUANTITY_PATHS).flatmap(lambda p: st.tuples(st.just(p), _invalid_for(_leaf(BASE, p)))))
def test_generated_invalid_values_are_refused_naming_the_key(case):
    """An invalid value at a quantity key must be refused (ConfigError naming that key), never
    loaded."""
    path, value = case
    tree = copy.deepcopy(BASE)
    _set(tree, path, value)
    try:
        parse_config(tree, base_dir=DEFAULT_CONFIG_PATH.parent)
    except ConfigError as e:
        assert str(e).startswith("config key '")
        assert str(path[-1]) in e.key or _dotted(path[:-1]) in e.key, (e.key, _dotted(path))
    else:
        raise AssertionError(f"{_dotted(path)} = {value!r} was accepted")


def test_quantity_paths_cover_the_file():
    assert len(QUANTITY_PATHS) >= 40, len(QUANTITY_PATHS)
    names = {_dotted(p) for p in QUANTITY_PATHS}
    assert {"joint.base_hole_radius", "cables[0].drum_radius", "control.rate", "bus.load_ceiling"} <= names, names
