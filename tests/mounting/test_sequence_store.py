"""The guided sequence's timing and guidance, the A+B trigger, and the per-address TOML files."""

from __future__ import annotations

import os

import numpy as np
import pytest
import structlog

from wiimocapd.errors import ConfigError
from wiimocapd.mounting.sequence import (
    ALL_LEDS,
    TRIGGER_BUTTONS,
    GuidedSequence,
    SequenceTiming,
    TriggerDetector,
)
from wiimocapd.mounting.store import (
    CalibrationStore,
    ControllerCalibration,
    StoredMounting,
    dumps,
    file_name,
)

A, B, HOME = 0x0008, 0x0004, 0x0080


def test_trigger_fires_once_after_two_seconds_of_both_buttons_and_needs_a_release():
    trig = TriggerDetector()
    fired = [t for t in np.arange(0, 6, 1 / 60) if trig.update(0, t, A | B | HOME)]
    assert len(fired) == 1 and abs(fired[0] - 2.0) < 1 / 60
    assert not any(trig.update(1, t, A) for t in np.arange(0, 5, 1 / 60))  # A alone: never
    trig.update(0, 6.0, 0)  # released: may fire again
    assert [t for t in np.arange(6.1, 9, 1 / 60) if trig.update(0, t, TRIGGER_BUTTONS)]


def test_phases_and_what_the_remotes_show():
    seq = GuidedSequence(10.0, ("forearm_l",), (0,), timing=SequenceTiming(3.0, 2.0, 2.0))
    assert seq.phase(10.1)[:2] == ("prepare", 0) and seq.indication(10.1).rumble
    assert seq.phase(13.5)[:2] == ("hold", 0) and seq.indication(13.5) .leds == 0b0001
    assert not seq.indication(13.5).rumble
    blink = {seq.indication(15.0 + k / 60).leds for k in range(120)}
    assert blink == {0, 0b0011}  # second pose: LED1+2 blinking
    assert seq.indication(18.5).leds == 0b0011 and seq.phase(18.5)[:2] == ("hold", 1)
    assert seq.phase(20.1)[0] == "estimating"


def test_the_estimate_runs_at_the_end_and_shows_the_result():
    seq = GuidedSequence(0.0, ("forearm_l",), (0,), timing=SequenceTiming(1.0, 1.0, 2.0))
    for k in range(int(4.2 * 60)):  # never moved: refused
        if seq.feed(k / 60, np.array([[0.0, -1.0, 0.0]]), np.array([True])):
            break
    assert seq.error is not None and "forearm_l" in str(seq.error)
    assert seq.phase(4.5)[0] == "refused"
    assert {seq.indication(4.1 + k / 60).leds for k in range(60)} == {0b0101, 0b1010}
    assert seq.indication(7.0).leds is None  # back to the slot LED


def _cal(address: str = "00:1F:32:AA:BB:CC") -> ControllerCalibration:
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return ControllerCalibration(address, "2026-12-18T00:00:00Z", {
        "remote": StoredMounting("forearm_l", rot, {"angle_deg": 90.0}),
        "nunchuk": StoredMounting("upperarm_l", np.eye(3), {"angle_deg": 0.0})})


def test_store_round_trip_is_owner_only(tmp_path):
    store = CalibrationStore(tmp_path / "cal")
    path = store.save(_cal())
    assert path.name == file_name("00:1f:32:aa:bb:cc") == "00-1F-32-AA-BB-CC.toml"
    assert os.stat(path).st_mode & 0o777 == 0o600
    loaded = store.load_all()["00:1F:32:AA:BB:CC"]
    assert np.allclose(loaded.halves["remote"].rotation, _cal().halves["remote"].rotation)
    assert loaded.halves["nunchuk"].sensor == "upperarm_l"
    assert "rotation = [\n    [+0.0000000, -1.0000000, +0.0000000]," in path.read_text()


@pytest.mark.parametrize("text, key", [
    ("address = 3", "address"),
    ("address = '00:1F:32:AA:BB:CC'\n[remote]\nsensor = 'x'\nrotation = [[1, 0], [0, 1]]",
     "remote.rotation"),
    ("address = '00:1F:32:AA:BB:CC'\n[remote]\nsensor = 'x'\n"
     + "rotation = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]", "remote.rotation"),
    ("address = '00:1F:32:AA:BB:CC'\nwho = 1", "who"),
    ("address = [", "not valid TOML"),
])
def test_a_bad_file_names_file_and_key_and_is_skipped(tmp_path, text, key):
    (tmp_path / "bad.toml").write_text(text)
    CalibrationStore(tmp_path).save(_cal("00:1F:32:00:00:01"))
    with pytest.raises(ConfigError, match=key):
        CalibrationStore.load(tmp_path / "bad.toml")
    with structlog.testing.capture_logs() as logs:
        got = CalibrationStore(tmp_path).load_all()
    assert list(got) == ["00:1F:32:00:00:01"]
    assert any(e["event"] == "calibration_file_ignored" and "bad.toml" in e["error"] for e in logs)


def test_an_oversized_file_is_refused_before_parsing(tmp_path):
    (tmp_path / "big.toml").write_text("# " + "x" * 70_000)
    with pytest.raises(ConfigError, match="larger than"):
        CalibrationStore.load(tmp_path / "big.toml")


def test_dumps_escapes_strings():
    cal = _cal()
    cal.halves["remote"] = StoredMounting('fore"arm\n', np.eye(3), {})
    import tomllib

    assert tomllib.loads(dumps(cal))["remote"]["sensor"] == 'fore"arm\n'
    assert ALL_LEDS == 0b1111


def test_listen_shows_the_calibration_state():
    from wiimocapd.commands.listen import status_line

    body = {"controllers": [{"slot": 0, "state": "streaming", "reports_per_s": 100.0,
                             "dropped": 0, "battery": None}],
            "mounting": {"state": "hold", "pose": "forward"}}
    assert status_line(body).endswith("mounting:hold forward")
