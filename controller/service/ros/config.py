"""The ``ros:`` section of the configuration, validated once at load (controller.config calls
``parse_ros``). Every error names the key and what is allowed."""

from __future__ import annotations

import ipaddress
import re
from typing import Any

from .keys import MODES, KeyError_, validate_namespace

__all__ = ["parse_ros", "check_endpoint", "is_loopback_endpoint", "ENDPOINT_PROTOCOLS",
           "DOMAIN_ID_MAX", "RATE_MAX_HZ", "DIAGNOSTICS_RATE_HZ"]

ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic")
DOMAIN_ID_MAX = 232     # ROS 2's largest domain id (REP 2005 / the DDS port mapping)
RATE_MAX_HZ = 500.0     # at most the loop's own rate; the status snapshot is what is published
# /diagnostics by default at 1 Hz, ROS' diagnostic_updater's period: it is a status board read by
# people and monitors (rqt_robot_monitor, the aggregator), not a control signal; changes go out at once
DIAGNOSTICS_RATE_HZ = 1.0
_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})$")


def check_endpoint(key: str, text: Any, error) -> str:
    """``proto/host:port`` with proto in ENDPOINT_PROTOCOLS and port 1..65535."""
    m = _ENDPOINT_RE.match(text) if isinstance(text, str) else None
    if m is None or m["proto"] not in ENDPOINT_PROTOCOLS or not 1 <= int(m["port"]) <= 65535:
        raise error(key, text, f"a Zenoh endpoint 'proto/host:port' with proto one of "
                    f"{', '.join(ENDPOINT_PROTOCOLS)} and port 1..65535, e.g. tcp/127.0.0.1:7447")
    return text


def is_loopback_endpoint(text: str) -> bool:
    host = text.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _endpoints(sec, k: str, error, *, allow_empty: bool) -> tuple[str, ...]:
    raw = sec.raw(k)
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or (not raw and not allow_empty):
        raise error(sec.key(k), raw, "a list of Zenoh endpoints like [tcp/127.0.0.1:7447]"
                    + ("" if allow_empty else " (at least one)"))
    return tuple(check_endpoint(f"{sec.key(k)}[{i}]", e, error) for i, e in enumerate(raw))


def parse_ros(sec, cls, error, flag) -> Any:
    """Build ``cls`` (controller.config.RosConfig) from the YAML section ``sec``."""
    enabled = flag(sec, "enabled") if sec.has("enabled") else False
    dom = int(sec.number("domain_id", lo=0, hi=DOMAIN_ID_MAX, integer=True)) if sec.has("domain_id") else 0
    ns = sec.string("namespace") if sec.has("namespace") else "/cdps"
    try:
        validate_namespace(ns)
    except KeyError_ as e:
        raise error(sec.key("namespace"), ns, f"a ROS namespace ({e})") from None
    mode = sec.string("mode", MODES) if sec.has("mode") else "rmw_zenoh"
    endpoints = _endpoints(sec, "endpoints", error, allow_empty=False) if sec.has("endpoints") \
        else ("tcp/127.0.0.1:7447",)
    connect = _endpoints(sec, "connect", error, allow_empty=True) if sec.has("connect") else ()
    rate = sec.q("rate", "frequency", lo=0.0, hi=RATE_MAX_HZ) if sec.has("rate") else 50.0
    diag = sec.q("diagnostics_rate", "frequency", lo=0.0) if sec.has("diagnostics_rate") \
        else min(DIAGNOSTICS_RATE_HZ, rate)
    if diag > rate:  # /diagnostics is sent from the joint_states loop: at most once per period
        raise error(sec.key("diagnostics_rate"), sec.raw("diagnostics_rate"),
                    f"a frequency <= ros.rate ({rate:g} Hz)")
    sec.done()
    return cls(enabled=enabled, domain_id=dom, namespace=ns, mode=mode, endpoints=endpoints,
               connect=connect, rate_hz=rate, diagnostics_rate_hz=diag)
