"""The ``homing:`` section of the configuration (``cdpsctl home``, control.homing): read into
config_types.HomingConfig, every value bounded, the error naming the key and the range."""

from __future__ import annotations

from controller.config_types import ConfigError, HomingConfig

__all__ = ["parse_homing"]


def parse_homing(root, resolve_path) -> HomingConfig:
    """``root``: controller.config's reader of the whole file (no ``homing`` section: the
    defaults); ``resolve_path(sec)``: its path rule for ``file`` (relative to the configuration
    file, ``default`` in the state directory)."""
    if not root.has("homing"):
        return HomingConfig()
    sec = root.sub("homing")
    v = sec.raw("file")
    if v in (None, "none"):
        path = None
    elif isinstance(v, str) and v.endswith((".yaml", ".yml")) or v == "default":
        path = resolve_path(sec)
    else:
        raise ConfigError(sec.key("file"), v, "'none', 'default' (<state dir>/homing.yaml) or a "
                                              ".yaml file path (relative to the configuration file)")
    trust = sec.raw("trust_zero_length") if sec.has("trust_zero_length") else False
    if not isinstance(trust, bool):
        raise ConfigError(sec.key("trust_zero_length"), trust, "true or false")
    c = HomingConfig(
        file=path, trust_zero_length=trust, speed_m_s=sec.q("speed", "velocity", lo=0.0, hi=0.05),
        contact_tension_n=sec.q("contact_tension", "force", lo=0.0, hi=100.0),
        tolerance_n=sec.q("tolerance", "force", lo=0.0, hi=10.0),
        sweep_tension_n=sec.q("sweep_tension", "force", lo=0.0, hi=10.0),
        sweep_speed_m_s=sec.q("sweep_speed", "velocity", lo=0.0, hi=0.05),
        settle_s=sec.q("settle", "time", lo=0.0, lo_open=False, hi=60.0),
        max_travel_m=sec.q("max_travel", "length", lo=0.0, hi=1.0),
        timeout_s=sec.q("timeout", "time", lo=0.0, hi=3600.0))
    sec.done()
    return c
