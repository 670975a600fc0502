"""BVH files that are valid text but no usable motion: one line naming the file, and no work
or memory out of proportion to the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wiimocapd.errors import BVHError
from wiimocapd.synthesis.takes import load_take
from wiimocapd.skeleton.bvh import BVHClip, parse_bvh, read_bvh, write_bvh

CLIP = Path(__file__).resolve().parents[2] / "fixtures" / "mocap" / "dataset-1_walk_normal_001.bvh"


def variant(tmp_path: Path, name: str, rows: slice | None = None, frame_time: float | None = None,
            zero_offsets: bool = False, rotations_only: bool = False) -> Path:
    c = read_bvh(CLIP)
    motion = c.motion if rows is None else c.motion[rows]
    if rotations_only:  # offsets then carry the bone lengths (no per-joint positions)
        starts = c.channel_start()
        cols = []
        for j, (jt, s) in enumerate(zip(c.joints, starts, strict=True)):
            keep = [k for k, ch in enumerate(jt.channels) if j == 0 or ch.endswith("rotation")]
            cols += [s + k for k in keep]
            jt.channels = [jt.channels[k] for k in keep]
        motion = motion[:, cols]
    if zero_offsets:
        for jt in c.joints:
            jt.offset = np.zeros(3)
            jt.end_site = None if jt.end_site is None else np.zeros(3)
    out = tmp_path / f"{name}.bvh"
    write_bvh(BVHClip(c.joints, frame_time or c.frame_time_s, motion, str(out)), out)
    return out


@pytest.mark.parametrize("kw, match", [
    ({"rows": slice(0, 1)}, r"1 frame\(s\) over 0.000 s: a take needs at least 4 frames"),
    ({"rows": slice(0, 2)}, "2 frame\\(s\\) over 0.033 s"),
    ({"frame_time": 10.0}, "Frame Time 10 s: a take needs motion capture at 10 frames/s"),
    ({"rotations_only": True, "zero_offsets": True}, "most bones have zero length"),
])
def test_unusable_takes_are_one_line(tmp_path: Path, kw: dict, match: str) -> None:
    with pytest.raises(BVHError, match=match) as info:
        load_take(variant(tmp_path, "v", **kw))
    assert str(tmp_path) in str(info.value)


def test_the_same_clip_loads_when_it_is_usable(tmp_path: Path) -> None:
    take = load_take(variant(tmp_path, "ok", rows=slice(0, 3)))  # 3 frames at 30 Hz: 5 at 60
    assert take.n_frames == 5
    assert load_take(variant(tmp_path, "rot", rotations_only=True)).n_frames > 300


@pytest.mark.parametrize("ft, ok", [("1e-300", False), ("1000000", False), ("0.0083333", True),
                                    ("60", True), ("61", False)])
def test_frame_time_outside_any_frame_rate_is_refused(ft: str, ok: bool) -> None:
    text = ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n"
            f"}}\nMOTION\nFrames: 2\nFrame Time: {ft}\n0 0 0\n1 1 1\n")
    if ok:
        assert parse_bvh(text).n_frames == 2
    else:
        with pytest.raises(BVHError, match=r"<bvh>:9: frame time .* is not a frame rate"):
            parse_bvh(text)


def test_a_frame_count_that_the_rows_do_not_match_is_refused_without_allocating_it() -> None:
    text = ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n"
            "}\nMOTION\nFrames: 100000000000\nFrame Time: 0.01\n0 0 0\n")
    with pytest.raises(BVHError, match="'Frames: 100000000000' but the file has 1 motion rows"):
        parse_bvh(text)
