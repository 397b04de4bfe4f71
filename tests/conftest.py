"""Shared fixtures of the unit tests (no bus, no daemon)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from controller.config import DEFAULT_CONFIG_PATH, load_config, model_from_joint, parse_config

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(scope="session")
def model(cfg):
    return model_from_joint(cfg.joint)


@pytest.fixture()
def raw_config():
    """The default YAML tree, deep-copied: mutate it and call parse_config."""
    return copy.deepcopy(yaml.safe_load(DEFAULT_CONFIG_PATH.read_text()))


@pytest.fixture()
def parse():
    def _parse(tree):
        return parse_config(tree, base_dir=DEFAULT_CONFIG_PATH.parent)
    return _parse
