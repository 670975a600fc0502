"""``wiimocapd run`` in a subprocess, subscribed over loopback TCP: the acceptance of issue 5.

The replay test uses ``--wait-subscriber``: the daemon binds an XPUB socket and starts the
recording only once our subscription has reached it, so even ``--fast`` loses nothing to
ZeroMQ's slow joiner, and ``--sndhwm`` is raised so that a replay faster than we read is queued,
not dropped. The signal tests use the paced replay, as the demo does.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from daemon_support import RECORDING, free_port, model_path, start_daemon, stop

from wiimocapd.cli import main
from wiimocapd.model.runtime import frame_availability, load_pose_model
from wiimocapd.publish.publisher import Subscriber
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.transports.recording import read_recording

RATE_HZ = 60.0


def collect(sub: Subscriber, proc, idle_s: float = 1.5, limit_s: float = 30.0) -> list:
    """Messages until the daemon has exited and nothing came for ``idle_s``."""
    got = []
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        msg = sub.recv(timeout_s=idle_s)
        if msg is None:
            if proc.poll() is not None:
                break
            continue
        got.append(msg)
    return got


def test_replay_stream_is_contiguous_60hz_and_matches_offline_prediction(tmp_path: Path) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    model = model_path("ridge")
    with Subscriber(endpoint, [""], rcvhwm=100_000) as sub:
        proc = start_daemon("--replay", str(RECORDING), "--fast", "--model", str(model),
                            "--pub", endpoint, "--sndhwm", "100000", "--wait-subscriber", "20",
                            stderr_path=tmp_path / "daemon.log")
        try:
            got = collect(sub, proc)
        finally:
            stop(proc)
    assert proc.returncode == 0, (tmp_path / "daemon.log").read_text()[-2000:]

    poses = [b for t, b in got if t == "pose"]
    sensors = [b for t, b in got if t == "sensors"]
    # offline: the same recording through the same capture code, predicted in one batch
    frames = replay_frames(read_recording(RECORDING))
    X = np.stack([f.accel_g.reshape(-1) for f in frames])
    available = np.stack([frame_availability(f.connected, f.ticks_since_fresh) for f in frames])
    expected = load_pose_model(model).predict(X, available, smooth="causal")

    seqs = [p["seq"] for p in poses]
    assert seqs == list(range(len(frames))), "every frame once, in order, seq +1"
    t = np.array([p["t"] for p in poses])
    np.testing.assert_allclose(t, [f.t for f in frames], atol=1e-9)
    np.testing.assert_allclose(np.diff(t), 1.0 / RATE_HZ, atol=1e-9)  # 60 Hz of recording time
    q = np.array([p["quat"] for p in poses])
    np.testing.assert_allclose(np.linalg.norm(q, axis=2), 1.0, atol=1e-9)
    assert np.abs(q - expected).max() < 1e-5
    assert [s["seq"] for s in sensors] == seqs
    np.testing.assert_allclose(np.array([s["accel_g"] for s in sensors]),
                               np.stack([f.accel_g for f in frames]), atol=1e-12)
    # late joiners: a skeleton at least every 60 poses (1 s), status about once a second
    topics = [tp for tp, _ in got]
    skel_at = [i for i, tp in enumerate(topics) if tp == "skeleton"]
    assert skel_at and skel_at[0] < topics.index("pose")
    poses_between = np.diff([topics[:i].count("pose") for i in skel_at + [len(topics)]])
    assert poses_between.max() <= 61
    statuses = [b for tp, b in got if tp == "status"]
    assert len(frames) / RATE_HZ - 1 <= len(statuses) <= len(frames) / RATE_HZ + 1
    last = statuses[-1]["controllers"]
    assert [c["state"] for c in last] == ["streaming"] * 4
    assert [c["serial"] for c in last] == [f"00:1F:32:00:00:0{i}" for i in range(4)]


def _first_pose(sub: Subscriber, timeout_s: float = 15.0) -> dict:
    """Wait for the daemon to start (imports, model) and stream."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = sub.recv(timeout_s=0.2)
        if msg is not None and msg[0] == "pose":
            return msg[1]
    raise AssertionError("no pose from the daemon")


def _poses_for(sub: Subscriber, seconds: float) -> list[dict]:
    out, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = sub.recv(timeout_s=0.2)
        if msg is not None and msg[0] == "pose":
            out.append(msg[1])
    return out


def _log_events(path: Path) -> list[dict]:
    events = []
    for line in path.read_text().splitlines():
        if line.startswith("<") and ">" in line:
            events.append(json.loads(line.split(">", 1)[1]))
    return events


def test_sigterm_stops_cleanly_within_a_second(tmp_path: Path) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with Subscriber(endpoint, ["pose"]) as sub:
        proc = start_daemon("--replay", str(RECORDING), "--loop", "--model",
                            str(model_path("ridge")), "--pub", endpoint,
                            "--wait-subscriber", "20", stderr_path=tmp_path / "daemon.log")
        try:
            _first_pose(sub)
            t0 = time.monotonic()
            poses = _poses_for(sub, 1.0)
            rate = len(poses) / (time.monotonic() - t0)
            took = stop(proc)
        finally:
            stop(proc)
    print(f"paced rate {rate:.1f} Hz, SIGTERM -> exit in {took * 1000:.0f} ms")
    assert 45 <= rate <= 75  # paced as recorded, 60 Hz on the wall clock
    assert proc.returncode == 0
    assert took < 1.0
    stopped = [e for e in _log_events(tmp_path / "daemon.log") if e["event"] == "daemon_stopped"]
    assert stopped and stopped[0]["reason"] == "SIGTERM"


def test_sighup_reloads_model_and_config_without_dropping_the_stream(tmp_path: Path) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    cfg = tmp_path / "wiimocapd.toml"
    cfg.write_text(f'[model]\npath = "{model_path("mean")}"\n'
                   f'[publish]\nendpoints = ["{endpoint}"]\n')
    log = tmp_path / "daemon.log"
    with Subscriber(endpoint, ["pose", "skeleton"], rcvhwm=10_000) as sub:
        proc = start_daemon("--config", str(cfg), "--replay", str(RECORDING), "--loop",
                            "--wait-subscriber", "20", stderr_path=log)
        try:
            before = [_first_pose(sub), *_poses_for(sub, 0.8)]
            cfg.write_text(f'[model]\npath = "{model_path("ridge")}"\n'
                           f'[publish]\nendpoints = ["{endpoint}"]\n'
                           '[logging]\nlevel = "debug"\n[smoothing]\nfilter = "one_euro"\n')
            proc.send_signal(signal.SIGHUP)
            after = _poses_for(sub, 1.2)
        finally:
            stop(proc)
    assert proc.returncode == 0
    seqs = [p["seq"] for p in before + after]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "no pose lost across the reload"
    events = _log_events(log)
    reloaded = [e for e in events if e["event"] == "reloaded"]
    assert len(reloaded) == 1 and reloaded[0]["model"].endswith("ridge.npz")
    assert reloaded[0]["smoothing"] == "one_euro"  # [smoothing] re-read with the rest
    # endpoints unchanged: not re-bound (a re-bind would make subscribers reconnect)
    assert sum(e["event"] == "publisher_bound" for e in events) == 1
    assert [e for e in events if e["event"] == "reload_started"]


# ------------------------------------------------------------------ refusals: one line, exit 1


def _refusal(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    rc = main(["run", "--replay", str(RECORDING), "--fast", "--seconds", "0.1", *argv])
    err = capsys.readouterr().err
    assert rc == 1
    lines = [ln for ln in err.splitlines() if ln.startswith("wiimocapd run: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    # one message; a config with several bad keys lists them on indented lines below it
    return err[err.index(lines[0]):]


def test_bad_config_value_exits_with_a_message_naming_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[capture]\nrate_hz = -5\n")
    assert "capture.rate_hz" in _refusal(capsys, "--config", str(cfg))
    cfg.write_text("[capture\n")
    assert "not valid TOML" in _refusal(capsys, "--config", str(cfg))
    assert "not found" in _refusal(capsys, "--config", str(tmp_path / "missing.toml"))


def test_corrupt_or_missing_model_exits_with_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "model.npz"
    bad.write_bytes(b"PK\x03\x04 definitely not a model")
    assert str(bad) in _refusal(capsys, "--model", str(bad))
    assert "not found" in _refusal(capsys, "--model", str(tmp_path / "none.npz"))


def test_model_that_does_not_fit_the_configured_sensors_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "swapped.toml"
    # slot 0 with the Wii Remote on the upper arm and the Nunchuk on the forearm: the model was
    # trained the other way round
    cfg.write_text('[[controllers.slot]]\nslot = 0\nremote = "upperarm_l"\n'
                   'nunchuk = "forearm_l"\n')
    line = _refusal(capsys, "--config", str(cfg), "--model", str(model_path("ridge")))
    assert "does not fit the configured sensors" in line and "upperarm_l" in line
