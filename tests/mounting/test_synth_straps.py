"""``wiimocapd synth`` puts the straps anywhere and the calibration before the take."""

from __future__ import annotations

import json

import numpy as np
import pytest
import structlog
from scipy.spatial.transform import Rotation

from fixture_files import MOCAP
from wiimocapd.cli import main
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.synthesis.straps import draw_straps
from wiimocapd.synthesis.takes import load_take
from wiimocapd.skeleton.bvh import read_bvh
from wiimocapd.transports.recording import read_recording

CLIP = MOCAP / "dataset-1_bow_normal_001.bvh"


def test_strap_draws_stay_within_their_bounds():
    s = draw_straps(DEFAULT_LAYOUT, np.random.default_rng(0), 45.0, 10.0, 0.3)
    y = np.array([0.0, 1.0, 0.0])
    for i, spec in enumerate(DEFAULT_LAYOUT.sensors):
        r = Rotation.from_matrix(s.rotation[i])
        tilt = np.rad2deg(np.arccos(np.clip(r.apply(y) @ y, -1, 1)))
        assert tilt <= 10.0 + 1e-6
        assert np.rad2deg(r.magnitude()) <= 45.0 + 10.0 + 1e-6
        assert abs(s.fraction[i] - spec.fraction) <= 0.3 + 1e-9
    rolls = [np.rad2deg(Rotation.from_matrix(m).magnitude()) for m in s.rotation]
    assert max(rolls) > 20  # they are really drawn, not all near zero


def test_synth_with_straps_and_calibration_poses(tmp_path, capsys):
    out = tmp_path / "out"
    with structlog.testing.capture_logs():
        assert main(["synth", str(CLIP), "--out", str(out), "--strap-roll-deg", "45",
                     "--strap-tilt-deg", "10", "--strap-slide", "0.3", "--calibration-poses",
                     "--profile", "clean"]) == 0
    meta = json.loads((out / f"{CLIP.stem}.json").read_text())
    assert meta["straps"]["roll_deg"] == 45 and len(meta["straps"]["rotation"]) == 8
    cal = meta["calibration_poses"]
    assert cal["press_s"] == [0.5, 2.9] and cal["take_from_s"] > 12.0
    rec = read_recording(out / f"{CLIP.stem}.hid")
    assert any("calibration poses: A+B on slot" in c for c in rec.comments)
    # the ground truth covers every frame of the recording: the poses, then the take
    gt = read_bvh(out / f"{CLIP.stem}.gt.bvh")
    n_take = load_take(CLIP).n_frames
    assert gt.n_frames >= n_take + 60 * 12
    assert meta["frames"] == pytest.approx(gt.n_frames, abs=15)


@pytest.mark.parametrize("flag, value", [("--strap-slide", "2"), ("--strap-roll-deg", "-1"),
                                         ("--strap-tilt-deg", "120")])
def test_out_of_range_strap_knobs_are_refused_by_name(tmp_path, capsys, flag, value):
    assert main(["synth", str(CLIP), "--out", str(tmp_path), flag, value]) == 1
    assert flag in capsys.readouterr().err
