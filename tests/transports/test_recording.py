"""hid-recorder format: round trips, strict errors, and interop with hid-tools' own parser."""

from __future__ import annotations

import importlib
import io
import re
import sys
import types
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wiimocapd.errors import RecordingError
from wiimocapd.transports.recording import (
    WIIMOTE_RDESC,
    WIIMOTE_RDESC_RAW,
    RecordingWriter,
    parse_recording,
    read_recording,
)
from wiimocapd.wiimote.identity import wiimote_info

WIIMOTE = wiimote_info(serial="00:1F:32:AA:BB:01", path="/dev/hidraw3")
WIIMOTE_TR = wiimote_info(plus=True, serial="00:1F:32:AA:BB:02")

CORE_ACCEL = bytes.fromhex("3160408482 9f".replace(" ", ""))
EXT = bytes.fromhex("3560408482 9f 80807fb45b 00000000000000000000".replace(" ", ""))


def _write(events: list[tuple[int, float, bytes]], n_devices: int = 2, **kw: Any) -> str:
    """A recording with ``n_devices`` Wii Remotes and the given events, as text."""
    buf = io.StringIO()
    with RecordingWriter(buf, description="test capture\nsecond line", **kw) as w:
        for i in range(n_devices):
            info = WIIMOTE if i % 2 == 0 else WIIMOTE_TR
            assert w.add_device(info, phys=f"usb-{i}" if i else "") == i
        w.comment("session start")
        for dev, t, data in events:
            w.write_event(dev, t, data)
    return buf.getvalue()


def _events() -> list[tuple[int, float, bytes]]:
    """Interleaved events of two devices with arbitrary absolute times (monotonic seconds)."""
    out = []
    for k in range(20):
        out.append((0, 1000.0 + 0.01 * k, CORE_ACCEL))
        out.append((1, 1000.003 + 0.01 * k, EXT[:-1] + bytes([k])))
    out.append((1, 1000.003 + 0.19, bytes.fromhex("2000000200 00c8")))  # equal time is fine
    return out


# --- descriptor ---------------------------------------------------------------------------------


def test_descriptor_matches_xwiimote_dump() -> None:
    assert len(WIIMOTE_RDESC_RAW) == 218 and WIIMOTE_RDESC_RAW[:6] == bytes.fromhex("050109 05a101")
    assert WIIMOTE_RDESC == WIIMOTE_RDESC_RAW[:-1]  # hid-tools drops the trailing pad byte
    # every input id of PROTOCOL §1.1 is declared with its payload length (0x85 id 0x95 count)
    for rid, n in {0x20: 6, 0x21: 21, 0x22: 4, 0x30: 2, 0x31: 5, 0x35: 21, 0x3D: 21}.items():
        assert bytes((0x85, rid, 0x95, n)) in WIIMOTE_RDESC


# --- round trip ---------------------------------------------------------------------------------


def test_round_trip_two_devices() -> None:
    events = _events()
    text = _write(events)
    rec = parse_recording(text.splitlines(keepends=True), "mem.hid")
    assert [d.index for d in rec.devices] == [0, 1]
    d0, d1 = rec.devices
    assert d0.rdesc == WIIMOTE_RDESC and d0.phys == "" and d1.phys == "usb-1"
    assert d0.info.name == "Nintendo RVL-CNT-01" and d0.info.product_id == 0x0306
    assert d1.info.name == "Nintendo RVL-CNT-01-TR" and d1.info.product_id == 0x0330
    assert (d0.info.vendor_id, d0.info.bus) == (0x057E, 5)
    assert d0.info.serial == WIIMOTE.serial and d1.info.serial == WIIMOTE_TR.serial
    assert len(rec.events) == len(events)
    t0 = events[0][1]
    for (dev, t, data), ev in zip(events, rec.events):
        assert ev.device == dev and ev.data == data
        assert ev.t == pytest.approx(t - t0, abs=1e-6)
    assert rec.events[0].t == 0.0
    assert "session start" in rec.comments and "test capture" in rec.comments
    assert list(e.data for e in rec.events_of(0)) == [CORE_ACCEL] * 20


def test_writer_format_is_hid_recorder_like() -> None:
    text = _write([(0, 5.0, CORE_ACCEL), (0, 6.000002, CORE_ACCEL)], n_devices=1)
    lines = text.splitlines()
    assert "I: 5 057e 0306" in lines
    assert "N: Nintendo RVL-CNT-01" in lines
    assert f"R: 217 {WIIMOTE_RDESC.hex(' ')}" in lines
    assert "E: 000000.000000 6 31 60 40 84 82 9f" in lines
    assert "E: 000001.000002 6 31 60 40 84 82 9f" in lines
    assert lines[0].startswith("# wiimocapd recording")
    # header (D/R/N/I) entirely before the first event
    first_e = next(i for i, line in enumerate(lines) if line.startswith("E:"))
    assert all(not line.startswith(("R:", "N:", "I:")) for line in lines[first_e:])


def test_writer_rejects_bad_use() -> None:
    w = RecordingWriter(io.StringIO(), t0=10.0)
    dev = w.add_device(WIIMOTE)
    with pytest.raises(ValueError, match="not added"):
        w.write_event(3, 10.0, CORE_ACCEL)
    with pytest.raises(ValueError, match="precedes"):
        w.write_event(dev, 9.0, CORE_ACCEL)
    w.write_event(dev, 11.0, CORE_ACCEL)
    with pytest.raises(ValueError, match="before its previous"):
        w.write_event(dev, 10.5, CORE_ACCEL)
    with pytest.raises(ValueError, match="report id"):
        w.write_event(dev, 12.0, b"")
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write_event(dev, 13.0, CORE_ACCEL)


def test_device_added_after_events_still_parses() -> None:
    buf = io.StringIO()
    w = RecordingWriter(buf)
    a = w.add_device(WIIMOTE)
    w.write_event(a, 1.0, CORE_ACCEL)
    b = w.add_device(WIIMOTE_TR)  # a controller that connected later
    w.write_event(b, 1.5, EXT)
    w.write_event(a, 1.6, CORE_ACCEL)
    w.close()
    rec = parse_recording(buf.getvalue().splitlines())
    assert [(e.device, e.t) for e in rec.events] == [(0, 0.0), (1, 0.5), (0, pytest.approx(0.6))]


def test_empty_recording_has_header_only() -> None:
    buf = io.StringIO()
    with RecordingWriter(buf) as w:
        w.add_device(WIIMOTE)
    rec = parse_recording(buf.getvalue().splitlines())
    assert len(rec.devices) == 1 and rec.events == []


def test_tolerates_crlf_blank_comments_and_no_d_line() -> None:
    text = (
        "# hid-recorder single device, no D: line\r\n"
        "\r\n"
        f"R: 217 {WIIMOTE_RDESC.hex(' ')}   \r\n"
        "N: Nintendo RVL-CNT-01\r\n"
        "I: 5 57e 306\r\n"
        "  # indented comment\r\n"
        "E: 000000.500000 3 30 00 08\r\n"
    )
    rec = parse_recording(io.StringIO(text, newline=""))
    assert rec.devices[0].info.product_id == 0x0306
    assert rec.events[0].t == 0.5 and rec.events[0].data == b"\x30\x00\x08"
    assert rec.events[0].line == 7


def test_read_recording_file_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "cap.hid"
    path.write_text(_write(_events()))
    rec = read_recording(path)
    assert rec.path == str(path) and len(rec.events) == 41
    with pytest.raises(RecordingError, match=re.escape(f"{tmp_path / 'nope.hid'}:0:")):
        read_recording(tmp_path / "nope.hid")
    (tmp_path / "bin.hid").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(RecordingError, match="bin.hid:0:"):
        read_recording(tmp_path / "bin.hid")


# --- strict errors ------------------------------------------------------------------------------

HEADER = [
    "D: 0",
    f"R: 217 {WIIMOTE_RDESC.hex(' ')}",
    "N: Nintendo RVL-CNT-01",
    "I: 5 057e 0306",
]


@pytest.mark.parametrize(
    ("bad_lines", "line", "message"),
    [
        (["E: 000000.000000 3 30 00 zz"], 5, "expected hex bytes, got 'zz'"),
        (["E: 000000.000000 4 30 00 00"], 5, "length field says 4 bytes, line has 3"),
        (["E: 000000.000000 3 30 00 0000"], 5, "expected hex bytes"),
        (["E: 0.5 3 30 00 00"], 5, "6-digit usec"),
        (["E: 000000.000000"], 5, "decimal length"),
        (["E: 000000.000000 0"], 5, "at least one byte"),
        (["E:"], 5, "expected '<sec>.<usec>"),
        (["X: 1 2 3"], 5, "expected a line starting with D:, R:, N:, P:, I:, E: or #"),
        (["hello"], 5, "expected a line starting with"),
        (["D: one"], 5, "D: expected a device index"),
        (["D: 1", "E: 000000.000000 3 30 00 00"], 6, "undeclared device 1"),
        (["E: 000001.000000 3 30 00 00", "E: 000000.999999 3 30 00 00"], 6, "back in time"),
        (["E: 000001.000000 3 30 00 00", "N: again"], 6, "after its events"),
        (["N: twice"], 5, "duplicate"),
        (["D: 1", "R: 3 05 01"], 6, "R: length field says 3 bytes, line has 2"),
        (["D: 1", "R: x 05 01"], 6, "R: expected a decimal length"),
        (["D: 1", "I: 5 057e"], 6, "I: expected '<bus hex> <vendor hex> <product hex>'"),
        (["D: 1", "I: 5 57e0306 0306"], 6, "16 bits"),
        (["D: 1", "R: 1 05", "N: no ids"], 5, "device 1 has no I: line"),
        (["D: 2"], 5, "device 2 has no R: line"),
    ],
)
def test_errors_name_file_and_line(bad_lines: list[str], line: int, message: str) -> None:
    with pytest.raises(RecordingError) as info:
        parse_recording(HEADER + bad_lines, "bad.hid")
    assert str(info.value).startswith(f"bad.hid:{line}: ")
    assert message in str(info.value)
    assert info.value.path == "bad.hid" and info.value.line == line


def test_equal_timestamps_and_interleaved_devices_are_fine() -> None:
    lines = HEADER + ["D: 1", *HEADER[1:]] + [
        "D: 0", "E: 000001.000000 3 30 00 00",
        "D: 1", "E: 000000.500000 3 30 00 00",  # another device may be earlier
        "D: 0", "E: 000001.000000 3 30 00 01",  # equal time within a device
    ]  # fmt: skip
    rec = parse_recording(lines)
    assert [(e.device, e.t) for e in rec.events] == [(0, 1.0), (1, 0.5), (0, 1.0)]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.text(max_size=40),
            st.sampled_from(HEADER + ["D: 0", "D: 1", "E: 000000.000001 1 30", "E: 1.000000 2 3"]),
            st.builds(
                lambda p, rest: f"{p}: {rest}",
                st.sampled_from("DRNPIE"),
                st.text(alphabet="0123456789abcdefx. :-", max_size=30),
            ),
        ),
        max_size=12,
    )
)
def test_fuzz_any_text_parses_or_raises_recording_error(lines: list[str]) -> None:
    try:
        rec = parse_recording(lines, "fuzz.hid")
    except RecordingError as err:
        assert str(err).startswith("fuzz.hid:")
    else:
        declared = {d.index for d in rec.devices}
        assert all(e.device in declared and e.data for e in rec.events)


# --- interop with hid-tools' own parser ---------------------------------------------------------


class _FakeUhidDevice:
    """Stands in for hid-tools' BaseDevice (which opens /dev/uhid): same constructor kwargs, and the
    descriptor goes through hid-tools' own ``UHIDDevice.rdesc`` setter (its parsing code)."""

    from hidtools.uhid import UHIDDevice as _U

    rdesc = _U.rdesc  # hid-tools' property: parses the "R:" hex text like a real replay does

    def __init__(self, name: str, application: Any, input_info: tuple, rdesc: str) -> None:
        self.name, self.application, self.info = name, application, input_info
        self.parsed_rdesc = None
        self._rdesc = None
        self.rdesc = rdesc
        self.phys = ""
        self.device_nodes = ["x"]
        self.inputs: list[bytes] = []
        self.created = self.destroyed = False

    def create_kernel_device(self) -> None:
        self.created = True

    def call_input_event(self, data: list[int]) -> None:
        self.inputs.append(bytes(data))

    def destroy(self) -> None:
        self.destroyed = True


def _import_hid_replay(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """``hidtools.cli.replay``, unmodified. Its module imports ``hidtools.device.*``, which loads
    the libevdev C library (apt libevdev2) only for kernel-device helpers the parser never uses;
    without that library those two modules are replaced by stubs for this test."""
    try:
        return importlib.import_module("hidtools.cli.replay")
    except OSError:
        for name in [m for m in sys.modules if m.startswith(("libevdev", "hidtools.device"))]:
            monkeypatch.delitem(sys.modules, name)
        monkeypatch.delitem(sys.modules, "hidtools.cli.replay", raising=False)
        stub_base = types.ModuleType("hidtools.device.base_device")
        stub_base.BaseDevice = type("BaseDevice", (), {})  # type: ignore[attr-defined]
        stub_sony = types.ModuleType("hidtools.device.sony_gamepad")
        stub_sony.PS3Controller = type("PS3Controller", (), {})  # type: ignore[attr-defined]
        monkeypatch.setitem(sys.modules, "hidtools.device.base_device", stub_base)
        monkeypatch.setitem(sys.modules, "hidtools.device.sony_gamepad", stub_sony)
        module = importlib.import_module("hidtools.cli.replay")
        monkeypatch.delitem(sys.modules, "hidtools.cli.replay")  # do not leak the stubbed import
        return module


def _hid_replay(
    path: Path, monkeypatch: pytest.MonkeyPatch, *, strip_event_lines: bool = False,
    short: bool = True,
) -> dict[int, _FakeUhidDevice]:
    """Run hid-tools' HIDReplay (both parsing passes) on ``path`` without /dev/uhid or sleeping.

    ``strip_event_lines`` feeds the event pass lines without their newline, which is what
    hid-tools' header pass already does (``line.strip()``); see the multi-device test.
    ``short=False`` for files longer than hid-replay's 2 s wait cap: with ``time.sleep`` stubbed
    the wall clock does not advance, so it hits the cap and re-bases, as it would after a pause.
    """
    hid_replay = _import_hid_replay(monkeypatch)
    monkeypatch.setattr(
        hid_replay.HIDReplay, "determine_device_type_by_info", lambda self, info: _FakeUhidDevice
    )
    sleeps: list[float] = []
    monkeypatch.setattr(hid_replay.time, "sleep", sleeps.append)
    with hid_replay.HIDReplay(str(path)) as replay:
        if strip_event_lines:
            text = path.read_text()
            monkeypatch.setattr(
                hid_replay, "open", lambda _f: _Lines(text.splitlines()), raising=False
            )
        replay.inject_events()
        devices = dict(replay._devices)
    assert all(d.created and d.destroyed for d in devices.values())
    assert all(s < 2 for s in sleeps) if short else all(s <= 2 for s in sleeps)
    return devices


class _Lines(list):
    """A list of lines usable as ``with open(...) as f: for line in f``."""

    def __enter__(self) -> _Lines:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


def test_hid_tools_replays_a_single_device_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events = [(0, 100.0 + 0.01 * k, CORE_ACCEL[:-1] + bytes([k])) for k in range(30)]
    path = tmp_path / "one.hid"
    path.write_text(_write(events, n_devices=1))
    assert "D:" not in path.read_text()  # like hid-recorder with one device
    devices = _hid_replay(path, monkeypatch)  # hid-tools' code, unmodified
    assert list(devices) == [0]
    dev = devices[0]
    assert dev.inputs == [data for _d, _t, data in events]
    assert bytes(dev.rdesc) == WIIMOTE_RDESC  # and HIDReplay's length assert passed
    assert dev.name == "Nintendo RVL-CNT-01" and tuple(dev.info) == (5, 0x057E, 0x0306)


def test_hid_tools_replays_a_multi_device_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """hid-tools 0.12's event pass cannot parse a ``D: n`` line with its newline (it strips lines
    only in the header pass), so it fails on hid-recorder's own multi-device files too. The header
    pass runs unmodified; the event pass runs on stripped lines, as the header pass reads them."""
    events = _events()
    path = tmp_path / "two.hid"
    path.write_text(_write(events))
    with pytest.raises(AssertionError) as info:
        _hid_replay(path, monkeypatch)  # the upstream limitation, unmodified
    assert info.traceback[-1].name == "inject_events"  # the header pass went through
    devices = _hid_replay(path, monkeypatch, strip_event_lines=True)
    assert sorted(devices) == [0, 1]
    for idx, dev in devices.items():
        assert dev.inputs == [data for d, _t, data in events if d == idx]
        assert bytes(dev.rdesc) == WIIMOTE_RDESC
        assert dev.info[0] == 5 and dev.info[1] == 0x057E
    assert devices[0].name == "Nintendo RVL-CNT-01"
    assert devices[1].info[2] == 0x0330 and devices[1].phys == "usb-1"


def test_hid_tools_rejects_the_raw_218_byte_descriptor(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Why WIIMOTE_RDESC drops the pad byte: hid-replay re-serialises and checks the length."""
    buf = io.StringIO()
    with RecordingWriter(buf) as w:
        w.write_event(w.add_device(WIIMOTE, rdesc=WIIMOTE_RDESC_RAW), 0.0, CORE_ACCEL)
    path = tmp_path / "raw.hid"
    path.write_text(buf.getvalue())
    assert parse_recording(buf.getvalue().splitlines()).devices[0].rdesc == WIIMOTE_RDESC_RAW
    with pytest.raises(AssertionError) as info:
        _hid_replay(path, monkeypatch)
    assert info.traceback[-1].name == "__init__"  # assert len(uhid_dev.rdesc) == R: length


def test_we_read_what_hid_tools_writes() -> None:
    """hid-tools' own HidrawDevice.dump output (header + events) parses with our parser."""
    from hidtools.hid import ReportDescriptor
    from hidtools.hidraw import HidrawDevice, HidrawEvent

    dev = HidrawDevice.__new__(HidrawDevice)  # skip __init__: it opens a hidraw node
    dev.name, dev.bustype, dev.vendor_id, dev.product_id = "Nintendo RVL-CNT-01", 5, 0x57E, 0x306
    dev.report_descriptor = ReportDescriptor.from_bytes(list(WIIMOTE_RDESC_RAW))
    dev.events = []
    dev._dump_offset = -1
    for k, data in enumerate([CORE_ACCEL, EXT, bytes.fromhex("2000000200 00c8")]):
        ev = HidrawEvent.__new__(HidrawEvent)
        ev.sec, ev.usec, ev.bytes = k, 250000 * k, list(data)
        dev.events.append(ev)
    out = io.StringIO()
    dev.dump(out)
    rec = parse_recording(out.getvalue().splitlines(), "hid-recorder.hid")
    assert rec.devices[0].rdesc == WIIMOTE_RDESC
    assert [e.data for e in rec.events] == [CORE_ACCEL, EXT, bytes.fromhex("200000020000c8")]
    assert [e.t for e in rec.events] == [0.0, 1.25, 2.5]


def test_hid_tools_replays_the_simulated_fixture(monkeypatch: pytest.MonkeyPatch) -> None:
    """fixtures/sim-4x-swing.hid (tools/make-fixtures) goes through hid-tools' parser: 4 devices
    with our descriptor and ids, and exactly the reports our own reader sees, per device."""
    path = Path(__file__).resolve().parents[2] / "fixtures" / "sim-4x-swing.hid"
    ours = parse_recording(path.read_text().splitlines(), str(path))
    devices = _hid_replay(path, monkeypatch, strip_event_lines=True, short=False)  # see above
    assert sorted(devices) == [0, 1, 2, 3]
    for idx, dev in devices.items():
        assert bytes(dev.rdesc) == WIIMOTE_RDESC
        assert tuple(dev.info) == (5, 0x057E, 0x0306) and dev.name == "Nintendo RVL-CNT-01"
        assert dev.inputs == [e.data for e in ours.events if e.device == idx]
        assert len(dev.inputs) > 1000
