"""The whole capture path beside the simulated hid-wiimote, with clones, and through any driver.

Virtual time, deterministic. The figures of the acceptance run (600 s) are printed by
``tools/bench-kernel-coexist``; here shorter runs hold the same properties.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import structlog

import wiimocapd.logs
from wiimocapd.capture import sources
from wiimocapd.capture.health import stream_health
from wiimocapd.capture.link import ControllerLink
from wiimocapd.capture.pipeline import run_timeline
from wiimocapd.capture.snapshot import SnapshotBuffer
from wiimocapd.cli import main
from wiimocapd.commands.inspect import inspect_recording
from wiimocapd.controller import AccelSample, Notice, SensorPresence, SessionEvent, Streaming
from wiimocapd.transports.base import DeviceInfo, TimedReport
from wiimocapd.transports.link_profiles import LINK_PROFILES
from wiimocapd.transports.recording import RecordedEvent, Recording, parse_recording, read_recording

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "fixtures" / "sim-4x-swing.hid"


@pytest.fixture(autouse=True)
def _quiet() -> Iterator[None]:
    with structlog.testing.capture_logs():
        yield


def _health(frames: list[Any]) -> Any:
    return stream_health([f.fresh for f in frames], [f.connected for f in frames])


def _nunchuk_kinds(run: sources.CaptureRun) -> list[str]:
    return [lk.session.extension.value for lk in run.links]  # type: ignore[union-attr]


def test_beside_hid_wiimote_every_sensor_stays_fresh() -> None:
    run = sources.simulated_run(40.0, kernel="hid-wiimote", seed=1)
    frames = list(run.frames)
    health = _health(frames)
    assert health.start < 60  # streaming within a second
    assert health.worst_fresh_fraction >= 0.96, health
    assert health.worst_stale_s <= 0.25, health
    assert health.drops == (0,) * 8 and _nunchuk_kinds(run) == ["nunchuk"] * 4
    # the kernel did fight: foreign replies and our mode re-sent, and it polled the MotionPlus
    for lk, sim in zip(run.links, run.sims, strict=True):
        st = lk.session.stats  # type: ignore[union-attr]
        assert sum(st.foreign.values()) > 20 and st.mode_resends > 2
        assert sum(w[:5] == bytes.fromhex("1604a600f0") for w in sim.kernel_written) >= 9


def test_beside_hid_wiimote_on_a_harsh_link_every_nunchuk_is_kept() -> None:
    run = sources.simulated_run(40.0, kernel="hid-wiimote", profile="harsh", seed=2)
    frames = list(run.frames)
    health = _health(frames)
    assert _nunchuk_kinds(run) == ["nunchuk"] * 4
    assert health.drops[1::2] == (0,) * 4 and health.worst_stale_s < 1.0, health


def test_a_recording_beside_hid_wiimote_replays_to_the_same_frames() -> None:
    buf = io.StringIO()
    live = sources.write_simulated_recording(buf, 10.0, kernel="hid-wiimote", seed=4)
    again = list(sources.simulated_run(10.0, kernel="hid-wiimote", seed=4).frames)
    recording = parse_recording(buf.getvalue().splitlines(), "kernel.hid")
    replayed = list(sources.capture_recording(recording))
    m = min(len(again), len(replayed))
    assert m >= 599 and sum(lk.stats.reports for lk in live.links) > 3000
    a, b = (np.stack([f.accel_g for f in fr[:m]]) for fr in (again, replayed))
    assert (np.abs(a - b).max(axis=(1, 2)) > 1e-9).mean() <= 0.005
    report = inspect_recording(recording)
    for dev in report["devices"]:
        assert dev["extension"] == "nunchuk" and dev["foreign_replies"] > 10


def _padded(recording: Recording, size: int = 22) -> Recording:
    events = [RecordedEvent(e.device, e.t, e.data.ljust(size, b"\x00"), e.line)
              for e in recording.events]
    return Recording(recording.devices, events, recording.comments, recording.path)


def test_a_recording_padded_to_22_bytes_replays_to_the_same_frames(tmp_path: Path) -> None:
    plain = read_recording(FIXTURE)
    padded_file = tmp_path / "padded.hid"
    lines = []
    for line in FIXTURE.read_text().splitlines():
        if line.startswith("E: "):
            stamp, _n, *data = line[3:].split()
            data = (data + ["00"] * 22)[: max(22, len(data))]
            line = f"E: {stamp} {len(data)} {' '.join(data)}"
        lines.append(line)
    padded_file.write_text("\n".join(lines) + "\n")
    padded = read_recording(padded_file)
    assert {len(e.data) for e in padded.events} == {22} and padded.events[0].data[0] == 0x20
    assert [e.data for e in padded.events] == [e.data for e in _padded(plain).events]

    a = list(sources.capture_recording(plain))
    b = list(sources.capture_recording(padded))
    assert len(a) == len(b) == 720
    for x, y in zip(a, b, strict=True):
        assert x.t == y.t and np.array_equal(x.accel_g, y.accel_g)
        assert np.array_equal(x.fresh, y.fresh) and np.array_equal(x.connected, y.connected)

    # inspect reads it as it reads the plain file
    rp, rq = inspect_recording(plain), inspect_recording(padded)
    for dp, dq in zip(rp["devices"], rq["devices"], strict=True):
        for key in ("calibration", "extension", "mode", "accel_g", "unusable", "state"):
            assert dq[key] == dp[key], key
        assert dq["extension"] == "nunchuk" and not any(dq["unusable"].values())


def test_inspect_command_on_a_padded_recording(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    original = wiimocapd.logs.configure_logging
    monkeypatch.setattr(wiimocapd.logs, "configure_logging",
                        lambda *a, **k: original(*a, **{**k, "cache": False}))
    out = tmp_path / "clone.hid"
    assert main(["record", "--simulate", "--fast", "--seconds", "3", "--profile", "clone",
                 "--out", str(out)]) == 0
    rec = read_recording(out)
    assert {len(e.data) for e in rec.events} == {22}
    capsys.readouterr()
    assert main(["inspect", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [d["extension"] for d in report["devices"]] == ["nunchuk"] * 4
    assert all(d["calibration"]["nunchuk"]["source"] == "nunchuk" for d in report["devices"])
    structlog.reset_defaults()


def test_default_simulator_output_is_still_the_committed_fixture() -> None:
    # tools/make-fixtures' recipe: other engineers rely on byte-identical simulated recordings
    from datetime import datetime, timezone

    profile, spike = "realistic", 2e-3
    buf = io.StringIO()
    sources.write_simulated_recording(
        buf, 12.0, profile=profile, seed=2,
        description=(f"tools/make-fixtures: 4 simulated controllers with Nunchuks, "
                     f"arm_swing_source, {profile} link {LINK_PROFILES[profile]} with "
                     f"spike_rate {spike}, seed 2, 12.0 s"),
        created=datetime(2026, 1, 1, tzinfo=timezone.utc), spike_rate=spike)
    def body(text: str) -> list[str]:  # the committed header comment predates the writer's
        return [line for line in text.splitlines() if not line.startswith("#")]

    assert body(buf.getvalue()) == body(FIXTURE.read_text())


# --- a link drives any controller through its session factory ----------------------------------


class _Attached(SensorPresence):
    sensor = "ankle"  # type: ignore[assignment]
    present = False  # type: ignore[assignment]
    detail = "unplugged"  # type: ignore[assignment]


class _Said(Notice):
    event = "hello"
    level = "info"

    def fields(self) -> dict[str, Any]:
        return {"n": 1}


class _Fake:
    """A controller that is not a Wii Remote: one sensor per report byte value."""

    made: ClassVar[list[tuple[int, DeviceInfo, dict[str, Any]]]] = []

    def __init__(self, slot: int, info: DeviceInfo, **kwargs: Any) -> None:
        self.made.append((slot, info, kwargs))
        self.stats = type("S", (), {"unusable": {}})()
        self._out: list[bytes] = []

    def start(self, t: float) -> None:
        self._out.append(b"\x01hello")

    def receive(self, data: bytes, t: float) -> list[SessionEvent]:
        sensor = {1: "wrist", 2: "ankle"}[data[0]]
        events: list[SessionEvent] = [AccelSample(t, sensor, (), (0.0, data[1] / 10, 1.0))]
        if data[0] == 2 and data[1] == 9:
            events += [_Attached(), _Said()]
        return events

    def poll(self, t: float) -> list[SessionEvent]:
        return [Streaming(7)] if t > 0.05 else []

    def outgoing(self) -> list[bytes]:
        out, self._out = self._out, []
        return out


class _Wire:
    info = DeviceInfo(name="Other Pad", vendor_id=0x1234, product_id=0x5678, serial="AB")

    def __init__(self) -> None:
        self.reports = [TimedReport(0.01 * (i + 1), bytes([1 + i % 2, i % 10])) for i in range(30)]
        self.written: list[bytes] = []

    def read(self, timeout_s: float) -> TimedReport | None:
        if not self.reports:
            from wiimocapd.errors import EndOfRecording
            raise EndOfRecording("done")
        return self.reports.pop(0)

    def write(self, data: bytes) -> None:
        self.written.append(data)

    def close(self) -> None:
        pass


def test_a_link_drives_any_controller_through_its_session_factory() -> None:
    buffer = SnapshotBuffer(("wrist", "x", "ankle"), kinds=("remote", "nunchuk", "remote"))
    wire = _Wire()
    link = ControllerLink(5, buffer, sensors={"wrist": 0, "ankle": 2},
                          session_factory=_Fake, transport=wire, session_kwargs={"k": 3})
    with structlog.testing.capture_logs() as logs:
        frames = list(run_timeline([link], buffer))
    assert _Fake.made[-1] == (5, wire.info, {"k": 3}) and wire.written == [b"\x01hello"]
    assert [f.fresh.tolist() for f in frames[:2]] == [[True, False, False], [True, False, True]]
    assert link.stats.state == "streaming" and link.stats.extension == "unplugged"
    assert not frames[-1].connected[2] and frames[-1].connected[0]  # the ankle came off
    assert {"event": "hello", "n": 1, "slot": 5, "log_level": "info"} in logs


def test_kernel_option_of_the_simulating_commands(capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    original = wiimocapd.logs.configure_logging
    monkeypatch.setattr(wiimocapd.logs, "configure_logging",
                        lambda *a, **k: original(*a, **{**k, "cache": False}))
    assert main(["capture", "--simulate", "--kernel", "hid-wiimote", "--fast", "--seconds", "2",
                 "--jsonl"]) == 0
    frames = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(frames) == 120 and all(frames[-1]["fresh"]) and all(frames[-1]["connected"])
    for argv in (["capture", "--kernel", "hid-wiimote", "--seconds", "1"],
                 ["record", "--kernel", "hid-wiimote", "--out", "/dev/null", "--seconds", "1"],
                 ["run", "--kernel", "hid-wiimote", "--seconds", "1"]):
        assert main(argv) == 1, argv
        assert "--kernel needs --simulate" in capsys.readouterr().err
    structlog.reset_defaults()
