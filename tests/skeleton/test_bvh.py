"""BVH reader/writer: the fixture clips' round trip, other conventions, strict errors, fuzzing."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skeleton_bvh_samples import (
    MOCAP_DIR,
    build_bvh,
    cmu_daz_joints,
    cmu_motionbuilder_joints,
    random_motion,
)
from wiimocapd.errors import BVHError
from wiimocapd.skeleton.bvh import BVHClip, format_bvh, parse_bvh, read_bvh, write_bvh

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 10 20 30 40 50 60
4 5 6 11 21 31 41 51 61
"""
# line numbers in SMALL: 1 HIERARCHY, 2 ROOT, 4 OFFSET, 5 CHANNELS, 6 JOINT, 8 OFFSET, 9 CHANNELS,
# 10 End Site, 12 OFFSET, 15 '}' (root), 16 MOTION, 17 Frames, 18 Frame Time, 19-20 rows


def mocap_files() -> list:
    files = sorted(MOCAP_DIR.glob("*.bvh"))
    assert len(files) >= 11, f"expected the 11 committed clips in {MOCAP_DIR}"
    return files


def test_small_parse() -> None:
    clip = parse_bvh(SMALL, "small.bvh")
    assert clip.joint_names == ["Hips", "Spine"]
    assert [j.parent for j in clip.joints] == [-1, 0]
    np.testing.assert_array_equal(clip.joints[1].offset, [0, 10, 0])
    np.testing.assert_array_equal(clip.joints[1].end_site, [0, 5, 0])
    assert clip.joints[0].end_site is None
    assert clip.joints[1].channels == ["Zrotation", "Xrotation", "Yrotation"]
    assert clip.frame_time_s == 0.0333333
    assert clip.motion.shape == (2, 9) and clip.n_frames == 2 and clip.n_channels == 9
    np.testing.assert_array_equal(clip.motion[1], [4, 5, 6, 11, 21, 31, 41, 51, 61])
    np.testing.assert_array_equal(clip.channel_start(), [0, 6])
    assert clip.path == "small.bvh" and clip.index("Spine") == 1


def test_round_trip_every_fixture_clip_exact() -> None:
    """read → write → read reproduces every number of every real clip (6 significant digits)."""
    files = mocap_files()
    frames = 0
    for f in files:
        clip = read_bvh(f)
        again = parse_bvh(format_bvh(clip, precision=6), "again")
        assert again.joint_names == clip.joint_names, f.name
        assert [j.parent for j in again.joints] == [j.parent for j in clip.joints]
        assert [j.channels for j in again.joints] == [j.channels for j in clip.joints]
        for a, b in zip(clip.joints, again.joints):
            np.testing.assert_array_equal(a.offset, b.offset)
            assert (a.end_site is None) == (b.end_site is None)
            if a.end_site is not None:
                np.testing.assert_array_equal(a.end_site, b.end_site)
        assert again.frame_time_s == clip.frame_time_s
        np.testing.assert_array_equal(again.motion, clip.motion, err_msg=f.name)
        frames += clip.n_frames
    if len(files) == 60:
        assert frames == 11831  # SOURCE.md's total
        assert len(clip.joints) == 22 and clip.n_channels == 132


def test_write_to_path_and_file(tmp_path) -> None:
    clip = parse_bvh(SMALL)
    write_bvh(clip, tmp_path / "a.bvh")
    buf = io.StringIO()
    write_bvh(clip, buf, precision=4)
    b = read_bvh(tmp_path / "a.bvh")
    np.testing.assert_array_equal(b.motion, clip.motion)
    assert b.path == str(tmp_path / "a.bvh")
    np.testing.assert_array_equal(parse_bvh(buf.getvalue()).motion, clip.motion)
    with pytest.raises(TypeError):
        write_bvh(clip, 42)  # type: ignore[arg-type]


def test_precision_rounds_to_print_precision() -> None:
    clip = parse_bvh(SMALL)
    clip.motion = clip.motion + 1.23456789e-3
    back = parse_bvh(format_bvh(clip, precision=3))
    np.testing.assert_allclose(back.motion, clip.motion, rtol=5e-3)
    back9 = parse_bvh(format_bvh(clip, precision=12))
    np.testing.assert_allclose(back9.motion, clip.motion, rtol=1e-11)


def test_tolerates_crlf_tabs_whitespace_and_trailing_blank_lines() -> None:
    messy = SMALL.replace("  ", "\t ").replace("\n", "\r\n").replace("Frames: 2", "Frames:\t\t2 ")
    messy = messy.replace("Frame Time: 0.0333333", "Frame  Time:0.0333333") + "\r\n\r\n   \r\n"
    clip = parse_bvh(messy)
    ref = parse_bvh(SMALL)
    np.testing.assert_array_equal(clip.motion, ref.motion)
    assert clip.joint_names == ref.joint_names
    with_bom_blank = "\n\n" + SMALL.replace("4 5 6", "\n4   5 6")
    np.testing.assert_array_equal(parse_bvh(with_bom_blank).motion, ref.motion)


def test_names_with_spaces_lower_case_channels_and_zero_frames() -> None:
    text = SMALL.replace("JOINT Spine", "JOINT Left Arm").replace(
        "Zrotation Xrotation Yrotation\n", "zROTATION xrotation Yrotation\n", 1
    )
    clip = parse_bvh(text)
    assert clip.joint_names == ["Hips", "Left Arm"]
    assert clip.joints[0].channels[3] == "Zrotation"
    head, _ = SMALL.split("Frames: 2")
    empty = parse_bvh(head + "Frames: 0\nFrame Time: 0.01\n")
    assert empty.motion.shape == (0, 9)
    np.testing.assert_array_equal(parse_bvh(format_bvh(empty)).motion, empty.motion)


def test_repeated_axis_and_partial_channel_lists() -> None:
    text = SMALL.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrotation Zrotation"
    )
    assert parse_bvh(text).joints[1].channels == ["Zrotation", "Xrotation", "Zrotation"]
    text2 = (
        SMALL.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 1 Yposition")
        .replace(" 40 50 60", " 40")
        .replace(" 41 51 61", " 41")
    )
    assert parse_bvh(text2).motion.shape == (2, 7)


@pytest.mark.parametrize("joints_fn", [cmu_motionbuilder_joints, cmu_daz_joints])
def test_cmu_conventions_load(joints_fn) -> None:
    joints = joints_fn()
    m = random_motion(joints, 12)
    clip = parse_bvh(build_bvh(joints, m), "cmu.bvh")
    assert clip.joint_names == [j[0] for j in joints]
    assert len(clip.joints[0].channels) == 6 and all(len(j.channels) == 3 for j in clip.joints[1:])
    assert clip.frame_time_s == pytest.approx(1 / 120, rel=1e-4)
    np.testing.assert_allclose(clip.motion, m, atol=1e-4)
    np.testing.assert_array_equal(parse_bvh(format_bvh(clip)).motion, clip.motion)


# (mutation of SMALL, message fragment, line)
ERRORS = [
    (lambda s: s.replace("HIERARCHY", "HIERARCHIE"), "expected 'HIERARCHY'", 1),
    (lambda s: "", "empty file", 1),
    (lambda s: s.replace("OFFSET 0 10 0", "OFFSET 0 1O 0"), "bad number '1O'", 8),
    (lambda s: s.replace("OFFSET 0 10 0", "OFFSET 0 nan 0"), "non-finite", 8),
    (lambda s: s.replace("OFFSET 0 10 0", "OFFSET 0 10"), "bad number 'CHANNELS'", 9),
    (
        lambda s: s.replace(
            "Zrotation Xrotation Yrotation\n    End", "Zrotation Xrotatoin Yrotation\n    End"
        ),
        "unknown channel name 'Xrotatoin'",
        9,
    ),
    (lambda s: s.replace("CHANNELS 3", "CHANNELS 4"), "declares 4 channels, found 3", 10),
    (lambda s: s.replace("CHANNELS 3", "CHANNELS x"), "bad channel count", 9),
    (
        lambda s: s.replace("Zposition Zrotation", "Xposition Zrotation"),
        "duplicate channel 'Xposition'",
        5,
    ),
    (lambda s: s.replace("JOINT Spine", "JOINT Hips"), "duplicate joint name 'Hips'", 6),
    (lambda s: s.replace("JOINT Spine", "JOINT"), "missing joint name", 6),
    (
        lambda s: s.replace("  }\n}\nMOTION", "  }\nMOTION"),
        "missing '}' for joint 'Hips' opened at line 3",
        14,
    ),
    (lambda s: s.replace("    End Site\n    {", "    End Site\n"), "expected '{'", 12),
    (
        lambda s: s.replace("    OFFSET 0 10 0\n", "    OFSET 0 10 0\n"),
        "unexpected token 'OFSET'",
        8,
    ),
    (lambda s: s.replace("    OFFSET 0 10 0\n", ""), "joint 'Spine' has no OFFSET", 7),
    (lambda s: s.replace("}\nMOTION", "}\n}\nMOTION"), "unexpected token '}' after the ROOT", 16),
    (lambda s: s.replace("}\nMOTION", "}\nROOT B\n{\n}\nMOTION"), "more than one ROOT", 16),
    (lambda s: s.split("MOTION")[0], "missing MOTION", 16),
    (lambda s: s.split("MOTION")[0] + "MOTION\n", "nothing after MOTION", 17),
    (lambda s: s.split("MOTION")[0] + "MOTION\n\n", "nothing after MOTION", 18),
    (lambda s: s.split("MOTION")[0] + "MOTION", "nothing after MOTION", 16),
    (lambda s: s.replace("Frames: 2", "Frame: 2"), "expected 'Frames: <count>'", 17),
    (lambda s: s.replace("Frames: 2", "Frames: two"), "bad frame count 'two'", 17),
    (
        lambda s: s.replace("Frames: 2", "Frames: 3"),
        "'Frames: 3' but the file has 2 motion rows",
        20,
    ),
    (
        lambda s: s.replace("Frames: 2", "Frames: 1"),
        "'Frames: 1' but the file has 2 motion rows",
        20,
    ),
    (
        lambda s: s.replace("Frame Time: 0.0333333", "Frame Time: 0"),
        "frame time must be positive",
        18,
    ),
    (lambda s: s.replace("Frame Time: 0.0333333", "Frame Time: fast"), "bad frame time", 18),
    (lambda s: s.replace("Frame Time: 0.0333333\n", ""), "expected 'Frame Time: <seconds>'", 18),
    (lambda s: s.replace("4 5 6 11", "4 5 11"), "motion row 2 has 8 values, expected 9", 20),
    (lambda s: s.replace("4 5 6 11", "4 5 x 11"), "bad number 'x' in motion row 2", 20),
    (lambda s: s.replace("4 5 6 11", "4 5 inf 11"), "non-finite value 'inf' in motion row 2", 20),
    (lambda s: s.replace("MOTION", "MOTION 3"), "unexpected text after MOTION", 16),
]


@pytest.mark.parametrize(("mutate", "fragment", "line"), ERRORS)
def test_strict_errors_carry_file_and_line(mutate, fragment, line) -> None:
    with pytest.raises(BVHError) as info:
        parse_bvh(mutate(SMALL), "bad.bvh")
    err = info.value
    assert fragment in str(err)
    assert str(err).startswith(f"bad.bvh:{line}: "), str(err)
    assert err.path == "bad.bvh" and err.line == line


def test_absurd_nesting_is_a_bvh_error() -> None:
    deep = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n"
    deep += (
        "".join(f"JOINT j{i}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n" for i in range(5000)) + "}\n" * 5001
    )
    with pytest.raises(BVHError, match="nested too deeply"):
        parse_bvh(deep + "MOTION\nFrames: 1\nFrame Time: 1\n0\n")


def test_read_bvh_errors_name_the_file(tmp_path) -> None:
    p = tmp_path / "broken.bvh"
    p.write_text(SMALL.replace("Frames: 2", "Frames: 5"))
    with pytest.raises(BVHError, match=r"broken\.bvh:20: 'Frames: 5'"):
        read_bvh(p)


def test_format_rejects_inconsistent_clips() -> None:
    clip = parse_bvh(SMALL)
    bad = BVHClip(clip.joints, clip.frame_time_s, clip.motion[:, :5])
    with pytest.raises(ValueError, match="shape"):
        format_bvh(bad)
    with pytest.raises(ValueError, match="frame_time"):
        format_bvh(BVHClip(clip.joints, 0.0, clip.motion))


_VOCAB = [
    "{",
    "}",
    "OFFSET",
    "CHANNELS",
    "JOINT",
    "End",
    "Site",
    "ROOT",
    "MOTION",
    "Frames:",
    "Frame",
    "Time:",
    "3",
    "-1.5",
    "1e400",
    "nan",
    "x",
    "Xrotation",
    "Yposition",
    "\n",
    "\r\n",
    "\t",
    " ",
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_parse_bvh_returns_clip_or_bvherror(data) -> None:
    text = SMALL
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(
            st.sampled_from(["delete", "insert", "replace_token", "dup_line", "drop_line", "chars"])
        )
        if kind == "delete" and text:
            i = data.draw(st.integers(0, len(text) - 1))
            j = data.draw(st.integers(i, min(len(text), i + 12)))
            text = text[:i] + text[j:]
        elif kind == "insert":
            i = data.draw(st.integers(0, len(text)))
            text = text[:i] + " " + data.draw(st.sampled_from(_VOCAB)) + " " + text[i:]
        elif kind == "replace_token":
            toks = text.split(" ")
            k = data.draw(st.integers(0, len(toks) - 1))
            toks[k] = data.draw(st.sampled_from(_VOCAB))
            text = " ".join(toks)
        elif kind in ("dup_line", "drop_line"):
            lines = text.split("\n")
            k = data.draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [lines[k]] * (2 if kind == "dup_line" else 0)
            text = "\n".join(lines)
        else:
            i = data.draw(st.integers(0, len(text)))
            text = text[:i] + data.draw(st.text(max_size=5)) + text[i:]
    try:
        clip = parse_bvh(text, "fuzz.bvh")
    except BVHError as err:
        assert str(err).startswith("fuzz.bvh:")
        return
    assert isinstance(clip, BVHClip)
    assert clip.motion.shape == (clip.n_frames, clip.n_channels)
    assert np.all(np.isfinite(clip.motion))
    again = parse_bvh(format_bvh(clip), "again")  # whatever parses also writes and parses back
    np.testing.assert_allclose(again.motion, clip.motion, rtol=1e-5)
