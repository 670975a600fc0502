"""Input report decoding: byte literals from PROTOCOL.md §1.4/§1.5 and the real HID descriptor."""

from __future__ import annotations

import pytest

from fixture_files import WIIMOTE
from wiimocapd.errors import (
    ReportError,
    ShortReportError,
    UnknownReportError,
)
from wiimocapd.wiimote.reports import (
    INPUT_PAYLOAD_LEN,
    OUTPUT_PAYLOAD_LEN,
    AckReport,
    Buttons,
    CoreAccelExtReport,
    CoreAccelIrExtReport,
    CoreAccelIrReport,
    CoreAccelReport,
    CoreExtReport,
    CoreIrExtReport,
    CoreReport,
    ExtReport,
    InterleavedReport,
    ReadDataReport,
    ReportId,
    StatusReport,
    parse_input,
)

RDESC = WIIMOTE / "xwiimote_rdesc.dump"


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def _descriptor_lengths(raw: bytes) -> tuple[dict[int, int], dict[int, int]]:
    """Walk the short items of a HID report descriptor: report id -> count of 8-bit fields."""
    inputs: dict[int, int] = {}
    outputs: dict[int, int] = {}
    report_id, count, i = 0, 0, 0
    while i < len(raw):
        prefix = raw[i]
        size = (0, 1, 2, 4)[prefix & 0x03]
        value = int.from_bytes(raw[i + 1 : i + 1 + size], "little")
        tag = prefix & 0xFC
        if tag == 0x84:
            report_id = value
        elif tag == 0x94:
            count = value
        elif tag == 0x80:
            inputs[report_id] = count
        elif tag == 0x90:
            outputs[report_id] = count
        i += 1 + size
    return inputs, outputs


def test_payload_lengths_match_the_real_hid_descriptor() -> None:
    text = RDESC.read_text()
    hex_block = text.split("Raw dump (hexadecimal):")[1].split("\n\n")[0]
    inputs, outputs = _descriptor_lengths(bytes.fromhex(hex_block))
    assert inputs == {int(k): v for k, v in INPUT_PAYLOAD_LEN.items()}
    assert outputs == {int(k): v for k, v in OUTPUT_PAYLOAD_LEN.items()}


def test_the_packaged_descriptor_is_the_real_dump() -> None:
    from wiimocapd.transports.recording import WIIMOTE_RDESC_RAW

    hex_block = RDESC.read_text().split("Raw dump (hexadecimal):")[1].split("\n\n")[0]
    assert WIIMOTE_RDESC_RAW == bytes.fromhex(hex_block)


def test_report_id_values() -> None:
    assert ReportId.STATUS == 0x20 and ReportId.READ_DATA == 0x21 and ReportId.ACK == 0x22
    assert ReportId.CORE == 0x30 and ReportId.CORE_ACCEL == 0x31
    assert ReportId.CORE_ACCEL_EXT16 == ReportId.CORE_ACCEL_EXT == 0x35
    assert [ReportId.RUMBLE, ReportId.LEDS, ReportId.SET_MODE, ReportId.IR_ENABLE] == [
        0x10, 0x11, 0x12, 0x13]
    assert ReportId.WRITE_MEMORY == 0x16 and ReportId.READ_MEMORY == 0x17
    assert ReportId.IR_ENABLE2 == 0x1A


def test_status_report_flags_and_battery() -> None:
    # LF = 0x12: LED1 + extension connected; VV = 0xC0 (WiiChinaHook-style reply)
    r = parse_input(h("20 00 00 12 00 00 c0"))
    assert isinstance(r, StatusReport)
    assert r.extension_connected and not r.battery_low and not r.speaker and not r.ir
    assert r.leds == 0b0001
    assert r.battery == 0xC0 and r.battery_fraction == pytest.approx(0xC0 / 0xC8)
    r = parse_input(h("20 00 00 f9 00 00 05"))
    assert isinstance(r, StatusReport)
    assert r.battery_low and r.ir and not r.extension_connected and r.leds == 0xF


@pytest.mark.parametrize(("raw", "fraction"), [
    (0xC8, 1.0),  # Dolphin MAX_BATTERY_LEVEL = 0xc8 "based on testing, old WiiLi.org docs, WiiUse"
    (0xD0, 1.0), (0xFF, 1.0),  # fresh cells read above 0xC8: full, not more
    (0x64, 0.5),  # wiiuse: raw / 0xC8
    (0x00, 0.0),
])
def test_battery_fraction_uses_the_0xc8_full_scale(raw: int, fraction: float) -> None:
    r = parse_input(bytes([0x20, 0, 0, 0x10, 0, 0, raw]))
    assert isinstance(r, StatusReport) and r.battery_fraction == pytest.approx(fraction)


def test_buttons_are_masked_and_big_endian() -> None:
    # B0 = Left|Plus + accel bits 0x60 + unused 0x80, B1 = A|Home + accel bits 0x60
    r = parse_input(h("30 f1 e8"))
    assert isinstance(r, CoreReport)
    assert r.buttons == Buttons.LEFT | Buttons.PLUS | Buttons.A | Buttons.HOME
    assert parse_input(h("30 00 00")).buttons == Buttons.NONE  # type: ignore[union-attr]


def test_core_accel_10_bit_packing() -> None:
    # x = (0x80<<2)|((0x60>>5)&3)=515; y=(0x81<<2)|((0x20>>4)&2)=518; z=(0x82<<2)|((0x40>>5)&2)=522
    r = parse_input(h("31 60 60 80 81 82"))
    assert isinstance(r, CoreAccelReport)
    assert r.accel == (515, 518, 522)
    assert r.buttons == Buttons.NONE
    # only B1 bit 5 -> y bit 1; only B1 bit 6 -> z bit 1
    assert parse_input(h("31 00 20 00 00 00")).accel == (0, 2, 0)  # type: ignore[union-attr]
    assert parse_input(h("31 00 40 00 00 00")).accel == (0, 0, 2)  # type: ignore[union-attr]
    assert parse_input(h("31 20 00 00 00 00")).accel == (1, 0, 0)  # type: ignore[union-attr]


def test_core_accel_ext16() -> None:
    ext = bytes(range(16))
    r = parse_input(h("35 00 08 80 80 80") + ext)
    assert isinstance(r, CoreAccelExtReport)
    assert r.buttons == Buttons.A and r.accel == (512, 512, 512) and r.extension == ext


def test_other_data_reports() -> None:
    r = parse_input(h("32 00 00") + bytes(range(8)))
    assert isinstance(r, CoreExtReport) and r.extension == bytes(range(8))
    r = parse_input(h("34 00 00") + bytes(range(19)))
    assert isinstance(r, CoreExtReport) and r.report_id == ReportId.CORE_EXT19
    r = parse_input(h("33 00 00 90 91 92") + bytes(range(12)))
    assert isinstance(r, CoreAccelIrReport) and r.accel == (0x240, 0x244, 0x248)
    assert r.ir == bytes(range(12))
    r = parse_input(h("36 00 00") + bytes(range(19)))
    assert isinstance(r, CoreIrExtReport)
    assert r.ir == bytes(range(10)) and r.extension == bytes(range(10, 19))
    r = parse_input(h("37 00 00 80 80 80") + bytes(range(16)))
    assert isinstance(r, CoreAccelIrExtReport)
    assert r.ir == bytes(range(10)) and r.extension == bytes(range(10, 16))
    r = parse_input(h("3d") + bytes(range(21)))
    assert isinstance(r, ExtReport) and r.extension == bytes(range(21))
    for rid in (0x3E, 0x3F):
        r = parse_input(bytes([rid, 0x10, 0x00, 0x77]) + bytes(18))
        assert isinstance(r, InterleavedReport)
        assert r.buttons == Buttons.PLUS and r.accel_byte == 0x77 and len(r.ir) == 18


def test_read_data_padded_reply() -> None:
    # reply to [0x17,0x00,0x00,0x00,0x16,0x00,0x0A]: SE = 0x90 (10 bytes, no error), addr 0x0016
    cal = h("84 82 86 30 9f 9d 9f 02 40 2e")
    r = parse_input(h("21 00 00 90 00 16") + cal + bytes(6))
    assert isinstance(r, ReadDataReport)
    assert (r.size, r.error, r.address_low16, r.data) == (10, 0, 0x0016, cal)


def test_read_data_unpadded_clone_reply_is_accepted() -> None:
    # captured from a clone, without the zero padding (WiiChinaHook tests/test_session.py @5b9e364)
    r = parse_input(h("21 00 03 90 00 16 80 80 80 00 9a 9a 9a 00 40 e3"))
    assert isinstance(r, ReadDataReport)
    assert r.data == h("80 80 80 00 9a 9a 9a 00 40 e3") and r.buttons == Buttons.ONE | Buttons.TWO


def test_read_data_truncated_clone_reply_is_short() -> None:
    # same capture: size 6 but only 4 data bytes arrived
    with pytest.raises(ShortReportError) as err:
        parse_input(h("21 00 00 50 00 fa 00 00 a4 20"))
    assert err.value.report_id == 0x21


def test_read_data_oversized_clone_reply_keeps_its_16_bytes() -> None:
    # same capture: 32 bytes after a 16-byte chunk header; the rest is padding, as the kernel's
    # handler_data (payload[5], size from SE) and Dolphin read it
    head = h("21 00 00 f0 00 20")
    chunk = h("55 ff ff ff ff ff 00 08 00 00 00 00 a4 20 05 05")
    r = parse_input(head + chunk + bytes(16))
    assert isinstance(r, ReadDataReport) and r.size == 16 and r.data == chunk


@pytest.mark.parametrize("report", [
    h("20 00 00 12 00 00 c0"), h("21 00 00 90 00 16 84 82 86 30 9f 9d 9f 02 40 2e") + bytes(6),
    h("22 00 00 16 00"), h("30 00 08"), h("31 60 60 80 81 82"), h("35 00 08 80 80 80") + bytes(16),
    h("3d") + bytes(21),
])
def test_reports_zero_padded_to_22_bytes_decode_the_same(report: bytes) -> None:
    # clones pad every report to 22 bytes; the kernel accepts any report longer than its layout
    assert parse_input(report.ljust(22, b"\x00")) == parse_input(report)
    assert parse_input(report + bytes(40)) == parse_input(report)


def test_read_data_error_reply_without_data() -> None:
    r = parse_input(h("21 00 00 f7 00 fa"))
    assert isinstance(r, ReadDataReport)
    assert r.error == 7 and r.size == 16 and r.data == b""


def test_ack() -> None:
    r = parse_input(h("22 00 00 16 00"))
    assert isinstance(r, AckReport) and (r.report_id, r.error) == (0x16, 0)
    r = parse_input(h("22 00 00 12 02"))  # -TR log, wiiuse#88
    assert isinstance(r, AckReport) and (r.report_id, r.error) == (0x12, 2)


@pytest.mark.parametrize(
    ("data", "exc", "report_id"),
    [
        (b"", ShortReportError, None),
        (h("00"), UnknownReportError, 0x00),
        (h("a1 31 00 00 80 80 80"), UnknownReportError, 0xA1),  # L2CAP header must not be there
        (h("12 00 31"), UnknownReportError, 0x12),  # an output id
        (h("31 00 00 80 80"), ShortReportError, 0x31),
        (h("20 00 00 02 00 00"), ShortReportError, 0x20),
        (h("22 00 00 16"), ShortReportError, 0x22),
        (h("35") + bytes(20), ShortReportError, 0x35),
        (h("21 00 00"), ShortReportError, 0x21),
    ],
)
def test_bad_reports_raise_report_errors_with_id(
    data: bytes, exc: type[ReportError], report_id: int | None
) -> None:
    with pytest.raises(exc) as err:
        parse_input(data)
    assert err.value.report_id == report_id
    assert isinstance(err.value, ValueError)  # ReportError is a ValueError too


def test_accepts_bytearray_and_memoryview() -> None:
    assert isinstance(parse_input(bytearray(h("30 00 08"))), CoreReport)
    assert isinstance(parse_input(memoryview(h("30 00 08"))), CoreReport)
