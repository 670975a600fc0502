"""`wiimocapd train / eval / export` and the bundled default model."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wiimocapd.cli import main
from wiimocapd.model.runtime import load_pose_model

ROOT = Path(__file__).resolve().parent.parent
FIX = ROOT / "fixtures"
DEMO_HID = FIX / "demo.hid"
DEMO_GT = FIX / "demo.gt.bvh"
DEFAULT = ROOT / "wiimocapd" / "data" / "default-model.npz"


@pytest.fixture(scope="module")
def db_path(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "tests" / "model"))
    from synthetic_db import synthetic_db  # the model tests' synthetic database

    p = tmp_path_factory.mktemp("db") / "db.npz"
    synthetic_db(n_clips=3, frames=120).save(p)
    return p


def test_train_from_database_and_sensor_subset(db_path, tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["train", "--database", str(db_path), "--method", "knn", "--out", str(out),
                 "--sensors", "forearm_l,forearm_r,shin_l,shin_r", "--param", "k=3"]) == 0
    m = load_pose_model(out)
    assert m.method == "knn" and m.used_sensors == ("forearm_l", "forearm_r", "shin_l", "shin_r")
    assert m.header["params"]["k"] == 3
    assert "trained in" in capsys.readouterr().out


def test_train_rejects_unknown_sensor(db_path, tmp_path, capsys):
    rc = main(["train", "--database", str(db_path), "--method", "mean", "--out",
               str(tmp_path / "x.npz"), "--sensors", "elbow"])
    assert rc == 1 and "unknown sensors" in capsys.readouterr().err


def test_eval_corrupt_model_exits_1_without_traceback(tmp_path):
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"PK\x03\x04 definitely not a model")
    r = subprocess.run([sys.executable, "-m", "wiimocapd", "eval", "--model", str(bad),
                        "--bvh", str(DEMO_GT), "--hid", str(DEMO_HID)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 1
    assert str(bad) in r.stderr and "Traceback" not in r.stderr


def test_bundled_model_on_fixture_recordings():
    from wiimocapd.model.runtime import frame_availability
    from wiimocapd.synthesis.sync_take import replay_frames
    from wiimocapd.transports.recording import read_recording

    m = load_pose_model(DEFAULT)
    assert m.method == "limbheads" and DEFAULT.stat().st_size < 3_000_000
    for hid in sorted(FIX.glob("*.hid")):
        frames = replay_frames(read_recording(hid), m.layout)
        X = np.stack([f.accel_g for f in frames]).reshape(len(frames), -1)
        av = frame_availability(np.stack([f.connected for f in frames]),
                                np.stack([f.ticks_since_fresh for f in frames]))
        q = m.predict(X, av, smooth="causal")
        assert q.shape == (len(frames), 18, 4)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)


def test_eval_json_and_export(tmp_path, capsys):
    js = tmp_path / "e.json"
    assert main(["eval", "--model", str(DEFAULT), "--bvh", str(DEMO_GT), "--hid", str(DEMO_HID),
                 "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "overall" in out and "angle" in out
    res = json.loads(js.read_text())
    keys = {"frames", "angle_err_deg", "rms_eq4_rad", "pos_err_cm", "jitter_ratio", "lag_ms",
            "predict_ms_p50", "predict_ms_p99"}
    assert keys <= set(res["overall"]) and keys | {"clip"} <= set(res["clips"][0])
    assert res["overall"]["angle_err_deg"] < 25.0
    bvh = tmp_path / "poses.bvh"
    assert main(["export", "--model", str(DEFAULT), "--hid", str(DEMO_HID), "--out",
                 str(bvh)]) == 0
    from wiimocapd.skeleton.bvh import read_bvh

    clip = read_bvh(bvh)
    assert clip.n_frames > 100 and len(clip.joints) == 18


def _delayed_recording(src: Path, dst: Path, seconds: float) -> Path:
    """``src`` with every report arriving ``seconds`` later (the whole session shifted)."""
    out = []
    for line in src.read_text().splitlines():
        if line.startswith("E: "):
            _, t, rest = line.split(" ", 2)
            line = f"E: {float(t) + seconds:013.6f} {rest}"
        out.append(line)
    dst.write_text("\n".join(out) + "\n")
    return dst


def test_eval_lag_reads_a_recording_delayed_by_a_known_time(tmp_path):
    """The known-delay check through the whole eval path (recording -> capture pipeline ->
    live stream -> lag against the mocap): the same recording with every report arriving 50 ms
    (100 ms) later reads 50 (100) ms more lag, within 2 ms. The delays are multiples of 50 ms,
    the period in which the 100 Hz reports and the 60 Hz ticks repeat their phase, so the
    frames are the same ones 3 (6) ticks later; other delays change which reports fall in
    which tick and read a few ms more or less. (The error may rise or fall: a model that runs
    early on this clip, a training clip of the bundled model, comes closer to the motion.)"""
    from wiimocapd.commands.evaluate import evaluate_pair

    m = load_pose_model(DEFAULT)
    for smooth in ("causal", "none"):
        base = evaluate_pair(m, str(DEMO_GT), str(DEMO_HID), smooth=smooth)[0]
        for delay_s in (0.05, 0.1):
            late = _delayed_recording(DEMO_HID, tmp_path / "late.hid", delay_s)
            got = evaluate_pair(m, str(DEMO_GT), str(late), smooth=smooth)[0]
            assert got["lag_ms"] - base["lag_ms"] == pytest.approx(1000.0 * delay_s, abs=2.0), \
                (smooth, delay_s)
