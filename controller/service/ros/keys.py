"""Zenoh key expressions and liveliness tokens of the ROS 2 bridge (pure functions).

Two layouts, both from the published sources:

``rmw_zenoh`` (ROS 2's Zenoh middleware, ``rmw_zenoh_cpp``; its docs/design.md and
liveliness_utils.cpp):

- data key ``<domain_id>/<fully qualified name without the leading '/'>/<DDS type>/<type hash>``,
  e.g. ``0/cdps/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e...``;
- liveliness token ``@ros2_lv/<domain_id>/<zid>/<node_id>/<entity_id>/<kind>/<enclave>/
  <namespace>/<node_name>[/<topic>/<DDS type>/<type hash>/<qos>]`` where kind is NN (node),
  MP (publisher), MS (subscription), SS, SC, and enclave, namespace and topic are *mangled*
  ('/' -> '%', an empty one is a lone '%');
- QoS in the token relative to rmw_zenoh's defaults (reliable, volatile, keep last 42, infinite
  deadline/lifespan/lease, automatic liveliness): a field equal to the default is left empty,
  so reliable + volatile + keep-last depth 10 is ``::,10:,:,:,,``;
- an entity's GID (the attachment's ``source_gid``, what ``rmw_get_gid_for_publisher`` returns):
  XXH3-128 (seed 0, default secret) of its whole liveliness token, the 64-bit low half then the
  high half, each in host (little-endian) byte order (liveliness_utils.cpp, ``Entity::Entity``:
  ``simplified_XXH3_128bits`` of ``liveliness_keyexpr_``, then two memcpy; simplified_xxhash3.cpp
  is xxHash's portable XXH3-128 code).

``ros2dds`` (``zenoh-plugin-ros2dds`` / ``zenoh-bridge-ros2dds`` 1.x, the series built on Zenoh
1.x; its ros2_utils.rs and liveliness_mgt.rs): the data key is the ROS name without the leading
'/' (the bridge's own namespace prepended when it has one), with no type in the key; a remote
bridge is told about a route by ``@/<zid>/@ros2_lv/MP|MS/<key with '/' -> '§'>/<ROS type with
'/' -> '§'>/<qos>`` with QoS ``[K]:<reliability>:<durability>:<history>,<depth>[:<user data>]``
(cyclonedds enum values; empty = DDS default) where the user data of a ROS 2 Iron-or-later
endpoint is ``typehash=<RIHS01 hash>;``. (The 0.x plugin had no ``@/<zid>/`` prefix and no user
data; that layout is not produced.)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import xxhash

__all__ = [
    "ADMIN_SPACE", "MODES", "ENTITY_KINDS", "Qos", "mangle", "demangle", "dds_type_name",
    "fully_qualified", "rmw_topic_key", "rmw_node_token", "rmw_entity_token", "rmw_qos", "rmw_gid",
    "ros2dds_topic_key", "ros2dds_entity_token", "ros2dds_qos", "validate_namespace",
    "KeyError_",
]

ADMIN_SPACE = "@ros2_lv"
MODES = ("rmw_zenoh", "ros2dds")
ENTITY_KINDS = ("NN", "MP", "MS", "SS", "SC")
_SLASH_RMW = "%"
_SLASH_ROS2DDS = "\u00a7"  # '§'
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class KeyError_(ValueError):
    """A ROS name that cannot be mapped to a key (names the offending part)."""


@dataclass(frozen=True, slots=True)
class Qos:
    """The ROS 2 QoS of one endpoint (rmw enum values: reliability 1 reliable / 2 best effort,
    durability 1 transient local / 2 volatile, history 1 keep last / 2 keep all)."""

    reliability: int = 1
    durability: int = 2
    history: int = 1
    depth: int = 10


# rmw_zenoh_cpp's QoS defaults (qos.cpp): keep last 42, reliable, volatile, infinite durations.
_RMW_DEFAULT = Qos(reliability=1, durability=2, history=1, depth=42)


def mangle(name: str) -> str:
    """rmw_zenoh's mangling: every '/' becomes '%' (an empty name is a lone '%')."""
    return name.replace("/", _SLASH_RMW) if name else _SLASH_RMW


def demangle(name: str) -> str:
    return name.replace(_SLASH_RMW, "/")


def validate_namespace(ns: str) -> str:
    """A ROS namespace: '/' or '/a/b' (tokens start with a letter; letters, digits, '_')."""
    if ns == "/":
        return ns
    if not isinstance(ns, str) or not ns.startswith("/") or ns.endswith("/"):
        raise KeyError_(f"namespace {ns!r}: expected '/' or an absolute name like /cdps")
    for tok in ns[1:].split("/"):
        if not _NAME_RE.match(tok):
            raise KeyError_(f"namespace {ns!r}: token {tok!r} must start with a letter and hold only "
                            f"letters, digits and '_'")
    return ns


def fully_qualified(namespace: str, name: str) -> str:
    """The fully qualified ROS name of ``name`` in ``namespace`` ('/diagnostics' stays absolute)."""
    if name.startswith("/"):
        return name
    ns = validate_namespace(namespace)
    return ("" if ns == "/" else ns) + "/" + name


def dds_type_name(ros_type: str) -> str:
    """'sensor_msgs/msg/JointState' -> 'sensor_msgs::msg::dds_::JointState_' (the name the DDS
    type support registers, which rmw_zenoh puts in its keys)."""
    parts = ros_type.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv", "action") or not all(parts):
        raise KeyError_(f"type {ros_type!r}: expected package/msg/Name")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


# --------------------------------------------------------------------------- rmw_zenoh
def rmw_topic_key(domain_id: int, fq_name: str, ros_type: str, type_hash: str) -> str:
    """The data key of a topic as rmw_zenoh_cpp builds it (TopicInfo: slashes stripped)."""
    return f"{int(domain_id)}/{fq_name.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def rmw_qos(q: Qos) -> str:
    """rmw_zenoh's compact QoS string (qos_to_keyexpr): fields equal to its defaults are empty;
    deadline, lifespan and liveliness are always the defaults here."""
    d = _RMW_DEFAULT
    rel = "" if q.reliability == d.reliability else str(q.reliability)
    dur = "" if q.durability == d.durability else str(q.durability)
    hist = "" if q.history == d.history else str(q.history)
    depth = "" if q.depth == d.depth else str(q.depth)
    return f"{rel}:{dur}:{hist},{depth}:,:,:,,"


def rmw_node_token(domain_id: int, zid: str, node_id: int, namespace: str, node: str,
                   enclave: str = "/") -> str:
    """The NN liveliness token of a node (node id doubles as the entity id, as rmw_zenoh does)."""
    return "/".join([ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(node_id), "NN",
                     mangle(_enclave(enclave)), mangle(_ns(namespace)), node])


def rmw_entity_token(domain_id: int, zid: str, node_id: int, entity_id: int, kind: str,
                     namespace: str, node: str, fq_topic: str, ros_type: str, type_hash: str,
                     qos: Qos, enclave: str = "/") -> str:
    """The liveliness token of a publisher (MP) or subscription (MS) of a node."""
    if kind not in ("MP", "MS", "SS", "SC"):
        raise KeyError_(f"entity kind {kind!r}: expected one of MP, MS, SS, SC")
    return "/".join([ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(entity_id), kind,
                     mangle(_enclave(enclave)), mangle(_ns(namespace)), node, mangle(fq_topic),
                     dds_type_name(ros_type), type_hash, rmw_qos(qos)])


def rmw_gid(liveliness_token: str) -> bytes:
    """The 16-byte GID rmw_zenoh_cpp gives the entity of ``liveliness_token`` (module docstring)."""
    return xxhash.xxh3_128(liveliness_token.encode()).intdigest().to_bytes(16, "little")


def _ns(namespace: str) -> str:
    # rmw_zenoh mangles the namespace as given; the root namespace '/' is the empty one ('%')
    ns = validate_namespace(namespace)
    return "" if ns == "/" else ns


def _enclave(enclave: str) -> str:
    return "" if enclave in ("", "/") else enclave


# --------------------------------------------------------------------------- ros2dds
def ros2dds_topic_key(fq_name: str, bridge_namespace: str = "/") -> str:
    """zenoh-bridge-ros2dds' key of a ROS topic: the name without its leading '/', after the
    bridge's namespace (none by default)."""
    ns = validate_namespace(bridge_namespace)
    prefix = "" if ns == "/" else ns.strip("/") + "/"
    return prefix + fq_name.strip("/")


def ros2dds_qos(q: Qos, keyless: bool = True, type_hash: str | None = None) -> str:
    """The bridge's QoS string: '[K]:<reliability>:<durability>:<history>,<depth>' in cyclonedds
    enum values (reliability 0 best effort / 1 reliable, durability 0 volatile / 1 transient
    local, history 0 keep last / 1 keep all), then ':typehash=<hash>;' (the USER_DATA a ROS 2
    Iron-or-later endpoint carries, which the remote bridge gives its DDS reader or writer)."""
    rel = {1: 1, 2: 0}[q.reliability]
    dur = {2: 0, 1: 1}[q.durability]
    hist = {1: 0, 2: 1}[q.history]
    user = "" if type_hash is None else f":typehash={type_hash};"
    return f"{'' if keyless else 'K'}:{rel}:{dur}:{hist},{q.depth}{user}"


def ros2dds_entity_token(zid: str, kind: str, zenoh_key: str, ros_type: str, qos: Qos,
                         type_hash: str | None = None) -> str:
    """The liveliness token announcing a route (MP: data published on ``zenoh_key``; MS: data
    wanted from it) the way one zenoh-bridge-ros2dds 1.x announces it to the others."""
    if kind not in ("MP", "MS"):
        raise KeyError_(f"entity kind {kind!r}: expected MP or MS")
    return "/".join(["@", zid, ADMIN_SPACE, kind, zenoh_key.replace("/", _SLASH_ROS2DDS),
                     ros_type.replace("/", _SLASH_ROS2DDS), ros2dds_qos(qos, type_hash=type_hash)])
