"""What the simulated Wii Remote is built from: the protocol's constants, its EEPROM and the
calibration blocks it carries (the device side of PROTOCOL §1; the host side is
``wiimocapd.wiimote``)."""

from __future__ import annotations

from collections.abc import Sequence

# --- protocol constants (PROTOCOL.md §1.3, §1.4) -------------------------------------------------

#: Output report payload lengths after the id [XE rdesc.dump], PROTOCOL §1.1.
OUTPUT_PAYLOAD_LEN = {
    0x10: 1, 0x11: 1, 0x12: 2, 0x13: 1, 0x14: 1, 0x15: 1,
    0x16: 21, 0x17: 6, 0x18: 21, 0x19: 1, 0x1A: 1,
}  # fmt: skip

#: Data reporting modes the model streams (0x12 MODE byte), PROTOCOL §1.4.
DATA_MODES = frozenset({0x30, 0x31, 0x32, 0x33, 0x34, 0x35, 0x36, 0x37, 0x3D, 0x3E, 0x3F})

ERR_OK, ERR_BUSY, ERR_INVALID_SPACE, ERR_NACK, ERR_INVALID_ADDRESS = 0, 4, 6, 7, 8  # [DK]

EEPROM_SIZE = 0x1700  # readable user EEPROM [DK EEPROM_FREE_SIZE; XE: read error from 0x1700]

SLAVE_EEPROM, SLAVE_EXTENSION, SLAVE_MOTIONPLUS, SLAVE_CAMERA = 0x50, 0x52, 0x53, 0x58  # [DW]

NUNCHUK_ID = bytes.fromhex("0000a4200000")  # at 0xA400FA once initialised [K, WU]
MOTIONPLUS_INACTIVE_ID = bytes.fromhex("0000a6200005")  # at 0xA600FA [K wiimote_cmd_read_mp]

#: First 0x2A bytes of a genuine Wii Remote's EEPROM: IR calibration at 0x00 (+ copy at 0x0B) and
#: accelerometer calibration at 0x16 (+ backup at 0x20). Source: xwiimote doc/eeprom.dump @4df713d
#: (fixtures/wiimote/xwiimote_eeprom.dump), MIT licence (data/LICENSE-xwiimote-MIT.txt). The rest of
#: the dump up to 0x16FF is zero apart from a few bytes near 0x16D0 that nothing documents.
XWIIMOTE_EEPROM_HEAD = bytes.fromhex(
    "88858b8b8a973f308c39cd"  # 0x00 IR block (checksum valid, PROTOCOL §1.6)
    "88858b8b8a973f308c39cd"  # 0x0B IR copy
    "848286309f9d9f02402e"  # 0x16 accel: zero (531,520,536), 1 g (636,628,638)
    "848286309f9d9f02402e"  # 0x20 accel backup
)

ACCEL_ZERO_DEFAULT = (531, 520, 536)  # xwiimote dump, used when no EEPROM block is valid
ACCEL_ONE_G_DEFAULT = (636, 628, 638)

#: **[model]** A plausible Nunchuk: zero ≈ 512 + small offsets, 1 g ≈ +204 counts (10-bit).
NUNCHUK_ZERO_RAW = (514, 509, 517)
NUNCHUK_ONE_G_RAW = (718, 713, 721)
NUNCHUK_STICK_CAL = (0xE4, 0x1C, 0x81, 0xE2, 0x1E, 0x7F)  # SXmax SXmin SXc SYmax SYmin SYc

IR_FILL = 0xFF  # IR camera off: its bytes read 0xFF [model, like "ext bytes 0xFF" in §1.4]
REPLY_DELAY_S = 0.001  # **[model]** device-side time to answer 0x15 / ack a report
WRITE_DELAY_S = 0.002  # **[model]** an I²C/EEPROM write before its 0x22


def accel_calibration_block(
    zero_raw: Sequence[int], one_g_raw: Sequence[int], vm: int = 0x40
) -> bytes:
    """10-byte EEPROM accel block ``X0 Y0 Z0 L0 X1 Y1 Z1 L1 VM CK`` (PROTOCOL §1.6)."""
    out = bytearray()
    for point in (zero_raw, one_g_raw):
        x, y, z = (int(v) for v in point)
        out += bytes((x >> 2, y >> 2, z >> 2, ((x & 3) << 4) | ((y & 3) << 2) | (z & 3)))
    out.append(vm & 0xFF)
    out.append((sum(out) + 0x55) & 0xFF)  # CK = (sum 0..8 + 0x55) & 0xFF [WB, DW]
    return bytes(out)


def nunchuk_calibration_block(
    zero_raw: Sequence[int] = NUNCHUK_ZERO_RAW,
    one_g_raw: Sequence[int] = NUNCHUK_ONE_G_RAW,
    stick: Sequence[int] = NUNCHUK_STICK_CAL,
) -> bytes:
    """16-byte Nunchuk block at 0xA40020 with CK1/CK2 (PROTOCOL §1.7)."""
    out = bytearray(accel_calibration_block(zero_raw, one_g_raw)[:8])
    out += bytes(int(v) & 0xFF for v in stick)
    ck1 = (sum(out) + 0x55) & 0xFF  # CK1 = sum(0..13) + 0x55, CK2 = CK1 + 0x55 [DC]
    out += bytes((ck1, (ck1 + 0x55) & 0xFF))
    return bytes(out)


def default_eeprom() -> bytearray:
    """A 0x1700-byte EEPROM starting with the genuine xwiimote calibration blocks."""
    eeprom = bytearray(EEPROM_SIZE)
    eeprom[: len(XWIIMOTE_EEPROM_HEAD)] = XWIIMOTE_EEPROM_HEAD
    return eeprom


def decode_points(block: bytes) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """Zero and 1 g raw points of an accel calibration block (first 8 bytes)."""
    points = []
    for off in (0, 4):
        lsb = block[off + 3]
        points.append(
            (
                (block[off] << 2) | ((lsb >> 4) & 3),
                (block[off + 1] << 2) | ((lsb >> 2) & 3),
                (block[off + 2] << 2) | (lsb & 3),
            )
        )
    return points[0], points[1]


def sensor_calibration(
    eeprom: bytes | bytearray,
) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """What the physical accelerometer really does: the first valid EEPROM block, as Nintendo's
    library picks it (PROTOCOL §1.6); so a corrupted primary block still leaves a true backup."""
    for off in (0x16, 0x20):
        block = bytes(eeprom[off : off + 10])
        if len(block) == 10 and (sum(block[:9]) + 0x55) & 0xFF == block[9]:
            zero, one = decode_points(block)
            if all(o != z for o, z in zip(one, zero)):
                return zero, one
    return ACCEL_ZERO_DEFAULT, ACCEL_ONE_G_DEFAULT


def default_accel_source(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Both devices lying flat at rest: +1 g along z."""
    return (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)

