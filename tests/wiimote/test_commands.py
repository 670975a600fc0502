"""Output report encoders, byte-exact against PROTOCOL.md §1.3, §1.6, §1.7 and §1.11."""

from __future__ import annotations

import pytest

from wiimocapd.wiimote import commands as c
from wiimocapd.wiimote.reports import OUTPUT_PAYLOAD_LEN, ReportId


def test_bring_up_lists_of_section_1_11() -> None:
    assert list(c.set_mode(0x30, continuous=False)) == [0x12, 0x00, 0x30]
    for slot in range(4):
        assert list(c.set_leds(slot=slot)) == [0x11, 0x10 << slot]
    assert list(c.request_status()) == [0x15, 0x00]
    assert list(c.read_memory(c.EEPROM_CALIBRATION, 10)) == [
        0x17, 0x00, 0x00, 0x00, 0x16, 0x00, 0x0A]
    assert list(c.write_memory(c.EXT_INIT1, bytes([c.EXT_INIT1_VALUE]))) == [
        0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55] + [0] * 15
    assert list(c.write_memory(c.EXT_INIT2, bytes([c.EXT_INIT2_VALUE]))) == [
        0x16, 0x04, 0xA4, 0x00, 0xFB, 0x01, 0x00] + [0] * 15
    assert list(c.read_memory(c.EXT_ID, 6)) == [0x17, 0x04, 0xA4, 0x00, 0xFA, 0x00, 0x06]
    assert list(c.read_memory(c.EXT_CALIBRATION, 16)) == [0x17, 0x04, 0xA4, 0x00, 0x20, 0x00, 0x10]
    assert list(c.set_mode(0x35)) == [0x12, 0x04, 0x35]
    assert list(c.set_mode(0x31)) == [0x12, 0x04, 0x31]
    assert list(c.set_mode(0x31, ack=True)) == [0x12, 0x06, 0x31]


def test_addresses() -> None:
    assert c.EEPROM_CALIBRATION == 0x0016 and c.EEPROM_CALIBRATION_BACKUP == 0x0020
    assert c.EXT_INIT1 == 0xA400F0 and c.EXT_INIT2 == 0xA400FB
    assert c.EXT_ID == 0xA400FA and c.EXT_CALIBRATION == 0xA40020
    assert c.MOTIONPLUS_ID == 0xA600FA
    assert list(c.read_memory(c.EEPROM_CALIBRATION_BACKUP, 10)) == [
        0x17, 0x00, 0x00, 0x00, 0x20, 0x00, 0x0A]
    assert list(c.read_memory(c.MOTIONPLUS_ID, 6)) == [0x17, 0x04, 0xA6, 0x00, 0xFA, 0x00, 0x06]


def test_register_flag_can_be_forced() -> None:
    # the xwiimote EEPROM dump was read "using the 0x04 flag" at low addresses
    assert c.read_memory(0x16, 1, register=True)[1] == 0x04
    assert c.read_memory(0xA40020, 1, register=False)[1] == 0x00


@pytest.mark.parametrize(
    "encode",
    [
        lambda r: c.set_leds(slot=0, rumble=r),
        lambda r: c.set_leds(0b1010, rumble=r),
        lambda r: c.set_mode(0x31, rumble=r),
        lambda r: c.enable_ir(True, rumble=r),
        lambda r: c.enable_ir2(False, rumble=r),
        lambda r: c.enable_speaker(False, rumble=r),
        lambda r: c.mute_speaker(True, rumble=r),
        lambda r: c.speaker_data(b"\x01\x02", rumble=r),
        lambda r: c.request_status(rumble=r),
        lambda r: c.write_memory(c.EXT_INIT1, b"\x55", rumble=r),
        lambda r: c.read_memory(c.EXT_ID, 6, rumble=r),
    ],
)
def test_rumble_bit_is_ored_into_every_report(encode) -> None:  # type: ignore[no-untyped-def]
    off, on = encode(False), encode(True)
    assert off[1] & 0x01 == 0
    assert on[1] == off[1] | 0x01
    assert on[0] == off[0] and on[2:] == off[2:]
    assert len(off) == 1 + OUTPUT_PAYLOAD_LEN[off[0]]  # lengths from the HID descriptor


def test_rumble_report() -> None:
    assert c.set_rumble(True) == bytes([0x10, 0x01])
    assert c.set_rumble(False) == bytes([0x10, 0x00])


def test_enable_flags() -> None:
    assert c.enable_ir(True) == bytes([0x13, 0x04]) and c.enable_ir(False) == bytes([0x13, 0x00])
    assert c.enable_ir2(True) == bytes([0x1A, 0x04])
    assert c.enable_speaker(True) == bytes([0x14, 0x04])
    assert c.mute_speaker(True) == bytes([0x19, 0x04])
    sd = c.speaker_data(b"\xaa" * 20)
    assert sd[:2] == bytes([0x18, 20 << 3]) and len(sd) == 22


def test_slot_leds_never_all_off_and_distinct() -> None:
    masks = [c.slot_leds(s) for s in range(15)]
    assert masks[:4] == [0b0001, 0b0010, 0b0100, 0b1000]
    assert 0 not in [c.slot_leds(s) for s in range(100)]
    assert len(set(masks)) == 15  # slots 0..14 are told apart
    assert c.set_leds(slot=4) == bytes([0x11, 0b0011 << 4])


def test_write_memory_layout_and_limits() -> None:
    w = c.write_memory(0x000100, bytes(range(1, 17)))
    assert len(w) == 22 and w[:6] == bytes([0x16, 0x00, 0x00, 0x01, 0x00, 16])
    assert w[6:] == bytes(range(1, 17))
    with pytest.raises(ValueError):
        c.write_memory(0xA40000, bytes(17))
    with pytest.raises(ValueError):
        c.write_memory(0xA40000, b"")
    with pytest.raises(ValueError):
        c.write_memory(0x1000000, b"\x00")


def test_argument_errors() -> None:
    with pytest.raises(ValueError):
        c.read_memory(0x16, 0)
    with pytest.raises(ValueError):
        c.read_memory(0x16, 0x10000)
    with pytest.raises(ValueError):
        c.set_mode(0x20)
    with pytest.raises(ValueError):
        c.set_leds(16)
    with pytest.raises(ValueError):
        c.set_leds()
    with pytest.raises(ValueError):
        c.set_leds(1, slot=1)
    with pytest.raises(ValueError):
        c.slot_leds(-1)
    with pytest.raises(ValueError):
        c.speaker_data(bytes(21))


def test_output_ids_are_report_ids() -> None:
    assert c.request_status()[0] == ReportId.REQUEST_STATUS
    assert c.read_memory(0x16, 1)[0] == ReportId.READ_MEMORY
