"""Wii Remote output reports: encoders that return the exact bytes to hand to hidraw ``write``.

Pure, no I/O. Layouts are from PROTOCOL.md §1.2/§1.3 [XP, DW, K]. Every encoder takes a
``rumble`` flag because any report with bit 0x01 of byte 1 clear stops the motor [XP, K
``wiiproto_keep_rumble``, DC ``QueueReport``]: the session keeps the rumble state and passes it.
"""

from __future__ import annotations

from wiimocapd.wiimote.reports import INPUT_PAYLOAD_LEN, OUTPUT_PAYLOAD_LEN, ReportId

__all__ = [
    "EEPROM_CALIBRATION",
    "EEPROM_CALIBRATION_BACKUP",
    "EXT_CALIBRATION",
    "EXT_CALIBRATION_SIZE",
    "EXT_ID",
    "EXT_ID_SIZE",
    "EXT_INIT1",
    "EXT_INIT1_VALUE",
    "EXT_INIT2",
    "EXT_INIT2_VALUE",
    "MOTIONPLUS_ID",
    "REGISTER_SPACE_START",
    "WIIMOTE_CALIBRATION_SIZE",
    "enable_ir",
    "enable_ir2",
    "enable_speaker",
    "is_register_address",
    "mute_speaker",
    "read_memory",
    "request_status",
    "set_leds",
    "set_mode",
    "set_rumble",
    "slot_leds",
    "speaker_data",
    "write_memory",
]

# Byte-1 flag bits [XP, DW]
FLAG_RUMBLE = 0x01
FLAG_ACK = 0x02  # ask for a 0x22 acknowledgement
# 0x04: continuous (0x12), on (0x13/0x14/0x1a), mute (0x19), register space (0x16/0x17)
FLAG_ENABLE = 0x04
LED_SHIFT = 4  # LED1..4 = 0x10/0x20/0x40/0x80 in 0x11 [XP]
SPEAKER_LEN_SHIFT = 3  # 0x18: data length << 3 [XP]

# Memory map (PROTOCOL §1.6, §1.7)
EEPROM_CALIBRATION = 0x0016  # 10-byte accel calibration [WB, DW]
EEPROM_CALIBRATION_BACKUP = 0x0020  # its backup copy (confirmed by the xwiimote dump [XE])
WIIMOTE_CALIBRATION_SIZE = 10
EXT_INIT1 = 0xA400F0  # write 0x55: init without encryption [K wiimote_cmd_init_ext]
EXT_INIT1_VALUE = 0x55
EXT_INIT2 = 0xA400FB  # then write 0x00 [K]
EXT_INIT2_VALUE = 0x00
EXT_ID = 0xA400FA  # 6-byte extension id [K wiimote_cmd_read_ext]
EXT_ID_SIZE = 6
EXT_CALIBRATION = 0xA40020  # 16-byte Nunchuk calibration [WU WM_EXP_MEM_CALIBR]
EXT_CALIBRATION_SIZE = 16
MOTIONPLUS_ID = 0xA600FA  # read only; never write 0xA600FE (activates MotionPlus) [K, §0.6]
REGISTER_SPACE_START = 0xA00000  # I2C/register space: 0xA4 = extension, 0xA6 = M+, 0xB0 = IR [DW]

MAX_ADDRESS = 0xFFFFFF  # 3 address bytes A2 A1 A0 [XP]
MAX_WRITE_SIZE = 16  # SZ <= 16 per 0x16 [XP, DC WriteData splits >16]
MAX_READ_SIZE = 0xFFFF  # S1 S0 is 16-bit [XP]
MAX_SPEAKER_DATA = 20  # 0x18 payload 21 = flags + 20 samples [XE rdesc]
N_LEDS = 4
# Slot >= 4 LED patterns: every 4-LED mask with >= 2 LEDs lit, so none repeats slots 0..3 (one LED
# each, Dolphin's 1<<slot [DR]) and none is all-off ("makes connection status confusing" [DR]).
MULTI_LED_PATTERNS = tuple(m for m in range(1, 1 << N_LEDS) if bin(m).count("1") >= 2)
DATA_MODES = frozenset(rid for rid in INPUT_PAYLOAD_LEN if rid >= ReportId.CORE)


def _r(rumble: bool) -> int:
    return FLAG_RUMBLE if rumble else 0


def is_register_address(address: int) -> bool:
    """True for register/I2C-space addresses (>= 0xA00000), which need the 0x04 space flag [DW]."""
    return address >= REGISTER_SPACE_START


def _address_bytes(address: int) -> bytes:
    if not 0 <= address <= MAX_ADDRESS:
        raise ValueError(f"address must be 0..0x{MAX_ADDRESS:06x}, got 0x{address:x}")
    return address.to_bytes(3, "big")


def _space_flag(address: int, register: bool | None) -> int:
    use_register = is_register_address(address) if register is None else register
    return FLAG_ENABLE if use_register else 0


def set_rumble(on: bool) -> bytes:
    """0x10: switch the rumble motor (no other side effect) [XP]."""
    return bytes([ReportId.RUMBLE, _r(on)])


def slot_leds(slot: int) -> int:
    """4-bit LED mask (bit 0 = LED1) that tells the user which slot a remote is."""
    if slot < 0:
        raise ValueError(f"slot must be >= 0, got {slot}")
    if slot < N_LEDS:
        return 1 << slot  # Dolphin: LED = 1 << slot [DR, DC]
    return MULTI_LED_PATTERNS[(slot - N_LEDS) % len(MULTI_LED_PATTERNS)]


def set_leds(leds: int | None = None, *, slot: int | None = None, rumble: bool = False) -> bytes:
    """0x11: light LEDs from a 4-bit mask (bit 0 = LED1) or the pattern of ``slot``."""
    if (leds is None) == (slot is None):
        raise ValueError("give exactly one of leds (mask) or slot")
    mask = slot_leds(slot) if slot is not None else leds
    assert mask is not None
    if not 0 <= mask < (1 << N_LEDS):
        raise ValueError(f"leds mask must be 0..15, got {mask}")
    return bytes([ReportId.LEDS, (mask << LED_SHIFT) | _r(rumble)])


def set_mode(
    mode: int, continuous: bool = True, ack: bool = False, *, rumble: bool = False
) -> bytes:
    """0x12: choose the data report (0x30..0x3f); continuous, else reports come only on change."""
    if mode not in DATA_MODES:
        raise ValueError(f"mode must be a data report id 0x30..0x3f, got 0x{mode:02x}")
    flags = (FLAG_ENABLE if continuous else 0) | (FLAG_ACK if ack else 0) | _r(rumble)
    return bytes([ReportId.SET_MODE, flags, mode])


def _on_off(report_id: ReportId, on: bool, rumble: bool) -> bytes:
    return bytes([report_id, (FLAG_ENABLE if on else 0) | _r(rumble)])


def enable_ir(on: bool, *, rumble: bool = False) -> bytes:
    """0x13: IR camera enable 1 (full IR set-up also needs register writes; unused here) [XP]."""
    return _on_off(ReportId.IR_ENABLE, on, rumble)


def enable_ir2(on: bool, *, rumble: bool = False) -> bytes:
    """0x1a: IR camera enable 2 [XP]."""
    return _on_off(ReportId.IR_ENABLE2, on, rumble)


def enable_speaker(on: bool, *, rumble: bool = False) -> bytes:
    """0x14: speaker enable; wiimocapd leaves it off [XP]."""
    return _on_off(ReportId.SPEAKER_ENABLE, on, rumble)


def mute_speaker(on: bool, *, rumble: bool = False) -> bytes:
    """0x19: speaker mute [XP]."""
    return _on_off(ReportId.SPEAKER_MUTE, on, rumble)


def speaker_data(data: bytes, *, rumble: bool = False) -> bytes:
    """0x18: up to 20 speaker bytes, length << 3 in the flag byte, zero-padded [XP]."""
    if len(data) > MAX_SPEAKER_DATA:
        raise ValueError(f"speaker data is at most {MAX_SPEAKER_DATA} bytes, got {len(data)}")
    head = bytes([ReportId.SPEAKER_DATA, (len(data) << SPEAKER_LEN_SHIFT) | _r(rumble)])
    return head + bytes(data).ljust(MAX_SPEAKER_DATA, b"\x00")


def request_status(*, rumble: bool = False) -> bytes:
    """0x15: ask for a 0x20 status report (battery, extension flag) [XP]."""
    return bytes([ReportId.REQUEST_STATUS, _r(rumble)])


def write_memory(
    address: int, data: bytes, *, register: bool | None = None, rumble: bool = False
) -> bytes:
    """0x16: write <= 16 bytes (zero-padded to 21 payload bytes); always answered by 0x22 [XP, K].

    ``register=None`` picks register space for addresses >= 0xA00000, EEPROM below.
    """
    if not 1 <= len(data) <= MAX_WRITE_SIZE:
        raise ValueError(f"write_memory takes 1..{MAX_WRITE_SIZE} bytes, got {len(data)}")
    head = bytes([ReportId.WRITE_MEMORY, _space_flag(address, register) | _r(rumble)])
    body = bytes([len(data)]) + bytes(data).ljust(MAX_WRITE_SIZE, b"\x00")
    out = head + _address_bytes(address) + body
    assert len(out) == 1 + OUTPUT_PAYLOAD_LEN[ReportId.WRITE_MEMORY]
    return out


def read_memory(
    address: int, size: int, *, register: bool | None = None, rumble: bool = False
) -> bytes:
    """0x17: read ``size`` bytes; replies are 0x21 chunks of <= 16 bytes [XP, K wiiproto_req_rmem].

    ``register=None`` picks register space for addresses >= 0xA00000, EEPROM below.
    """
    if not 1 <= size <= MAX_READ_SIZE:
        raise ValueError(f"read size must be 1..{MAX_READ_SIZE}, got {size}")
    head = bytes([ReportId.READ_MEMORY, _space_flag(address, register) | _r(rumble)])
    return head + _address_bytes(address) + size.to_bytes(2, "big")
