"""The identity object 0x1018 of a CiA 301 device: vendor-ID, product code, revision, serial.

Read once per drive at start-up (an explicit SDO upload of each sub-index). A homing result is
only valid for the drives it was made on: the master stores these with it (controller.homing_file)
and a drive whose serial changed (another drive in its place) is not homed.
"""
from __future__ import annotations

from typing import NamedTuple

__all__ = ["Identity", "read_identity"]


class Identity(NamedTuple):
    """0x1018:01..04 (UNSIGNED32 each); None where the drive does not have that sub-index."""

    vendor: int | None
    product: int | None
    revision: int | None
    serial: int | None

    def text(self) -> str:
        return "/".join("-" if v is None else f"0x{v:08X}" for v in self)


def read_identity(sdo) -> Identity:
    """The identity of one drive through its SDO client (``sdo.upload(index, sub) -> bytes``);
    a sub-index the drive refuses (SDO abort) or lacks reads as None."""
    vals = []
    for sub in (1, 2, 3, 4):
        try:
            raw = sdo.upload(0x1018, sub)
        except Exception:  # canopen raises SdoAbortedError / SdoCommunicationError / KeyError
            vals.append(None)
            continue
        vals.append(int.from_bytes(bytes(raw)[:4], "little"))
    return Identity(*vals)
