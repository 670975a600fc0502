"""Accelerometer calibration blocks (Wii Remote EEPROM, Nunchuk registers) and raw -> g.

Pure. Formats from PROTOCOL.md §1.6/§1.7 [WB, DW ``AccelCalibrationPoint``, DC, WU nunchuk.c].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wiimocapd.errors import CalibrationError

__all__ = [
    "DEFAULT_NUNCHUK",
    "DEFAULT_WIIMOTE",
    "NUNCHUK_BLOCK_SIZE",
    "WIIMOTE_BLOCK_SIZE",
    "AccelCalibration",
    "CalibrationSource",
    "choose_wiimote_calibration",
    "encode_nunchuk_calibration",
    "encode_wiimote_calibration",
    "is_blank",
    "parse_nunchuk_calibration",
    "parse_wiimote_calibration",
]

CalibrationSource: TypeAlias = Literal["eeprom_0x16", "eeprom_0x20", "nunchuk", "default"]
Vec3i: TypeAlias = tuple[int, int, int]

WIIMOTE_BLOCK_SIZE = 10  # X0 Y0 Z0 L0 X1 Y1 Z1 L1 VM CK [WB, DW]
NUNCHUK_BLOCK_SIZE = 16  # X0 Y0 Z0 L0 X1 Y1 Z1 L1 SXmax SXmin SXc SYmax SYmin SYc CK1 CK2 [WU, WL]
CHECKSUM_SEED = 0x55  # CK = (sum + 0x55) & 0xFF [WB, Dolphin UpdateCalibrationDataChecksum]
WIIMOTE_CHECKED_BYTES = 9  # CK covers bytes 0..8
NUNCHUK_CHECKED_BYTES = 14  # CK1 covers bytes 0..13, CK2 = CK1 + 0x55 [DC]
DEFAULT_VM = 0x40  # "volume 7 bits + motor bit": 0x40 on every remote checked [WB, XE]
BLANK_BYTE = 0xFF  # registers read back 0xFF while the extension is not ready [K, WU nunchuk.c]
LSB_BITS = 2
LSB_MASK = 0x03
RAW_MAX = 0x3FF  # 10-bit counts

ZERO_G_NOMINAL = 512  # 0x200 "is returned on no movement" [K wiimod_accel_in_accel]
# 1 g = 104 counts above zero for the Wii Remote: the clone block of PROTOCOL §1.6
# (0x9a<<2 - 0x80<<2 = 616 - 512); genuine blocks there span 102..111 (xwiimote 105/108/102,
# WiiBrew 106/105/111), so 104 is within a few percent of each axis.
WIIMOTE_ONE_G_SPAN = 104
# Nunchuk fallback: "typical values pulled from physical Nunchuk", zero 0x80 and 1 g 0xB3 in the
# 8-bit (upper) units of the calibration block, i.e. 512 and 716 in 10-bit counts [Dolphin
# WiimoteEmu/Extension/Nunchuk.h ACCEL_ZERO_G / ACCEL_ONE_G, used as value << 2].
NUNCHUK_ZERO_G_8BIT, NUNCHUK_ONE_G_8BIT = 0x80, 0xB3
NUNCHUK_ZERO_G = NUNCHUK_ZERO_G_8BIT << LSB_BITS
NUNCHUK_ONE_G = NUNCHUK_ONE_G_8BIT << LSB_BITS

# Sanity limits for a parsed block (checksums pass on garbage such as all-equal bytes too).
# Zero must be near mid-scale; the 1 g span must be positive and plausible. The lower bound of
# 50 counts is the brief's "insane" threshold; genuine spans are ~105 (remote) and ~200 (Nunchuk).
ZERO_MIN, ZERO_MAX = ZERO_G_NOMINAL - 200, ZERO_G_NOMINAL + 200
SPAN_MIN, SPAN_MAX = 50, 400


@dataclass(frozen=True)
class AccelCalibration:
    """Two-point accelerometer calibration: raw 10-bit counts at 0 g and at +1 g per axis."""

    zero: Vec3i
    one_g: Vec3i
    source: CalibrationSource
    checksum_ok: bool

    def __post_init__(self) -> None:
        if any(o == z for o, z in zip(self.one_g, self.zero, strict=True)):
            raise ValueError(f"one_g {self.one_g} equals zero {self.zero} on some axis")

    def to_g(self, raw_xyz: tuple[int, int, int]) -> tuple[float, float, float]:
        """Raw counts -> g per axis: (raw - zero) / (one_g - zero) [DC GetNormalizedValue]."""
        zx, zy, zz = self.zero
        ox, oy, oz = self.one_g
        x, y, z = raw_xyz
        return ((x - zx) / (ox - zx), (y - zy) / (oy - zy), (z - zz) / (oz - zz))

    def to_g_array(self, raw: ArrayLike) -> NDArray[np.float64]:
        """Vectorised :meth:`to_g`.

        Parameters
        ----------
        raw : array_like of shape (..., 3)
            Raw 10-bit counts, last axis x, y, z.

        Returns
        -------
        ndarray of shape (..., 3)
            Acceleration in g.
        """
        arr = np.asarray(raw, dtype=np.float64)
        if arr.shape[-1:] != (3,):
            raise ValueError(f"raw must have shape (..., 3), got {arr.shape}")
        zero = np.asarray(self.zero, dtype=np.float64)
        span = np.asarray(self.one_g, dtype=np.float64) - zero
        return (arr - zero) / span


DEFAULT_WIIMOTE = AccelCalibration(
    zero=(ZERO_G_NOMINAL,) * 3,
    one_g=(ZERO_G_NOMINAL + WIIMOTE_ONE_G_SPAN,) * 3,
    source="default",
    checksum_ok=False,
)
DEFAULT_NUNCHUK = AccelCalibration(
    zero=(NUNCHUK_ZERO_G,) * 3, one_g=(NUNCHUK_ONE_G,) * 3, source="default", checksum_ok=False
)


def _checksum(data: bytes) -> int:
    return (sum(data) + CHECKSUM_SEED) & 0xFF


def _unpack_point(b: bytes) -> Vec3i:
    """``X Y Z L`` -> 10-bit (x, y, z); L = ``--XXYYZZ`` holds the two LSBs of each [WB, DW]."""
    lsb = b[3]
    return (
        (b[0] << LSB_BITS) | ((lsb >> 4) & LSB_MASK),
        (b[1] << LSB_BITS) | ((lsb >> 2) & LSB_MASK),
        (b[2] << LSB_BITS) | (lsb & LSB_MASK),
    )


def _pack_point(v: Vec3i) -> bytes:
    if any(not 0 <= c <= RAW_MAX for c in v):
        raise ValueError(f"calibration counts must be 0..{RAW_MAX}, got {v}")
    x, y, z = v
    lsb = ((x & LSB_MASK) << 4) | ((y & LSB_MASK) << 2) | (z & LSB_MASK)
    return bytes([x >> LSB_BITS, y >> LSB_BITS, z >> LSB_BITS, lsb])


def _sanity_problem(zero: Vec3i, one_g: Vec3i) -> str | None:
    for axis, z, o in zip("xyz", zero, one_g, strict=True):
        if not ZERO_MIN <= z <= ZERO_MAX:
            return f"{axis} zero {z} outside {ZERO_MIN}..{ZERO_MAX}"
        if not SPAN_MIN <= o - z <= SPAN_MAX:
            return f"{axis} 1 g span {o - z} outside {SPAN_MIN}..{SPAN_MAX}"
    return None


def is_blank(block: bytes) -> bool:
    """True if every byte is 0xFF: the extension has not finished initialising [K, WU]."""
    return len(block) > 0 and all(b == BLANK_BYTE for b in block)


def parse_wiimote_calibration(
    block10: bytes, source: CalibrationSource = "eeprom_0x16"
) -> AccelCalibration:
    """Decode the 10-byte EEPROM block; CalibrationError on bad length, checksum or values."""
    block = bytes(block10)
    if len(block) != WIIMOTE_BLOCK_SIZE:
        raise CalibrationError(
            f"Wii Remote calibration: expected {WIIMOTE_BLOCK_SIZE} bytes, got {len(block)}"
        )
    expected = _checksum(block[:WIIMOTE_CHECKED_BYTES])
    if block[WIIMOTE_CHECKED_BYTES] != expected:
        raise CalibrationError(
            f"Wii Remote calibration: checksum 0x{block[9]:02x}, expected 0x{expected:02x}"
        )
    zero, one_g = _unpack_point(block[0:4]), _unpack_point(block[4:8])
    problem = _sanity_problem(zero, one_g)
    if problem is not None:
        raise CalibrationError(f"Wii Remote calibration: {problem}")
    return AccelCalibration(zero=zero, one_g=one_g, source=source, checksum_ok=True)


def choose_wiimote_calibration(
    primary: bytes | None, backup: bytes | None = None
) -> AccelCalibration:
    """Block at 0x16 if valid, else the 0x20 backup, else defaults (Nintendo's rule [WB])."""
    candidates: tuple[tuple[bytes | None, CalibrationSource], ...] = (
        (primary, "eeprom_0x16"),
        (backup, "eeprom_0x20"),
    )
    for block, source in candidates:
        if block is None:
            continue
        try:
            return parse_wiimote_calibration(block, source)
        except CalibrationError:
            continue
    return DEFAULT_WIIMOTE


def encode_wiimote_calibration(
    zero: Vec3i, one_g: Vec3i, vm: int = DEFAULT_VM, *, checksum: int | None = None
) -> bytes:
    """Build a 10-byte EEPROM block (inverse of the parser); ``checksum`` overrides CK for tests."""
    body = _pack_point(zero) + _pack_point(one_g) + bytes([vm & 0xFF])
    return body + bytes([_checksum(body) if checksum is None else checksum & 0xFF])


def parse_nunchuk_calibration(block16: bytes, *, fallback: bool = True) -> AccelCalibration:
    """Decode the 16-byte Nunchuk block at 0xA40020.

    Checksums CK1 = sum(0..13) + 0x55 and CK2 = CK1 + 0x55 (both & 0xFF) [DC]. A failed checksum,
    insane values ("genuine Nunchuks have been observed with min and max values of zero" [DC]) or
    an all-0xFF block give :data:`DEFAULT_NUNCHUK`-valued calibration with ``source="default"``
    and ``checksum_ok`` telling whether the checksums passed; with ``fallback=False`` they raise
    CalibrationError instead. A block of the wrong length always raises CalibrationError.
    """
    block = bytes(block16)
    if len(block) != NUNCHUK_BLOCK_SIZE:
        raise CalibrationError(
            f"Nunchuk calibration: expected {NUNCHUK_BLOCK_SIZE} bytes, got {len(block)}"
        )
    ck1 = _checksum(block[:NUNCHUK_CHECKED_BYTES])
    ck2 = (ck1 + CHECKSUM_SEED) & 0xFF
    checksum_ok = block[14] == ck1 and block[15] == ck2
    zero, one_g = _unpack_point(block[0:4]), _unpack_point(block[4:8])
    if is_blank(block):
        problem: str | None = "all 0xFF (extension not ready)"
    elif not checksum_ok:
        problem = f"checksums 0x{block[14]:02x} 0x{block[15]:02x}, expected 0x{ck1:02x} 0x{ck2:02x}"
    else:
        problem = _sanity_problem(zero, one_g)
    if problem is None:
        return AccelCalibration(zero=zero, one_g=one_g, source="nunchuk", checksum_ok=True)
    if not fallback:
        raise CalibrationError(f"Nunchuk calibration: {problem}")
    return AccelCalibration(
        zero=DEFAULT_NUNCHUK.zero,
        one_g=DEFAULT_NUNCHUK.one_g,
        source="default",
        checksum_ok=checksum_ok,
    )


def encode_nunchuk_calibration(
    zero: Vec3i,
    one_g: Vec3i,
    stick: tuple[int, int, int, int, int, int] = (0xE0, 0x20, 0x80, 0xE0, 0x20, 0x80),
    *,
    checksums: tuple[int, int] | None = None,
) -> bytes:
    """Build a 16-byte Nunchuk block; ``stick`` = SXmax SXmin SXc SYmax SYmin SYc (8-bit)."""
    body = _pack_point(zero) + _pack_point(one_g) + bytes(s & 0xFF for s in stick)
    if len(body) != NUNCHUK_CHECKED_BYTES:
        raise ValueError(f"stick must have 6 values, got {len(stick)}")
    if checksums is None:
        ck1 = _checksum(body)
        checksums = (ck1, (ck1 + CHECKSUM_SEED) & 0xFF)
    return body + bytes([checksums[0] & 0xFF, checksums[1] & 0xFF])
