"""Reading the configuration's YAML before validation: duplicate keys and misspelt keys.

* ``load_yaml`` parses with a SafeLoader that refuses a key given twice in one mapping (plain
  PyYAML keeps the last one silently, even for ``limits.max_tilt``), naming the key and both lines.
* ``check_known_keys`` reports a key the loader does not know, with the nearest known key
  ("did you mean max_tilt?"), before the section readers would report the real key as missing.

Both raise ``KeyProblem`` (key, value, expected); controller.config turns it into ConfigError.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from typing import Any

import yaml

__all__ = ["KeyProblem", "load_yaml", "check_known_keys", "KNOWN_KEYS"]


class KeyProblem(ValueError):
    """A key problem found before validation (same fields as controller.config.ConfigError)."""

    def __init__(self, key: str, value: Any, expected: str):
        self.key, self.value, self.expected = key, value, expected
        super().__init__(f"config key '{key}': got {value!r}; expected {expected}")


# The keys each section reader of controller.config reads ("[*]": every item of a list).
# tests/test_config_refusals.py checks this table against what the readers actually read.
KNOWN_KEYS: dict[str, frozenset[str]] = {k: frozenset(v.split()) for k, v in {
    "": "joint cables limits bus drives daemon control trajectory interlocks telemetry ros calibration homing",
    "joint": "base_hole_radius platform_hole_radius lower_shaft home_lift pretension spring platform "
             "payload gravity",
    "joint.spring": "rate free_length",
    "joint.platform": "mass",
    "joint.payload": "mass com_along_shaft",
    "cables[*]": "name base_hole platform_hole drum_radius motor_torque rated_tension axial_rigidity",
    "limits": "tension_floor tension_ceiling max_tilt yaw lift max_condition planning_margin",
    "bus": "interface channel bitrate load_ceiling trace trace_max_size trace_keep",
    "drives": "master_node_id master_heartbeat_period drive_consumer_timeout drive_heartbeat_period "
              "drive_heartbeat_timeout boot_timeout sdo_timeout state_timeout units nodes",
    "drives.units": "eds counts_per_rev gear_ratio rated_torque zero_length",
    "drives.nodes[*]": "cable node_id direction units",
    "drives.nodes[*].units": "eds counts_per_rev gear_ratio rated_torque zero_length",
    "daemon": "socket group max_clients max_message idle_timeout",
    "control": "rate deadline_miss_limit command_queue busy_wait status_rate max_stall realtime",
    "control.realtime": "sched_fifo_priority lock_memory cpus cpu_wakeup_latency",
    "trajectory": "roll pitch yaw lift auto_lift check_step stability_step",
    "trajectory.roll": "velocity acceleration jerk",
    "trajectory.pitch": "velocity acceleration jerk",
    "trajectory.yaw": "velocity acceleration jerk",
    "trajectory.lift": "velocity acceleration jerk",
    "interlocks": "pretension_tolerance pretension_timeout pretension_max_trim pretension_settle "
                  "following_error tpdo_timeout_cycles fk_residual stability_check plausibility_warn "
                  "plausibility_fault tension_samples",
    "telemetry": "ring postmortem postmortem_dir postmortem_keep postmortem_format",
    "ros": "enabled domain_id namespace mode endpoints connect rate diagnostics_rate",
    "calibration": "file routing_length",
    "homing": "file trust_zero_length speed contact_tension tolerance sweep_tension sweep_speed settle "
              "max_travel timeout",
}.items()}


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader refusing duplicate keys in a mapping (checked on the node tree, before
    construction, so that the message can give the full dotted key and both line numbers)."""


def _walk(node: yaml.Node, path: str) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for knode, vnode in node.value:
            if isinstance(knode, yaml.ScalarNode) and knode.tag != "tag:yaml.org,2002:merge":
                k = knode.value
                line = knode.start_mark.line + 1
                full = f"{path}.{k}" if path else str(k)
                if k in seen:
                    raise KeyProblem(full, f"lines {seen[k]} and {line}",
                                     "each key once per mapping (duplicate key; YAML would keep the "
                                     "last one silently)")
                seen[k] = line
                _walk(vnode, full)
            else:
                _walk(vnode, path)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _walk(item, f"{path}[{i}]")


def load_yaml(text: str) -> Any:
    """Parse one YAML document (safe tags only), refusing duplicate keys (KeyProblem)."""
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _walk(node, "")
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _pattern(path: str) -> str:
    """'cables[2].x' -> 'cables[*].x' (list items share one entry of KNOWN_KEYS)."""
    out, depth = [], 0
    for ch in path:
        if ch == "[":
            depth += 1
            out.append("[*]")
        elif ch == "]":
            depth -= 1
        elif depth == 0:
            out.append(ch)
    return "".join(out)


def check_known_keys(data: Any, known: Mapping[str, frozenset[str]] = KNOWN_KEYS, path: str = "") -> None:
    """Raise KeyProblem for the first key that is not known but close to a known one of its
    mapping (a misspelling), naming the nearest. Keys far from every known key are left to the
    section readers, which refuse any unknown key anyway."""
    if isinstance(data, list):
        for i, item in enumerate(data):
            check_known_keys(item, known, f"{path}[{i}]")
        return
    if not isinstance(data, dict):
        return
    keys = known.get(_pattern(path))
    for k, v in data.items():
        full = f"{path}.{k}" if path else str(k)
        if keys is not None and str(k) not in keys:
            near = difflib.get_close_matches(str(k), sorted(keys), n=1, cutoff=0.6)
            if near:
                raise KeyProblem(full, v, f"a known key (unknown key; did you mean {near[0]}?)")
        if keys is None or str(k) in keys:
            check_known_keys(v, known, full)
