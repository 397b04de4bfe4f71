"""Per-node start-up keys of a drive: torque_polarity and sdo_writes (each verified by read-back at
start-up). The per-node units overrides (eds, counts_per_rev, ...) are config loading (issue 12)."""
from __future__ import annotations

import copy

import pytest
import yaml

from controller.config import DEFAULT_CONFIG_PATH, ConfigError, parse_config

BASE = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())


def parse(node_extra: dict, i: int = 1):
    data = copy.deepcopy(BASE)
    data["drives"]["nodes"][i].update(node_extra)
    return parse_config(data, base_dir=DEFAULT_CONFIG_PATH.parent)


def test_defaults_are_none():
    cfg = parse({})
    assert all(n.sdo_writes == () and n.torque_polarity is None for n in cfg.drives.nodes)


def test_node_extras_apply_to_that_node_only():
    cfg = parse({"torque_polarity": -1,
                 "sdo_writes": [{"index": 0x6085, "sub": 0, "value": 200000, "name": "quick-stop deceleration"},
                                {"index": 0x605A, "sub": 0, "value": 2, "name": "quick-stop option"}]})
    n1, n2 = cfg.drives.nodes[0], cfg.drives.nodes[1]
    assert n2.torque_polarity == -1
    assert n2.sdo_writes == ((0x6085, 0, 200000, "quick-stop deceleration"), (0x605A, 0, 2, "quick-stop option"))
    assert (n1.torque_polarity, n1.sdo_writes) == (None, ())


@pytest.mark.parametrize("extra, key", [
    ({"torque_polarity": 2}, "drives.nodes[1].torque_polarity"),
    ({"sdo_writes": {"index": 1}}, "drives.nodes[1].sdo_writes"),
    ({"sdo_writes": [{"index": 0x0FFF, "sub": 0, "value": 1, "name": "x"}]}, "drives.nodes[1].sdo_writes[0].index"),
    ({"sdo_writes": [{"index": 0x6085, "sub": 0, "value": 1}]}, "drives.nodes[1].sdo_writes[0].name"),
    ({"sdo_writes": [{"index": 0x6085, "sub": 0, "value": 1, "name": "q", "extra": 0}]},
     "drives.nodes[1].sdo_writes[0].extra"),
])
def test_bad_node_keys_name_the_key(extra, key):
    with pytest.raises(ConfigError) as ei:
        parse(extra)
    assert key in str(ei.value), str(ei.value)
