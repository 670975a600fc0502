"""Extension ids (PROTOCOL.md §1.7 table) and Nunchuk data decoding."""

from __future__ import annotations

import pytest

from wiimocapd.wiimote.extension import (
    ExtensionKind,
    NunchukState,
    decode_nunchuk,
    identify_extension,
)

K = ExtensionKind


@pytest.mark.parametrize(
    ("ident", "kind"),
    [
        ("ff ff ff ff ff ff", K.NOT_READY),
        ("00 00 a4 20 00 00", K.NUNCHUK),  # WU 0xA4200000, WiiChinaHook capture
        ("ff 00 a4 20 00 00", K.NUNCHUK),  # kernel tests only bytes 4-5
        ("00 00 a4 20 01 01", K.CLASSIC),
        ("01 00 a4 20 01 01", K.CLASSIC_PRO),
        ("00 00 a4 20 04 02", K.BALANCE_BOARD),
        ("00 00 a4 20 01 20", K.WIIU_PRO),
        ("01 00 a4 20 01 03", K.DRUMS),
        ("00 00 a4 20 01 03", K.GUITAR),
        ("03 00 a4 20 01 03", K.TURNTABLE),
        ("00 00 a4 20 04 05", K.MOTIONPLUS_ACTIVE),
        ("00 00 a4 20 05 05", K.MOTIONPLUS_NUNCHUK_PASSTHROUGH),
        ("00 00 a4 20 07 05", K.MOTIONPLUS_CLASSIC_PASSTHROUGH),
        ("00 00 a6 20 00 05", K.UNKNOWN),  # inactive M+ id (it answers at 0xA6, not here)
        ("00 00 a4 20 12 34", K.UNKNOWN),
        ("02 00 a4 20 01 03", K.UNKNOWN),
    ],
)
def test_identify_extension(ident: str, kind: ExtensionKind) -> None:
    assert identify_extension(bytes.fromhex(ident)) is kind


def test_identify_extension_length() -> None:
    with pytest.raises(ValueError):
        identify_extension(b"\x00" * 5)


def test_decode_nunchuk_bit_layout() -> None:
    # E5 = 0b11_10_01_11: Z LSBs 3, Y LSBs 2, X LSBs 1, C released (bit1 = 1), Z released (bit0 = 1)
    s = decode_nunchuk(bytes([0x80, 0x7F, 0x80, 0x81, 0x82, 0b11100111]))
    assert s == NunchukState(stick=(0x80, 0x7F), accel=(513, 518, 523), c=False, z=False)
    # both buttons pressed (0 = pressed), no LSBs
    s = decode_nunchuk(bytes([0, 0, 0xB3, 0x80, 0x80, 0x00]))
    assert s is not None and s.c and s.z and s.accel == (0xB3 << 2, 512, 512)
    # only Z pressed (bit 0 = 0)
    s = decode_nunchuk(bytes([0, 0, 0, 0, 0, 0x02]))
    assert s is not None and s.z and not s.c
    # only C pressed (bit 1 = 0)
    s = decode_nunchuk(bytes([0, 0, 0, 0, 0, 0x01]))
    assert s is not None and s.c and not s.z


def test_decode_nunchuk_uses_first_six_bytes_and_blank_is_none() -> None:
    assert decode_nunchuk(b"\xff" * 16) is None
    s = decode_nunchuk(bytes([1, 2, 3, 4, 5, 0xFF]) + b"\xff" * 10)
    assert s is not None and s.stick == (1, 2)
    with pytest.raises(ValueError):
        decode_nunchuk(b"\x00" * 5)
