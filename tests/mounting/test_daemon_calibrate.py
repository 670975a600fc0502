"""``wiimocapd calibrate`` against a running ``wiimocapd run --simulate``: the simulated wearers
follow their remotes' guidance, the stream keeps flowing (flagged), status shows the state, the
files are written, and a restarted daemon loads them."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

from daemon_support import (
    ROOT,
    daemon_env,
    free_port,
    model_path,
    replay_stream,
    start_daemon,
    stop,
)

from wiimocapd.publish.publisher import Subscriber


def _config(tmp_path: Path) -> Path:
    cfg = tmp_path / "wiimocapd.toml"
    cfg.write_text(f'[mounting]\ndir = "{tmp_path / "state"}"\nprepare_s = 0.8\nhold_s = 0.8\n'
                   f'[control]\nsocket = "{tmp_path / "run" / "control.sock"}"\n')
    return cfg


def _calibrate(cfg: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wiimocapd", "calibrate", "--config", str(cfg),
                           *extra], cwd=ROOT, env=daemon_env(), capture_output=True, text=True,
                          timeout=60, check=False)


def _status(sock: Path) -> dict:
    """The daemon's calibration state, asked in-process over the control socket."""
    from wiimocapd.control import request

    return next(m for m in request(sock, "status", 10.0) if "mounting" in m)["mounting"]


def _wait_for(path: Path, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def _log(path: Path) -> list[dict]:
    return [json.loads(line.split(">", 1)[1]) for line in path.read_text().splitlines()
            if line.startswith("<") and ">" in line]


def test_calibrate_a_running_simulated_daemon_and_restart(tmp_path):
    cfg = _config(tmp_path)
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    model = str(model_path("ridge"))
    sock = tmp_path / "run" / "control.sock"
    got: list[tuple[str, dict]] = []
    stop_reading = threading.Event()
    with Subscriber(endpoint, ["pose", "status"], rcvhwm=100_000) as sub:
        proc = start_daemon("--simulate", "--config", str(cfg), "--model", model, "--pub",
                            endpoint, stderr_path=tmp_path / "first.log")
        try:
            _wait_for(sock)

            def read() -> None:
                while not stop_reading.is_set():
                    msg = sub.recv(timeout_s=0.1)
                    if msg is not None:
                        got.append(msg)

            reader = threading.Thread(target=read)
            reader.start()
            time.sleep(1.0)
            before = _status(sock)
            done = _calibrate(cfg)
            time.sleep(1.1)
            after = _status(sock)
            printed = _calibrate(cfg, "--status")
            stop_reading.set()
            reader.join()
        finally:
            stop(proc)
    assert proc.returncode == 0, (tmp_path / "first.log").read_text()[-2000:]
    assert before["state"] == "needed" and before["calibrated"] == []
    assert done.returncode == 0, done.stdout + done.stderr
    assert "pose 1/2 'stand'" in done.stdout and "pose 2/2 'forward'" in done.stdout
    assert "calibrated: saved" in done.stdout and "forearm_l" in done.stdout
    assert after["state"] == "calibrated" and len(after["calibrated"]) == 8
    assert "state: calibrated" in printed.stdout
    files = sorted(p.name for p in (tmp_path / "state").iterdir())
    assert files == [f"00-1F-32-00-00-0{i}.toml" for i in range(4)]
    # the stream flowed throughout, flagged while calibrating; status showed the poses
    poses = [b for t, b in got if t == "pose"]
    seqs = [p["seq"] for p in poses]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert any("calibrating" in p["flags"] for p in poses)
    assert not any("calibrating" in p["flags"] for p in poses[-30:])
    states = [(b["mounting"]["state"], b["mounting"].get("pose")) for t, b in got
              if t == "status"]
    assert ("needed", None) in states and ("calibrated", None) == states[-1]
    assert any(s[0] in ("prepare", "hold") for s in states)
    # restart: the calibrations are loaded, nothing is needed
    proc = start_daemon("--simulate", "--config", str(cfg), "--model", model, "--pub",
                        f"tcp://127.0.0.1:{free_port()}", stderr_path=tmp_path / "second.log")
    try:
        _wait_for(sock)
        deadline = time.monotonic() + 10.0
        while True:  # until the remotes are connected and their calibrations apply
            status = _status(sock)
            if len(status["calibrated"]) == 8 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        stop(proc)
    loaded = [e for e in _log(tmp_path / "second.log") if e["event"] == "calibrations_loaded"]
    assert loaded and loaded[0]["controllers"] == [f"00:1F:32:00:00:0{i}" for i in range(4)]
    assert status["state"] == "calibrated" and len(status["calibrated"]) == 8, status


def test_a_replay_gives_the_poses_of_its_calibration_in_every_command(tmp_path):
    """A recording with A+B and the still poses: ``run --replay``, ``capture --replay``,
    ``eval`` and ``export`` all apply the calibration it holds, from where it took effect."""
    import numpy as np
    import structlog
    from fixture_files import MOCAP

    from wiimocapd.cli import main
    from wiimocapd.commands.evaluate import evaluate_pair
    from wiimocapd.model.runtime import frame_availability, load_pose_model
    from wiimocapd.synthesis.calibration_poses import add_calibration_poses
    from wiimocapd.layout import DEFAULT_LAYOUT
    from wiimocapd.synthesis.profiles import get_profile
    from wiimocapd.synthesis.straps import draw_straps
    from wiimocapd.synthesis.sync_take import replay_frames
    from wiimocapd.synthesis.synth import synthesize_session
    from wiimocapd.synthesis.takes import load_take
    from wiimocapd.skeleton.bvh import read_bvh
    from wiimocapd.stages.calibration import calibrate_offline, recording_slots
    from wiimocapd.transports.recording import read_recording

    take, script = add_calibration_poses(load_take(MOCAP / "dataset-1_bow_normal_001.bvh"),
                                         DEFAULT_LAYOUT, np.random.default_rng(0))
    hid = tmp_path / "cal.hid"
    with open(hid, "w") as f, structlog.testing.capture_logs():
        synthesize_session(take, profile=get_profile("realistic"), seed=5, out=f,
                           straps=draw_straps(DEFAULT_LAYOUT, np.random.default_rng(1), 45.0),
                           buttons=script.buttons_at)
    rec = read_recording(hid)
    with structlog.testing.capture_logs():
        raw = replay_frames(rec, DEFAULT_LAYOUT)
        frames, stage = calibrate_offline(raw, DEFAULT_LAYOUT.names, recording_slots(
            [d.info.serial for d in rec.devices], DEFAULT_LAYOUT.slot_sensors))
    assert stage.last_result == "ok"
    model_file = model_path("ridge")
    model = load_pose_model(model_file)
    X = np.stack([f.accel_g.reshape(-1) for f in frames])
    av = np.stack([frame_availability(f.connected, f.ticks_since_fresh) for f in frames])
    expected = model.predict(X, av, smooth="causal")
    # run --replay: the daemon's stream
    poses = [b for _, b in replay_stream(hid, model_file, tmp_path / "replay.log", ("pose",))]
    q = np.array([p["quat"] for p in poses])
    assert len(q) == len(frames) and np.abs(q - expected).max() < 1e-5
    assert any("calibrating" in p["flags"] for p in poses)
    # capture --replay: the calibrated frames
    out = tmp_path / "frames.jsonl"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), structlog.testing.capture_logs():
        assert main(["capture", "--replay", str(hid), "--fast", "--jsonl"]) == 0
    lines = [json.loads(x) for x in buf.getvalue().splitlines()]
    out.write_text(buf.getvalue())
    np.testing.assert_allclose(np.array([x["accel_g"] for x in lines]),
                               np.stack([f.accel_g for f in frames]), atol=1e-4)
    # export and eval: the same calibrated poses
    bvh = tmp_path / "poses.bvh"
    with structlog.testing.capture_logs():
        assert main(["export", "--hid", str(hid), "--out", str(bvh), "--model", str(model_file),
                     "--smooth", "causal"]) == 0
    assert read_bvh(bvh).n_frames == len(frames)
    gt = tmp_path / "gt.bvh"
    from wiimocapd.skeleton.bvh import write_bvh
    from wiimocapd.skeleton.jointset import pose_to_motion
    from wiimocapd.skeleton.kinematics import motion_to_clip

    write_bvh(motion_to_clip(pose_to_motion(take.pose, take.skeleton), with_positions="auto"),
              gt)
    with structlog.testing.capture_logs():
        _, est, _ = evaluate_pair(model, str(gt), str(hid), smooth="causal", score="all")
    n = min(len(est), len(expected))
    assert np.abs(est[:n] - expected[:n]).max() < 1e-5
