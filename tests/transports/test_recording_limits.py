"""Recordings a hostile or broken recorder could write: bounded memory, bounded replay work,
one clear line for what cannot be replayed."""

from __future__ import annotations

import io
import tracemalloc
from pathlib import Path

import pytest
import structlog

from wiimocapd.capture.sources import REPLAY_MAX_GAP_S, capture_recording, replay_run
from wiimocapd.errors import RecordingError
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.transports.base import DeviceInfo
from wiimocapd.transports.recording import (
    MAX_LINE_CHARS,
    RecordingWriter,
    parse_recording,
    read_recording,
)
from wiimocapd.wiimote.identity import wiimote_info

FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "sim-4x-swing.hid"
WIIMOTE = wiimote_info(serial="00:1F:32:AA:BB:01", path="/dev/hidraw3")
KEYBOARD = DeviceInfo(name="Some Keyboard", vendor_id=0x046D, product_id=0xC31C)
CORE = bytes.fromhex("3160408482 9f".replace(" ", ""))


def text(events: list[tuple[int, float, bytes]], devices=(WIIMOTE,)) -> str:
    buf = io.StringIO()
    with RecordingWriter(buf, t0=0.0, created=False) as w:
        for d in devices:
            w.add_device(d)
        for dev, t, data in events:
            w.write_event(dev, t, data)
    return buf.getvalue()


def test_a_400_digit_timestamp_is_one_error_line() -> None:
    src = text([(0, 0.0, CORE)]) + "E: " + "9" * 400 + ".000000 6 31 60 40 84 82 9f\n"
    with pytest.raises(RecordingError, match=r"<rec>:\d+: E: timestamp of 400 digits"):
        parse_recording(src.splitlines(), "<rec>")


def test_a_line_without_end_is_not_read_whole(tmp_path: Path) -> None:
    path = tmp_path / "long.hid"
    path.write_text(text([(0, 0.0, CORE)]) + "# " + "x" * (64 * MAX_LINE_CHARS))
    tracemalloc.start()
    with pytest.raises(RecordingError, match="longer than"):
        read_recording(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 8 * MAX_LINE_CHARS


def test_parsed_events_take_less_memory_than_the_file() -> None:
    lines = FIXTURE.read_text().splitlines()
    size = sum(len(line) + 1 for line in lines)
    tracemalloc.start()
    rec = parse_recording(lines, "fixture")
    held = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(rec.events) > 4000
    assert held < size, f"{held} bytes held for a {size}-byte recording"  # ~8.6x before
    assert rec.events[5] == list(rec.events)[5] and rec.events[-1].line == len(lines)


@pytest.mark.parametrize("body, match", [
    ("", "no input reports"),
    ("# only\n# comments\n", "no input reports"),
])
def test_nothing_to_replay_is_an_error(tmp_path: Path, body: str, match: str) -> None:
    path = tmp_path / "r.hid"
    path.write_text(text([]) + body)
    with pytest.raises(RecordingError, match=match):
        replay_run(path)
    with pytest.raises(RecordingError, match=match):
        replay_frames(read_recording(path))


def test_one_instant_is_nothing_to_replay(tmp_path: Path) -> None:
    path = tmp_path / "r.hid"
    path.write_text(text([(0, 1.5, CORE)] * 3))
    with pytest.raises(RecordingError, match=r"r.hid:\d+: every report is at the same time"):
        replay_run(path)


def test_a_recording_of_something_else_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "kbd.hid"
    path.write_text(text([(0, 0.0, b"\x01\x00"), (0, 0.5, b"\x01\x04")], devices=(KEYBOARD,)))
    with pytest.raises(RecordingError, match=r"kbd.hid:\d+: no Wii Remote among the recorded "
                                             r"devices \(046d:c31c 'Some Keyboard'\)"):
        list(capture_recording(path))
    with pytest.raises(RecordingError, match="no Wii Remote"):
        replay_frames(read_recording(path))


def test_another_device_beside_the_remotes_is_skipped_and_said(tmp_path: Path) -> None:
    events = [(1, k / 100, CORE) for k in range(100)] + [(0, 0.5, b"\x01\x00")]
    path = tmp_path / "mixed.hid"
    path.write_text(text(sorted(events, key=lambda e: e[1]), devices=(KEYBOARD, WIIMOTE)))
    with structlog.testing.capture_logs() as logs:
        frames = list(capture_recording(path))
    assert len(frames) >= 59
    assert any(e["event"] == "device_ignored" and e["reason"] == "not a Wii Remote"
               for e in logs)


def test_a_long_silence_is_skipped_not_replayed(tmp_path: Path) -> None:
    """An 11-day jump in the timestamps was 57 million frames of --fast output."""
    day = 86400.0
    events = [(0, k / 100, CORE) for k in range(100)] + \
             [(0, 11 * day + k / 100, CORE) for k in range(100)]
    path = tmp_path / "gap.hid"
    path.write_text(text(events))
    with structlog.testing.capture_logs() as logs:
        frames = list(capture_recording(path))
    assert len(frames) < 200
    t = [f.t for f in frames]
    assert max(b - a for a, b in zip(t, t[1:], strict=False)) > day  # the jump shows in t
    skipped = [e for e in logs if e["event"] == "replay_gap_skipped"]
    assert len(skipped) == 1 and skipped[0]["gap_s"] > 10 * day
    # a silence shorter than the limit is replayed as it was
    short = [(0, k / 100, CORE) for k in range(100)] + \
            [(0, 1.0 + REPLAY_MAX_GAP_S * 0.9 + k / 100, CORE) for k in range(100)]
    path.write_text(text(short))
    with structlog.testing.capture_logs() as logs:
        frames = list(capture_recording(path))
    assert not any(e["event"] == "replay_gap_skipped" for e in logs)
    assert len(frames) == pytest.approx((2.0 + REPLAY_MAX_GAP_S * 0.9) * 60, abs=3)
