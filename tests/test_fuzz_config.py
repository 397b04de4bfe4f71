"""Property-based: random config files either load or raise ConfigError naming a key;
never another exception (issue 5, 'random config files')."""

from __future__ import annotations

import copy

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
