"""Extension identification (6-byte id at 0xA400FA) and Nunchuk data decoding.

Pure. Id table and Nunchuk layout from PROTOCOL.md §1.7 [K ``wiimote_cmd_read_ext``,
``wiimod_nunchuk_in_ext``, ``read_mp_mapped``; WU].
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Final

__all__ = ["ExtensionKind", "NunchukState", "decode_nunchuk", "identify_extension"]

EXT_ID_SIZE = 6
NUNCHUK_DATA_SIZE = 6  # E0..E5 of the extension bytes in normal (non-pass-through) mode [K]
BLANK_BYTE = 0xFF  # unplugged / not initialised extension bytes read as 0xFF [K handler_ext]
MOTIONPLUS_ID_BYTE5 = 0x05  # byte 5 of an active MotionPlus id [K read_mp_mapped]


class ExtensionKind(Enum):
    """What sits on the extension port, as far as wiimocapd cares."""

    NONE = "none"
    NOT_READY = "not_ready"  # id read back all 0xFF although the status flag says connected
    NUNCHUK = "nunchuk"
    CLASSIC = "classic"
    CLASSIC_PRO = "classic_pro"
    BALANCE_BOARD = "balance_board"
    WIIU_PRO = "wiiu_pro"
    DRUMS = "drums"
    GUITAR = "guitar"
    TURNTABLE = "turntable"
    MOTIONPLUS_ACTIVE = "motionplus_active"
    MOTIONPLUS_NUNCHUK_PASSTHROUGH = "motionplus_nunchuk_passthrough"
    MOTIONPLUS_CLASSIC_PASSTHROUGH = "motionplus_classic_passthrough"
    UNKNOWN = "unknown"


# bytes 4,5 -> kind, for ids the kernel recognises by those two bytes alone [K]
_BY_TAIL: dict[tuple[int, int], ExtensionKind] = {
    (0x00, 0x00): ExtensionKind.NUNCHUK,  # kernel tests only bytes 4-5 = 00 00 [K]
    (0x04, 0x02): ExtensionKind.BALANCE_BOARD,
    (0x01, 0x20): ExtensionKind.WIIU_PRO,
    (0x04, MOTIONPLUS_ID_BYTE5): ExtensionKind.MOTIONPLUS_ACTIVE,
    (0x05, MOTIONPLUS_ID_BYTE5): ExtensionKind.MOTIONPLUS_NUNCHUK_PASSTHROUGH,
    (0x07, MOTIONPLUS_ID_BYTE5): ExtensionKind.MOTIONPLUS_CLASSIC_PASSTHROUGH,
}
# byte 0 -> kind for the 01 01 (classic) and 01 03 (instrument) families [K]
_CLASSIC_BY_BYTE0 = {0x00: ExtensionKind.CLASSIC, 0x01: ExtensionKind.CLASSIC_PRO}
_INSTRUMENT_BY_BYTE0 = {
    0x01: ExtensionKind.DRUMS,
    0x00: ExtensionKind.GUITAR,
    0x03: ExtensionKind.TURNTABLE,
}


def identify_extension(id6: bytes) -> ExtensionKind:
    """Map the 6 id bytes read at 0xA400FA to a kind (PROTOCOL §1.7 table)."""
    ident = bytes(id6)
    if len(ident) != EXT_ID_SIZE:
        raise ValueError(f"extension id is {EXT_ID_SIZE} bytes, got {len(ident)}")
    if all(b == BLANK_BYTE for b in ident):
        # the status flag said "connected" but the registers are blank: partially inserted or
        # still initialising [K returns NONE; CW "partially inserted"; WU re-reads]
        return ExtensionKind.NOT_READY
    tail = (ident[4], ident[5])
    if tail in _BY_TAIL:
        return _BY_TAIL[tail]
    if tail == (0x01, 0x01):
        # Classic 00.., Classic Pro 01..; any other first byte is still a classic [K]
        return _CLASSIC_BY_BYTE0.get(ident[0], ExtensionKind.CLASSIC)
    if tail == (0x01, 0x03) and ident[1] == 0x00:
        return _INSTRUMENT_BY_BYTE0.get(ident[0], ExtensionKind.UNKNOWN)
    return ExtensionKind.UNKNOWN


@dataclass(frozen=True)
class NunchukState:
    """One Nunchuk sample: 8-bit stick, raw 10-bit accelerometer, C and Z buttons."""

    stick: tuple[int, int]
    accel: tuple[int, int, int]
    c: bool
    z: bool


_BLANK_DATA: Final = bytes([BLANK_BYTE]) * NUNCHUK_DATA_SIZE


def decode_nunchuk(ext6: bytes) -> NunchukState | None:
    """Decode the first 6 extension bytes (normal mode); None for an all-0xFF "no data" block.

    Layout [K wiimod_nunchuk_in_ext]: E0/E1 = stick X/Y, E2..E4 = accel X/Y/Z bits 9..2,
    E5 = ``ZZ YY XX C Z`` (bits 7-6 Z LSBs, 5-4 Y LSBs, 3-2 X LSBs, bit 1 C, bit 0 Z; 0 = pressed).
    """
    e = bytes(ext6)
    if len(e) < NUNCHUK_DATA_SIZE:
        raise ValueError(f"Nunchuk data is {NUNCHUK_DATA_SIZE} bytes, got {len(e)}")
    e = e[:NUNCHUK_DATA_SIZE]
    if e == _BLANK_DATA:
        return None  # kernel ignores all-0xFF extension blocks [K handler_ext]
    b5 = e[5]
    accel = (
        (e[2] << 2) | ((b5 >> 2) & 0x03),
        (e[3] << 2) | ((b5 >> 4) & 0x03),
        (e[4] << 2) | ((b5 >> 6) & 0x03),
    )
    return NunchukState(stick=(e[0], e[1]), accel=accel, c=not (b5 & 0x02), z=not (b5 & 0x01))
