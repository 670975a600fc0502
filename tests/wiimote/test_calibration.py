"""Calibration blocks: PROTOCOL.md §1.6 vectors, the real xwiimote EEPROM dump, round trips."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from fixture_files import WIIMOTE
from wiimocapd.errors import CalibrationError
from wiimocapd.wiimote.calibration import (
    DEFAULT_NUNCHUK,
    DEFAULT_WIIMOTE,
    AccelCalibration,
    choose_wiimote_calibration,
    encode_nunchuk_calibration,
    encode_wiimote_calibration,
    is_blank,
    parse_nunchuk_calibration,
    parse_wiimote_calibration,
)

EEPROM_DUMP = WIIMOTE / "xwiimote_eeprom.dump"

XWIIMOTE = bytes.fromhex("84 82 86 30 9f 9d 9f 02 40 2e")
WIIBREW = bytes.fromhex("82 82 82 15 9C 9C 9E 38 40 3E")
CLONE = bytes.fromhex("80 80 80 00 9a 9a 9a 00 40 e3")


def load_eeprom_dump(path: Path) -> dict[int, int]:
    """Parse xwiimote's text dump (``0x00000010: 0x97 0x3f ...``) into address -> byte."""
    memory: dict[int, int] = {}
    for line in path.read_text().splitlines():
        m = re.match(r"0x([0-9a-f]{8}):((?: 0x[0-9a-f]{2})+)\s*$", line)
        if m:
            base = int(m.group(1), 16)
            for i, tok in enumerate(m.group(2).split()):
                memory[base + i] = int(tok, 16)
    return memory


@pytest.fixture(scope="module")
def eeprom() -> dict[int, int]:
    return load_eeprom_dump(EEPROM_DUMP)


def block(memory: dict[int, int], address: int, size: int) -> bytes:
    return bytes(memory[address + i] for i in range(size))


def test_real_eeprom_dump_calibration(eeprom: dict[int, int]) -> None:
    primary = block(eeprom, 0x16, 10)
    backup = block(eeprom, 0x20, 10)
    assert primary == XWIIMOTE
    assert backup == primary  # 0x0020 repeats 0x0016 in the real dump [XE]
    cal = parse_wiimote_calibration(primary)
    assert (cal.zero, cal.one_g, cal.checksum_ok) == ((531, 520, 536), (636, 628, 638), True)
    assert cal.source == "eeprom_0x16"


def test_real_eeprom_ir_block_uses_the_same_checksum(eeprom: dict[int, int]) -> None:
    ir = block(eeprom, 0x00, 11)
    assert ir[-2:] == bytes.fromhex("39 cd")
    assert (sum(ir[:10]) + 0x55) & 0xFF == ir[10]


@pytest.mark.parametrize(
    ("data", "zero", "one_g"),
    [
        (XWIIMOTE, (531, 520, 536), (636, 628, 638)),
        (WIIBREW, (521, 521, 521), (627, 626, 632)),
        (CLONE, (512, 512, 512), (616, 616, 616)),
    ],
)
def test_protocol_vectors(
    data: bytes, zero: tuple[int, int, int], one_g: tuple[int, int, int]
) -> None:
    cal = parse_wiimote_calibration(data)
    assert cal.zero == zero and cal.one_g == one_g and cal.checksum_ok
    assert encode_wiimote_calibration(zero, one_g) == data  # VM 0x40 in all three


def test_bad_checksum_raises() -> None:
    bad = XWIIMOTE[:9] + bytes([XWIIMOTE[9] ^ 0x01])
    with pytest.raises(CalibrationError, match="checksum"):
        parse_wiimote_calibration(bad)


@pytest.mark.parametrize("n", [0, 9, 11, 16])
def test_wrong_length_raises(n: int) -> None:
    with pytest.raises(CalibrationError):
        parse_wiimote_calibration(bytes(n))


def test_insane_values_raise_even_with_valid_checksum() -> None:
    flat = encode_wiimote_calibration((512, 512, 512), (520, 620, 620))  # x span 8 counts
    with pytest.raises(CalibrationError, match="span"):
        parse_wiimote_calibration(flat)
    off = encode_wiimote_calibration((100, 512, 512), (200, 616, 616))
    with pytest.raises(CalibrationError, match="zero"):
        parse_wiimote_calibration(off)
    inverted = encode_wiimote_calibration((616, 616, 616), (512, 512, 512))
    with pytest.raises(CalibrationError):
        parse_wiimote_calibration(inverted)


def test_choose_primary_backup_default() -> None:
    bad = XWIIMOTE[:9] + b"\x00"
    assert choose_wiimote_calibration(XWIIMOTE, WIIBREW).source == "eeprom_0x16"
    chosen = choose_wiimote_calibration(bad, WIIBREW)
    assert chosen.source == "eeprom_0x20" and chosen.zero == (521, 521, 521)
    assert choose_wiimote_calibration(bad, bad) is DEFAULT_WIIMOTE
    assert choose_wiimote_calibration(None, None) is DEFAULT_WIIMOTE
    assert choose_wiimote_calibration(bad).source == "default"


def test_default_wiimote() -> None:
    assert DEFAULT_WIIMOTE.zero == (512, 512, 512) and DEFAULT_WIIMOTE.one_g == (616, 616, 616)
    assert DEFAULT_WIIMOTE.source == "default" and not DEFAULT_WIIMOTE.checksum_ok


def test_to_g_scalar_and_vectorised() -> None:
    cal = parse_wiimote_calibration(XWIIMOTE)
    assert cal.to_g((531, 520, 536)) == (0.0, 0.0, 0.0)
    assert cal.to_g((636, 628, 638)) == (1.0, 1.0, 1.0)
    assert cal.to_g((426, 412, 434)) == (-1.0, -1.0, -1.0)
    raw = np.array([[531, 520, 536], [636, 628, 638], [583, 574, 587]])
    got = cal.to_g_array(raw)
    assert got.shape == (3, 3)
    for row, expected in zip(raw, got, strict=True):
        assert cal.to_g(tuple(int(v) for v in row)) == pytest.approx(tuple(expected))
    with pytest.raises(ValueError):
        cal.to_g_array(np.zeros((2, 2)))


def test_degenerate_calibration_is_rejected() -> None:
    with pytest.raises(ValueError):
        AccelCalibration((512, 512, 512), (512, 600, 600), "default", False)


NUNCHUK_ZERO, NUNCHUK_ONE = (513, 510, 515), (717, 713, 722)


def test_nunchuk_round_trip_and_checksums() -> None:
    data = encode_nunchuk_calibration(NUNCHUK_ZERO, NUNCHUK_ONE)
    assert len(data) == 16
    ck1 = (sum(data[:14]) + 0x55) & 0xFF
    assert data[14] == ck1 and data[15] == (ck1 + 0x55) & 0xFF
    cal = parse_nunchuk_calibration(data)
    assert (cal.zero, cal.one_g, cal.source, cal.checksum_ok) == (
        NUNCHUK_ZERO, NUNCHUK_ONE, "nunchuk", True)


def test_nunchuk_fallbacks() -> None:
    good = encode_nunchuk_calibration(NUNCHUK_ZERO, NUNCHUK_ONE)
    bad_ck2 = good[:15] + bytes([good[15] ^ 0xFF])
    for data, checksum_ok in [
        (bad_ck2, False),
        (b"\xff" * 16, False),  # not ready
        (encode_nunchuk_calibration((512,) * 3, (540,) * 3), True),  # span 28 < 50
        (encode_nunchuk_calibration((0,) * 3, (0, 0, 0)), True),  # zeros seen on genuine ones
    ]:
        cal = parse_nunchuk_calibration(data)
        assert cal.source == "default" and cal.checksum_ok is checksum_ok
        assert cal.zero == DEFAULT_NUNCHUK.zero and cal.one_g == DEFAULT_NUNCHUK.one_g
        with pytest.raises(CalibrationError):
            parse_nunchuk_calibration(data, fallback=False)
    with pytest.raises(CalibrationError):
        parse_nunchuk_calibration(good[:15])


def test_nunchuk_fallback_is_dolphins_physical_nunchuk() -> None:
    # Dolphin WiimoteEmu/Extension/Nunchuk.h: "Typical values pulled from physical Nunchuk",
    # ACCEL_ZERO_G = 0x80, ACCEL_ONE_G = 0xB3, in the block's 8-bit units (used as value << 2)
    assert DEFAULT_NUNCHUK.zero == (0x80 << 2,) * 3 == (512, 512, 512)
    assert DEFAULT_NUNCHUK.one_g == (0xB3 << 2,) * 3 == (716, 716, 716)
    # a Nunchuk at rest reading that physical 1 g is 1 g, not ~0.9 g
    assert DEFAULT_NUNCHUK.to_g((0x80 << 2, 0x80 << 2, 0xB3 << 2)) == (0.0, 0.0, 1.0)


def test_wiiuse_style_clone_nunchuk_block() -> None:
    # stick/accel bytes as in WiiChinaHook's fake Nunchuk, with checksums 00 00 (invalid)
    data = bytes.fromhex("80 80 80 00 c0 c0 c0 00 ff 00 80 ff 00 80 00 00")
    assert parse_nunchuk_calibration(data).source == "default"
    fixed = encode_nunchuk_calibration((512,) * 3, (768,) * 3, (0xFF, 0, 0x80, 0xFF, 0, 0x80))
    assert fixed[:14] == data[:14]
    assert parse_nunchuk_calibration(fixed).one_g == (768, 768, 768)


def test_is_blank() -> None:
    assert is_blank(b"\xff" * 16) and not is_blank(b"\xff" * 15 + b"\x00") and not is_blank(b"")


def test_the_simulated_remote_answers_with_the_real_eeprom_bytes(eeprom: dict[int, int]) -> None:
    from wiimocapd.transports.wiimote_hardware import XWIIMOTE_EEPROM_HEAD

    assert XWIIMOTE_EEPROM_HEAD == block(eeprom, 0x00, len(XWIIMOTE_EEPROM_HEAD))
