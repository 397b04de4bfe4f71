"""Frame codecs (precompiled structs) and unit conversions of the drives contract.

Frames (CiA 301/402, classic CAN, little endian):
- RPDO1 0x200+node: controlword 0x6040 u16, target position 0x607A i32, torque offset 0x60B2 i16.
- TPDO1 0x180+node: statusword 0x6041 u16, position actual 0x6064 i32, torque actual 0x6077 i16.
- EMCY 0x080+node: error code u16, error register u8, 0x603F u16 (bytes 3-4), 3 bytes manufacturer.
- Heartbeat 0x700+node: NMT state u8. NMT 0x000: [command, node]. SYNC 0x080: no data.

Position counts encode the cable's rest (unstretched, paid-out) length L0 (m):
    counts = round(direction * (L0 - zero_length_m) / (2 pi r_drum) * gear_ratio * counts_per_rev)
Torques on the wire (torque offset 0x60B2, torque actual 0x6077) are motor torques in per mille
of the rated torque 0x6076, positive toward increasing counts (CiA 402). Inside the controller a
torque is a *holding* torque: positive = pulling the cable in. A taut cable pulls its drum
toward paying out, which is increasing counts for direction 1, so (one rule, DriveScale.wire_sign):
    wire torque = -direction * torque_polarity * holding torque
    holding torque (N*m) = tension (N) * r_drum / gear_ratio
torque_polarity is +1 for a drive that follows CiA 402 and -1 (drives.nodes[i].torque_polarity)
for one wired the other way round.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

__all__ = [
    "RPDO", "TPDO", "EMCY", "HEARTBEAT", "NMT", "SYNC_COB_ID", "NMT_COB_ID",
    "tpdo_cob_id", "rpdo_cob_id", "emcy_cob_id", "heartbeat_cob_id", "sdo_tx_cob_id",
    "sdo_rx_cob_id", "NMT_START", "NMT_STOP", "NMT_PRE_OPERATIONAL", "NMT_RESET_NODE",
    "NMT_RESET_COMMUNICATION", "NMT_STATE_NAMES", "DriveScale", "SetpointError",
]

RPDO = struct.Struct("<Hih")     # controlword, target position (counts), torque offset (per mille)
TPDO = struct.Struct("<Hih")     # statusword, position actual (counts), torque actual (per mille)
EMCY = struct.Struct("<HBH3s")   # error code, error register, 0x603F, manufacturer bytes
HEARTBEAT = struct.Struct("<B")  # NMT state
NMT = struct.Struct("<BB")       # command specifier, node id (0 = all)

SYNC_COB_ID = 0x080
NMT_COB_ID = 0x000

NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82

NMT_STATE_NAMES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}

INT16_MIN, INT16_MAX = -0x8000, 0x7FFF
INT32_MIN, INT32_MAX = -0x80000000, 0x7FFFFFFF


def tpdo_cob_id(node_id: int) -> int:
    return 0x180 + node_id


def rpdo_cob_id(node_id: int) -> int:
    return 0x200 + node_id


def emcy_cob_id(node_id: int) -> int:
    return 0x080 + node_id


def heartbeat_cob_id(node_id: int) -> int:
    return 0x700 + node_id


def sdo_tx_cob_id(node_id: int) -> int:
    """Server -> client (the drive's SDO responses)."""
    return 0x580 + node_id


def sdo_rx_cob_id(node_id: int) -> int:
    """Client -> server (requests to the drive)."""
    return 0x600 + node_id


class SetpointError(ValueError):
    """A setpoint that cannot be encoded (NaN, out of the object's integer range)."""


@dataclass(frozen=True, slots=True)
class DriveScale:
    """Conversions of one drive: counts <-> rest length (m), per mille <-> N*m and N.

    direction: +1 | -1; gear_ratio: motor rev per drum rev; rated_torque_nm: 0x6076 at the motor;
    torque_polarity: +1 a drive whose torque objects follow CiA 402 (+ toward increasing counts),
    -1 one wired the other way round (its 0x6077 / 0x60B2 are + toward decreasing counts).
    """

    node_id: int
    direction: int
    counts_per_rev: int
    gear_ratio: float
    drum_radius_m: float
    zero_length_m: float
    rated_torque_nm: float
    torque_polarity: int = 1
    # derived once (the cyclic path converts 4 drives x 5 values each cycle): the same expressions
    _counts_per_m: float = field(init=False, repr=False, compare=False)
    _wire_sign: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_counts_per_m", self.direction * self.gear_ratio * self.counts_per_rev
                           / (2.0 * math.pi * self.drum_radius_m))
        object.__setattr__(self, "_wire_sign", -self.direction * self.torque_polarity)

    @property
    def counts_per_m(self) -> float:
        """Signed counts per metre of rest length."""
        return self._counts_per_m

    @property
    def rated_torque_mnm(self) -> int:
        """0x6076 value (mN*m, UNSIGNED32)."""
        return round(self.rated_torque_nm * 1000.0)

    def motor_angle_from_length(self, rest_length_m: float) -> float:
        """Motor shaft angle (rad, the sign of counts) for a rest length (m), unrounded."""
        return (rest_length_m - self.zero_length_m) * self.direction * self.gear_ratio / self.drum_radius_m

    def counts_from_length(self, rest_length_m: float) -> int:
        """Target position (counts) for a rest length (m); SetpointError if not encodable."""
        c = (rest_length_m - self.zero_length_m) * self._counts_per_m
        if not INT32_MIN <= c <= INT32_MAX:   # also False for NaN
            raise SetpointError(f"drive node {self.node_id}: rest length {rest_length_m!r} m gives "
                                f"{c!r} counts, outside the INT32 range of 0x607A")
        return round(c)

    def length_from_counts(self, counts: int) -> float:
        """Rest length (m) for a position (counts)."""
        return self.zero_length_m + counts / self._counts_per_m

    @property
    def wire_sign(self) -> int:
        """Sign from a holding torque (+ pulls the cable in) to the motor torque on the wire:
        -direction for a CiA 402 drive (+ toward increasing counts, and paying out is +direction
        counts), times torque_polarity for a drive wired the other way round."""
        return self._wire_sign

    def permille_from_torque(self, torque_nm: float) -> int:
        """Torque offset 0x60B2 (per mille of rated torque, CiA 402 sign) for a holding torque
        (N*m at the motor, + pulling the cable in); SetpointError if not INT16."""
        p = self._wire_sign * torque_nm * 1000.0 / self.rated_torque_nm
        if not INT16_MIN <= p <= INT16_MAX:
            raise SetpointError(f"drive node {self.node_id}: torque {torque_nm!r} N*m is {p!r} per mille "
                                f"of {self.rated_torque_nm} N*m, outside the INT16 range of 0x60B2")
        return round(p)

    def torque_from_permille(self, permille: int) -> float:
        """Holding torque (N*m at the motor, + pulling the cable in) of a torque actual 0x6077
        (per mille of rated torque, CiA 402 sign)."""
        return self._wire_sign * permille * self.rated_torque_nm / 1000.0

    def tension_from_permille(self, permille: int) -> float:
        """Cable tension (N) of a torque actual 0x6077 (per mille): T = holding torque * gear / r."""
        return self.torque_from_permille(permille) * self.gear_ratio / self.drum_radius_m

    def torque_from_tension(self, tension_n: float) -> float:
        """Motor torque (N*m) that holds a cable tension (N): tension * r / gear."""
        return tension_n * self.drum_radius_m / self.gear_ratio
