"""EMCY decoding (CiA 301 error codes, CiA 402 drive codes, error register bits)."""
from __future__ import annotations

from .base import EmcyInfo
from .pdo import EMCY

__all__ = ["ERROR_CODES", "error_name", "register_bits", "decode_emcy"]

# Exact codes first; error_name falls back to the class (high byte / high nibble).
ERROR_CODES = {
    0x0000: "Error reset or no error",
    0x1000: "Generic error",
    0x2000: "Current",
    0x2100: "Current, device input side",
    0x2200: "Current inside the device",
    0x2300: "Current, device output side",
    0x2310: "Continuous over-current",
    0x2320: "Short circuit / earth leakage",
    0x3000: "Voltage",
    0x3100: "Mains voltage",
    0x3200: "Voltage inside the device",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x3300: "Output voltage",
    0x4000: "Temperature",
    0x4100: "Ambient temperature",
    0x4200: "Device temperature",
    0x4210: "Excess temperature device",
    0x4310: "Excess temperature drive",
    0x5000: "Device hardware",
    0x5530: "Data storage (EEPROM) error",
    0x6000: "Device software",
    0x6100: "Internal software",
    0x6200: "User software",
    0x6300: "Data set",
    0x6320: "Parameter error",
    0x7000: "Additional modules",
    0x7121: "Motor blocked",
    0x7300: "Sensor",
    0x7305: "Incremental sensor 1 fault",
    0x7310: "Speed",
    0x7320: "Position",
    0x8000: "Monitoring",
    0x8100: "Communication",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "Life guard error or heartbeat error",
    0x8140: "Recovered from bus off",
    0x8150: "CAN-ID collision",
    0x8200: "Protocol error",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8240: "Unexpected SYNC data length",
    0x8250: "RPDO timeout",
    0x8400: "Velocity speed controller",
    0x8500: "Position controller",
    0x8600: "Positioning controller",
    0x8611: "Following error",
    0x8612: "Reference limit",
    0x8700: "Sync controller",
    0x9000: "External error",
    0xF000: "Additional functions",
    0xFF00: "Device specific",
}

_REGISTER_BITS = ("generic", "current", "voltage", "temperature", "communication",
                  "device profile", "reserved", "manufacturer")


def error_name(code: int) -> str:
    """Name of a CiA 301/402 error code (exact, else its class, else 'unknown')."""
    for key in (code, code & 0xFFF0, code & 0xFF00, code & 0xF000):
        name = ERROR_CODES.get(key)
        if name is not None:
            return name if key == code else f"{name} (class of 0x{code:04X})"
    return "unknown error code"


def register_bits(register: int) -> tuple[str, ...]:
    """Names of the bits set in the error register 0x1001."""
    return tuple(n for i, n in enumerate(_REGISTER_BITS) if register & (1 << i))


def decode_emcy(time_s: float, data: bytes | bytearray) -> EmcyInfo:
    """Decode 8 EMCY data bytes; ValueError if the length is not 8."""
    if len(data) != EMCY.size:
        raise ValueError(f"EMCY must carry 8 data bytes, got {len(data)}")
    code, reg, drive_code, manu = EMCY.unpack(data)
    return EmcyInfo(time_s=time_s, error_code=code, name=error_name(code), error_register=reg,
                    register_bits=register_bits(reg), drive_error_code=drive_code,
                    manufacturer=bytes(manu))
