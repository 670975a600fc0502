"""Wii Remote input reports: hidraw bytes ``[report_id, payload...]`` -> frozen dataclasses.

Pure decoding, no I/O. Layouts are from PROTOCOL.md §1.4/§1.5 (xwiimote ``doc/PROTOCOL`` [XP],
the kernel's ``hid-wiimote-core.c`` [K] and Dolphin's ``WiimoteReport.h`` [DW]).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import Final, TypeAlias

from wiimocapd.errors import (
    ReportError,
    ShortReportError,
    UnknownReportError,
)

__all__ = [
    "ACCEL_REPORT_TYPES",
    "EXTENSION_REPORT_TYPES",
    "INPUT_PAYLOAD_LEN",
    "OUTPUT_PAYLOAD_LEN",
    "AckReport",
    "Buttons",
    "CoreAccelExtReport",
    "CoreAccelIrExtReport",
    "CoreAccelIrReport",
    "CoreAccelReport",
    "CoreExtReport",
    "CoreIrExtReport",
    "CoreReport",
    "ExtReport",
    "InputReport",
    "InterleavedReport",
    "ReadDataReport",
    "ReportId",
    "StatusReport",
    "Vec3i",
    "decode_accel",
    "decode_buttons",
    "parse_input",
]

Vec3i: TypeAlias = tuple[int, int, int]


class ReportId(IntEnum):
    """Every report id of the Wii Remote, so code says ``ReportId.STATUS`` instead of ``0x20``."""

    # output reports (host -> remote) [XP, DW]
    RUMBLE = 0x10
    LEDS = 0x11
    SET_MODE = 0x12
    IR_ENABLE = 0x13
    SPEAKER_ENABLE = 0x14
    REQUEST_STATUS = 0x15
    WRITE_MEMORY = 0x16
    READ_MEMORY = 0x17
    SPEAKER_DATA = 0x18
    SPEAKER_MUTE = 0x19
    IR_ENABLE2 = 0x1A
    # input reports (remote -> host) [XP]
    STATUS = 0x20
    READ_DATA = 0x21
    ACK = 0x22
    CORE = 0x30
    CORE_ACCEL = 0x31
    CORE_EXT8 = 0x32
    CORE_ACCEL_IR12 = 0x33
    CORE_EXT19 = 0x34
    CORE_ACCEL_EXT16 = 0x35
    CORE_IR10_EXT9 = 0x36
    CORE_ACCEL_IR10_EXT6 = 0x37
    EXT21 = 0x3D
    INTERLEAVED1 = 0x3E
    INTERLEAVED2 = 0x3F
    # alias used in STYLE.md; same member as CORE_ACCEL_EXT16
    CORE_ACCEL_EXT = 0x35


# Payload lengths (without the id byte) from the remote's own HID descriptor [XE rdesc.dump].
INPUT_PAYLOAD_LEN: dict[int, int] = {
    ReportId.STATUS: 6,
    ReportId.READ_DATA: 21,
    ReportId.ACK: 4,
    ReportId.CORE: 2,
    ReportId.CORE_ACCEL: 5,
    ReportId.CORE_EXT8: 10,
    ReportId.CORE_ACCEL_IR12: 17,
    ReportId.CORE_EXT19: 21,
    ReportId.CORE_ACCEL_EXT16: 21,
    ReportId.CORE_IR10_EXT9: 21,
    ReportId.CORE_ACCEL_IR10_EXT6: 21,
    ReportId.EXT21: 21,
    ReportId.INTERLEAVED1: 21,
    ReportId.INTERLEAVED2: 21,
}
OUTPUT_PAYLOAD_LEN: dict[int, int] = {
    ReportId.RUMBLE: 1,
    ReportId.LEDS: 1,
    ReportId.SET_MODE: 2,
    ReportId.IR_ENABLE: 1,
    ReportId.SPEAKER_ENABLE: 1,
    ReportId.REQUEST_STATUS: 1,
    ReportId.WRITE_MEMORY: 21,
    ReportId.READ_MEMORY: 6,
    ReportId.SPEAKER_DATA: 21,
    ReportId.SPEAKER_MUTE: 1,
    ReportId.IR_ENABLE2: 1,
}

BUTTON_BYTES = 2  # "BB BB" starts every input report except 0x3d [XP]
# ~0x6060 [DW BUTTON_MASK]: the 0x60 bits of both bytes carry accel LSBs; B0 bit 7 is unused too
BUTTON_MASK = 0xFFFF & ~0x6060 & ~0x8000
READ_DATA_HEADER = 5  # BB BB SE AH AL before the data bytes of 0x21 [XP]
READ_DATA_MAX_DATA = 16  # size nibble + 1 [XP]

# 0x20 LF flag byte [XP, DW InputReportStatus]
STATUS_BATTERY_LOW = 0x01
STATUS_EXTENSION = 0x02
STATUS_SPEAKER = 0x04
STATUS_IR = 0x08
STATUS_LED_SHIFT = 4
# Full battery: raw 0xC8, as Dolphin (MAX_BATTERY_LEVEL "based on testing, old WiiLi.org docs,
# and WiiUse") and wiiuse (raw / 0xC8) scale it; fresh cells read about 0xC0-0xD0, so the
# kernel's raw * 100 / 255 never shows a full remote. Higher readings are clamped to full.
BATTERY_FULL_RAW = 0xC8


class Buttons(IntFlag):
    """Core buttons as the 16-bit big-endian ``BB BB`` word (WiiBrew/wiiuse bit order) [XP]."""

    NONE = 0
    TWO = 0x0001
    ONE = 0x0002
    B = 0x0004
    A = 0x0008
    MINUS = 0x0010
    HOME = 0x0080
    LEFT = 0x0100
    RIGHT = 0x0200
    DOWN = 0x0400
    UP = 0x0800
    PLUS = 0x1000


@dataclass(frozen=True)
class StatusReport:
    """0x20: battery and extension flag; sent unsolicited on extension (un)plug [XP, K]."""

    buttons: Buttons
    battery_low: bool
    extension_connected: bool
    speaker: bool
    ir: bool
    leds: int  # 4-bit mask, bit 0 = LED1
    battery: int  # raw 0..255

    @property
    def battery_fraction(self) -> float:
        """Battery level 0..1: raw / 0xC8, clamped (Dolphin's and wiiuse's scale)."""
        return min(1.0, self.battery / BATTERY_FULL_RAW)


@dataclass(frozen=True)
class ReadDataReport:
    """0x21: one <=16-byte chunk of a memory read; the address is only its low 16 bits [XP, K]."""

    buttons: Buttons
    size: int  # 1..16, from the high nibble
    error: int  # low nibble: 0 ok, 4 busy, 7 NACK, 8 invalid address [DK]
    address_low16: int
    data: bytes  # exactly ``size`` bytes when error == 0


@dataclass(frozen=True)
class AckReport:
    """0x22: result of an output report (always sent for 0x16 writes) [XP, K handler_return]."""

    buttons: Buttons
    report_id: int  # the acknowledged output report id
    error: int


@dataclass(frozen=True)
class CoreReport:
    """0x30: buttons only (the power-up mode)."""

    report_id: ReportId
    buttons: Buttons


@dataclass(frozen=True)
class CoreAccelReport:
    """0x31: buttons + 10-bit accelerometer, the mode without an extension."""

    report_id: ReportId
    buttons: Buttons
    accel: Vec3i


@dataclass(frozen=True)
class CoreExtReport:
    """0x32 (8 ext bytes) / 0x34 (19 ext bytes)."""

    report_id: ReportId
    buttons: Buttons
    extension: bytes


@dataclass(frozen=True)
class CoreAccelIrReport:
    """0x33: buttons + accel + 12 extended-format IR bytes."""

    report_id: ReportId
    buttons: Buttons
    accel: Vec3i
    ir: bytes


@dataclass(frozen=True)
class CoreAccelExtReport:
    """0x35: buttons + accel + 16 extension bytes, the mode for Wii Remote + Nunchuk [K DRM_KAE]."""

    report_id: ReportId
    buttons: Buttons
    accel: Vec3i
    extension: bytes


@dataclass(frozen=True)
class CoreIrExtReport:
    """0x36: buttons + 10 IR bytes + 9 extension bytes."""

    report_id: ReportId
    buttons: Buttons
    ir: bytes
    extension: bytes


@dataclass(frozen=True)
class CoreAccelIrExtReport:
    """0x37: buttons + accel + 10 IR bytes + 6 extension bytes (Dolphin's fixed mode) [DC]."""

    report_id: ReportId
    buttons: Buttons
    accel: Vec3i
    ir: bytes
    extension: bytes


@dataclass(frozen=True)
class ExtReport:
    """0x3d: 21 extension bytes and nothing else (no buttons) [XP]."""

    report_id: ReportId
    extension: bytes


@dataclass(frozen=True)
class InterleavedReport:
    """0x3e/0x3f: half of the interleaved full-IR pair; ``accel_byte`` is AX (0x3e) or AY (0x3f)."""

    report_id: ReportId
    buttons: Buttons
    accel_byte: int
    ir: bytes


InputReport: TypeAlias = (
    StatusReport
    | ReadDataReport
    | AckReport
    | CoreReport
    | CoreAccelReport
    | CoreExtReport
    | CoreAccelIrReport
    | CoreAccelExtReport
    | CoreIrExtReport
    | CoreAccelIrExtReport
    | ExtReport
    | InterleavedReport
)

# for isinstance(): reports that carry the 10-bit accelerometer / extension bytes
ACCEL_REPORT_TYPES = (CoreAccelReport, CoreAccelIrReport, CoreAccelExtReport, CoreAccelIrExtReport)
EXTENSION_REPORT_TYPES = (CoreExtReport, CoreAccelExtReport, CoreIrExtReport, CoreAccelIrExtReport,
                          ExtReport)


#: Every ``Buttons`` value by its word (made on first sight; at most 2**11 masked words): an
#: IntFlag call costs more than the rest of a report's decoding.
_BUTTONS: dict[int, Buttons] = {}
_REPORT_IDS: Final = {int(r): r for r in ReportId}


def decode_buttons(p: bytes) -> Buttons:
    """The core buttons of a payload starting ``BB BB`` [XP] (one object per word)."""
    word = ((p[0] << 8) | p[1]) & BUTTON_MASK
    b = _BUTTONS.get(word)
    if b is None:
        b = _BUTTONS[word] = Buttons(word)
    return b


def decode_accel(p: bytes) -> Vec3i:
    """Raw 10-bit accel from a payload starting ``BB BB AX AY AZ`` (PROTOCOL §1.5, K, DW)."""
    # B0 bits 6..5 = x bits 1..0; B1 bit 5 = y bit 1; B1 bit 6 = z bit 1 [K wiimod_accel_in_accel]
    x = (p[2] << 2) | ((p[0] >> 5) & 0x03)
    y = (p[3] << 2) | ((p[1] >> 4) & 0x02)
    z = (p[4] << 2) | ((p[1] >> 5) & 0x02)
    return (x, y, z)


def _check_length(rid: int, p: bytes) -> bytes:
    """The payload cut to its layout's length. Extra bytes are padding and are ignored, as the
    kernel (a handler takes any report longer than its size) and Dolphin do: clones pad their
    reports, and some stacks hand out 22-byte buffers for every report [K wiimote_hid_event]."""
    expected = INPUT_PAYLOAD_LEN[rid]
    if len(p) < expected:
        raise ShortReportError(
            f"report 0x{rid:02x}: expected {expected} payload bytes, got {len(p)}", rid
        )
    return p[:expected]


def _parse_read_data(p: bytes) -> ReadDataReport:
    rid = ReportId.READ_DATA
    p = p[: INPUT_PAYLOAD_LEN[rid]]  # padding beyond the 21 payload bytes is ignored
    if len(p) < READ_DATA_HEADER:
        raise ShortReportError(
            f"report 0x21: need {READ_DATA_HEADER} header bytes, got {len(p)}", rid
        )
    size = (p[2] >> 4) + 1
    error = p[2] & 0x0F
    # Clones send 0x21 without the zero padding (WiiChinaHook capture): accept any payload that
    # still holds all ``size`` data bytes. Error replies carry no data, so the header suffices.
    if error == 0 and len(p) < READ_DATA_HEADER + size:
        raise ShortReportError(
            f"report 0x21: size {size} needs {READ_DATA_HEADER + size} payload bytes, got {len(p)}",
            rid,
        )
    return ReadDataReport(
        buttons=decode_buttons(p),
        size=size,
        error=error,
        address_low16=(p[3] << 8) | p[4],
        data=bytes(p[READ_DATA_HEADER : READ_DATA_HEADER + size]),
    )


def parse_input(data: bytes) -> InputReport:
    """Decode one hidraw read ``[report_id, payload...]``; every failure is a ReportError."""
    data = bytes(data)
    if not data:
        raise ShortReportError("empty report", None)
    rid, p = data[0], data[1:]
    if rid not in INPUT_PAYLOAD_LEN:
        raise UnknownReportError(f"report 0x{rid:02x}: not an input report id", rid)
    if rid == ReportId.READ_DATA:
        return _parse_read_data(p)
    p = _check_length(rid, p)
    report_id = _REPORT_IDS[rid]
    if rid == ReportId.STATUS:
        flags = p[2]
        return StatusReport(
            buttons=decode_buttons(p),
            battery_low=bool(flags & STATUS_BATTERY_LOW),
            extension_connected=bool(flags & STATUS_EXTENSION),
            speaker=bool(flags & STATUS_SPEAKER),
            ir=bool(flags & STATUS_IR),
            leds=flags >> STATUS_LED_SHIFT,
            battery=p[5],
        )
    if rid == ReportId.ACK:
        return AckReport(buttons=decode_buttons(p), report_id=p[2], error=p[3])
    if rid == ReportId.EXT21:
        return ExtReport(report_id, bytes(p))
    buttons = decode_buttons(p)
    if rid == ReportId.CORE:
        return CoreReport(report_id, buttons)
    if rid == ReportId.CORE_ACCEL:
        return CoreAccelReport(report_id, buttons, decode_accel(p))
    if rid in (ReportId.CORE_EXT8, ReportId.CORE_EXT19):
        return CoreExtReport(report_id, buttons, bytes(p[2:]))
    if rid == ReportId.CORE_ACCEL_IR12:
        return CoreAccelIrReport(report_id, buttons, decode_accel(p), bytes(p[5:17]))
    if rid == ReportId.CORE_ACCEL_EXT16:
        return CoreAccelExtReport(report_id, buttons, decode_accel(p), bytes(p[5:21]))
    if rid == ReportId.CORE_IR10_EXT9:
        return CoreIrExtReport(report_id, buttons, bytes(p[2:12]), bytes(p[12:21]))
    if rid == ReportId.CORE_ACCEL_IR10_EXT6:
        return CoreAccelIrExtReport(
            report_id, buttons, decode_accel(p), bytes(p[5:15]), bytes(p[15:21])
        )
    if rid in (ReportId.INTERLEAVED1, ReportId.INTERLEAVED2):
        return InterleavedReport(report_id, buttons, p[2], bytes(p[3:21]))
    # every id in INPUT_PAYLOAD_LEN is handled above; keep the contract if one is added later
    raise ReportError(f"report 0x{rid:02x}: no decoder", rid)
