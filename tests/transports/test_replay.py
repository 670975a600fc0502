"""ReplayTransport: fast and paced replay of recorded input reports."""

from __future__ import annotations

import io
import time

import pytest

from wiimocapd.errors import EndOfRecording, TransportError
from wiimocapd.transports.base import (
    DeviceInfo,
    MonotonicClock,
    TimedReport,
    Transport,
    VirtualClock,
)
from wiimocapd.transports.recording import RecordingWriter, parse_recording
from wiimocapd.transports.replay import ReplayTransport, replay_transports

INFO = DeviceInfo(serial="00:1F:32:00:00:01", path="replay:test#0")
REPORTS = [TimedReport(0.0, b"\x30\x00\x00"), TimedReport(0.01, b"\x30\x00\x08"),
           TimedReport(0.01, b"\x30\x00\x00"), TimedReport(0.5, b"\x30\x10\x00")]  # fmt: skip


def test_is_a_transport() -> None:
    assert isinstance(ReplayTransport([], INFO), Transport)


def test_fast_replay_returns_everything_then_end_of_recording() -> None:
    replay = ReplayTransport(iter(REPORTS), INFO, t0_offset=100.0)
    got = [replay.read(0.0) for _ in REPORTS]
    assert [r.data for r in got if r] == [r.data for r in REPORTS]
    assert [r.t for r in got if r] == [100.0, 100.01, 100.01, 100.5]
    with pytest.raises(EndOfRecording, match="end of recording"):
        replay.read(1.0)
    with pytest.raises(TransportError):  # EndOfRecording is a TransportError: readers reconnect
        replay.read(1.0)
    assert replay.n_read == 4


def test_paced_replay_follows_the_clock() -> None:
    clock = VirtualClock(50.0)
    replay = ReplayTransport(REPORTS, INFO, clock)
    assert replay.read(0.0) == TimedReport(50.0, REPORTS[0].data)  # due now
    assert replay.read(0.004) is None and clock.now() == pytest.approx(50.004)  # not yet due
    r = replay.read(0.1)
    assert r is not None and r.t == pytest.approx(50.01) and clock.now() == r.t
    r = replay.read(0.0)  # same recorded time: immediate
    assert r is not None and r.data == REPORTS[2].data and clock.now() == pytest.approx(50.01)
    clock.advance_to(51.0)  # reader fell behind: the late report comes at once with its due time
    r = replay.read(0.0)
    assert r is not None and r.t == pytest.approx(50.5)
    with pytest.raises(EndOfRecording):
        replay.read(0.1)


def test_paced_offset_and_origin() -> None:
    clock = VirtualClock(10.0)
    replay = ReplayTransport(REPORTS[1:2], INFO, clock, t0_offset=1.0, origin=5.0)
    r = replay.read(0.0)  # due at 5 + 0.01 + 1 = 6.01 < 10: immediate
    assert r is not None and r.t == pytest.approx(6.01) and clock.now() == 10.0


def test_real_clock_pacing_waits() -> None:
    replay = ReplayTransport(
        [TimedReport(0.0, b"\x30\x00\x00"), TimedReport(0.03, b"\x30\x00\x01")],
        INFO,
        MonotonicClock(),
    )
    start = time.monotonic()
    assert replay.read(0.5) is not None and replay.read(0.5) is not None
    assert 0.025 <= time.monotonic() - start < 0.5


def test_writes_are_recorded_and_dropped_and_close() -> None:
    replay = ReplayTransport(REPORTS, INFO)
    replay.write(b"\x12\x04\x35")
    replay.write(bytearray(b"\x15\x00"))
    assert replay.written == [b"\x12\x04\x35", b"\x15\x00"]
    assert replay.read(0.0) is not None  # no reply to the writes: only the recording
    replay.close()
    with pytest.raises(TransportError, match="closed"):
        replay.read(0.0)
    with pytest.raises(TransportError, match="closed"):
        replay.write(b"\x15\x00")


def test_replay_transports_one_per_device_shared_origin() -> None:
    buf = io.StringIO()
    with RecordingWriter(buf) as w:
        a = w.add_device(DeviceInfo(serial="00:1F:32:00:00:0A"))
        b = w.add_device(DeviceInfo(serial="00:1F:32:00:00:0B"))
        w.write_event(a, 7.0, b"\x30\x00\x00")
        w.write_event(b, 7.002, b"\x30\x00\x01")
        w.write_event(a, 7.01, b"\x30\x00\x02")
    rec = parse_recording(buf.getvalue().splitlines(), "two.hid")
    clock = VirtualClock(3.0)
    ta, tb = replay_transports(rec, clock)
    assert ta.info.serial == "00:1F:32:00:00:0A" and tb.info.serial == "00:1F:32:00:00:0B"
    assert ta.info.path == "replay:two.hid#0"
    rb = tb.read(1.0)  # device b's first report is due 2 ms after the shared origin
    assert rb is not None and rb.t == pytest.approx(3.002)
    ra = ta.read(1.0)  # device a's first one was due at the origin: comes at once
    assert ra is not None and ra.t == pytest.approx(3.0)
    ra = ta.read(1.0)
    assert ra is not None and ra.data == b"\x30\x00\x02" and ra.t == pytest.approx(3.01)
    fast = replay_transports(rec)
    times = [r.t for r in (fast[0].read(0), fast[0].read(0)) if r is not None]
    assert times == [0.0, pytest.approx(0.01)]
