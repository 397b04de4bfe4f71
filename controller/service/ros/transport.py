"""The Zenoh side of the bridge: one session, its publishers, subscribers and liveliness
tokens in the rmw_zenoh or the zenoh-bridge-ros2dds layout (keys from ``keys``).

rmw_zenoh mode puts on every sample the attachment rmw_zenoh_cpp puts (docs/design.md,
attachment_helpers.cpp): int64 sequence number (from 1, per publisher), int64 source timestamp
(ns since the UNIX epoch), the 16-byte publisher GID — in Zenoh's serialization format
(little-endian integers, the GID as a length-prefixed sequence), i.e. 33 bytes. It is not
optional: rmw_zenoh_cpp's subscription drops a sample without one (rmw_subscription_data.cpp,
"Unable to obtain attachment").
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh
from zenoh import ext as zext

from . import keys as K

__all__ = ["Endpoint", "ZenohTransport", "zenoh_config", "NODE_NAME", "ATTACHMENT_BYTES",
           "decode_attachment"]

log = logging.getLogger("cdps.ros")

NODE_NAME = "cdps_bridge"
ATTACHMENT_BYTES = 33


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A topic of the bridge: role (messages.TYPES key), fully qualified ROS name, type, hash."""

    role: str
    fq_name: str
    ros_type: str
    type_hash: str
    qos: K.Qos = K.Qos()


def zenoh_config(listen: tuple[str, ...], connect: tuple[str, ...] = ()) -> zenoh.Config:
    """A peer session listening only on ``listen`` and dialling ``connect``; multicast
    scouting is off, so nothing is sent to any address that is not configured."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def encode_attachment(seq: int, wall_ns: int, gid: bytes) -> bytes:
    return zext.z_serialize((zext.Int64(seq), zext.Int64(wall_ns), bytes(gid))).to_bytes()


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, gid) of an rmw_zenoh attachment."""
    seq, ts, gid = zext.z_deserialize(tuple[zext.Int64, zext.Int64, bytes], zenoh.ZBytes(data))
    return int(seq), int(ts), bytes(gid)


class ZenohTransport:
    """Declares the bridge's entities on one Zenoh session and publishes CDR payloads."""

    def __init__(self, *, mode: str, domain_id: int, namespace: str, listen: tuple[str, ...],
                 connect: tuple[str, ...] = (), wall_ns: Callable[[], int] = time.time_ns):
        if mode not in K.MODES:
            raise ValueError(f"mode: {mode!r}; expected one of {', '.join(K.MODES)}")
        self.mode, self.domain_id, self.namespace = mode, int(domain_id), K.validate_namespace(namespace)
        self._wall_ns = wall_ns
        self.session = zenoh.open(zenoh_config(listen, connect))
        self.zid = str(self.session.zid())
        self._tokens: list = []
        self._pubs: dict[str, tuple] = {}     # role -> (publisher, gid, [seq])
        self._subs: list = []
        self._lock = threading.Lock()
        self._next_entity = 1
        if mode == "rmw_zenoh":
            self._token(K.rmw_node_token(self.domain_id, self.zid, 0, self.namespace, NODE_NAME))

    # ------------------------------------------------------------------ keys
    def data_key(self, ep: Endpoint) -> str:
        if self.mode == "rmw_zenoh":
            return K.rmw_topic_key(self.domain_id, ep.fq_name, ep.ros_type, ep.type_hash)
        return K.ros2dds_topic_key(ep.fq_name)

    def subscription_key(self, ep: Endpoint) -> str:
        """What to subscribe to: in rmw_zenoh mode every type under the name (a publisher of
        another type or hash is then refused with a diagnostic instead of silently ignored)."""
        if self.mode == "rmw_zenoh":
            return f"{self.domain_id}/{ep.fq_name.strip('/')}/**"
        return K.ros2dds_topic_key(ep.fq_name)

    def entity_token(self, ep: Endpoint, kind: str) -> str:
        if self.mode == "rmw_zenoh":
            eid = self._next_entity
            self._next_entity += 1
            return K.rmw_entity_token(self.domain_id, self.zid, 0, eid, kind, self.namespace, NODE_NAME,
                                      ep.fq_name, ep.ros_type, ep.type_hash, ep.qos)
        return K.ros2dds_entity_token(self.zid, kind, self.data_key(ep), ep.ros_type, ep.qos, ep.type_hash)

    def _token(self, key: str) -> None:
        self._tokens.append(self.session.liveliness().declare_token(key))
        log.debug("liveliness token %s", key)

    # ------------------------------------------------------------------ entities
    def advertise(self, ep: Endpoint) -> str:
        """Declare a publisher (and its MP token); returns its data key."""
        key = self.data_key(ep)
        token = self.entity_token(ep, "MP")
        pub = self.session.declare_publisher(key)
        gid = K.rmw_gid(token)  # what rmw_zenoh_cpp derives from the same token (keys.rmw_gid)
        self._pubs[ep.role] = (pub, gid, [0])
        self._token(token)
        return key

    def subscribe(self, ep: Endpoint, on_sample: Callable[[str, bytes], None]) -> str:
        """Declare a subscriber (and its MS token); ``on_sample(key, payload)`` runs on a
        Zenoh thread and must not block."""
        key = self.subscription_key(ep)

        def cb(sample: zenoh.Sample) -> None:
            try:
                on_sample(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # a bug here must not kill Zenoh's callback thread
                log.exception("subscriber callback of %s failed", ep.fq_name)

        self._subs.append(self.session.declare_subscriber(key, cb))
        self._token(self.entity_token(ep, "MS"))
        return key

    def publish(self, role: str, payload: bytes) -> None:
        pub, gid, seq = self._pubs[role]
        with self._lock:
            seq[0] += 1
            n = seq[0]
        if self.mode == "rmw_zenoh":
            pub.put(payload, attachment=encode_attachment(n, self._wall_ns(), gid))
        else:
            pub.put(payload)

    def close(self) -> None:
        for t in self._tokens:
            try:
                t.undeclare()
            except Exception:
                pass
        try:
            self.session.close()
        except Exception:
            log.exception("closing the Zenoh session failed")
