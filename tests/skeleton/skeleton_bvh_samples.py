"""Synthetic BVH texts in the common conventions (we ship no CMU files) for the skeleton tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

MOCAP_DIR = Path(__file__).resolve().parents[2] / "fixtures" / "mocap"  # 11 real clips (CC BY-NC)

JointSpec = tuple[
    str, "str | None", tuple[float, float, float], list[str], "tuple[float, float, float] | None"
]

ROOT6_ZYX = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
ROT_ZYX = ["Zrotation", "Yrotation", "Xrotation"]
ROT_ZXY = ["Zrotation", "Xrotation", "Yrotation"]
ROT_YZX = ["Yrotation", "Zrotation", "Xrotation"]


def build_bvh(joints: list[JointSpec], motion: np.ndarray, frame_time: str = "0.0083333") -> str:
    """BVH text (tabs, CMU layout) of a joint list in depth-first order."""
    names = [j[0] for j in joints]
    children: dict[str | None, list[int]] = {}
    for i, j in enumerate(joints):
        children.setdefault(j[1], []).append(i)
    lines = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, _, off, ch, end = joints[i]
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {off[0]:.5f} {off[1]:.5f} {off[2]:.5f}")
        lines.append(f"{pad}\tCHANNELS {len(ch)} {' '.join(ch)}")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if end is not None:
            lines.extend(
                [
                    f"{pad}\tEnd Site",
                    f"{pad}\t{{",
                    f"{pad}\t\tOFFSET {end[0]} {end[1]} {end[2]}",
                    f"{pad}\t}}",
                ]
            )
        lines.append(f"{pad}}}")

    emit(children[None][0], 0)
    order = []

    def dfs(i: int) -> None:
        order.append(i)
        for c in children.get(joints[i][0], []):
            dfs(c)

    dfs(children[None][0])
    assert order == list(range(len(names))), "joint specs must be depth-first"
    lines += ["MOTION", f"Frames: {motion.shape[0]}", f"Frame Time: {frame_time}"]
    lines += [" ".join(f"{v:.4f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def cmu_motionbuilder_joints() -> list[JointSpec]:
    """The CMU conversions' MotionBuilder-style skeleton (cgspeed layout, 31 joints, ~inches)."""
    j: list[JointSpec] = [("Hips", None, (0, 0, 0), ROOT6_ZYX, None)]
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        hip = f"{side[0]}HipJoint"
        j += [
            (hip, "Hips", (0, 0, 0), ROT_ZYX, None),
            (f"{side}UpLeg", hip, (s * 1.65, -1.80, 0.62), ROT_ZYX, None),
            (f"{side}Leg", f"{side}UpLeg", (s * 2.59, -7.13, 0), ROT_ZYX, None),
            (f"{side}Foot", f"{side}Leg", (s * 2.49, -6.84, 0), ROT_ZYX, None),
            (f"{side}ToeBase", f"{side}Foot", (s * 0.19, -0.54, 2.14), ROT_ZYX, (0, 0, 1.1)),
        ]
    j += [
        ("LowerBack", "Hips", (0, 0, 0), ROT_ZYX, None),
        ("Spine", "LowerBack", (0.03, 2.03, -0.19), ROT_ZYX, None),
        ("Spine1", "Spine", (0.05, 2.04, -0.04), ROT_ZYX, None),
        ("Neck", "Spine1", (0, 0, 0), ROT_ZYX, None),
        ("Neck1", "Neck", (-0.05, 1.70, 0.10), ROT_ZYX, None),
        ("Head", "Neck1", (0.07, 1.71, -0.15), ROT_ZYX, (0, 1.5, 0)),
    ]
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        j += [
            (f"{side}Shoulder", "Spine1", (0, 0, 0), ROT_ZYX, None),
            (f"{side}Arm", f"{side}Shoulder", (s * 3.36, 1.20, -0.31), ROT_ZYX, None),
            (f"{side}ForeArm", f"{side}Arm", (s * 4.98, 0, 0), ROT_ZYX, None),
            (f"{side}Hand", f"{side}ForeArm", (s * 3.48, 0, 0), ROT_ZYX, None),
            (f"{side}FingerBase", f"{side}Hand", (s * 0.71, 0, 0), ROT_ZYX, None),
            (f"{side}HandIndex1", f"{side}FingerBase", (s * 0.57, 0, 0), ROT_ZYX, (s * 0.46, 0, 0)),
            (f"{side[0]}Thumb", f"{side}Hand", (s * 0.5, 0, 0.5), ROT_ZYX, (s * 0.4, 0, 0.4)),
        ]
    return _depth_first(j)


def cmu_daz_joints() -> list[JointSpec]:
    """The Daz-friendly CMU conversions' skeleton (hip, abdomen, chest, lCollar, lShldr, ...)."""
    j: list[JointSpec] = [
        ("hip", None, (0, 0, 0), ROOT6_ZYX, None),
        ("abdomen", "hip", (0, 2.0, 0), ROT_ZXY, None),
        ("chest", "abdomen", (0, 4.0, 0), ROT_ZXY, None),
        ("neck", "chest", (0, 4.5, 0), ROT_ZXY, None),
        ("head", "neck", (0, 1.5, 0), ROT_ZXY, (0, 3, 0)),
        ("leftEye", "head", (1, 1, 1), ROT_ZXY, (0, 0, 1)),
        ("rightEye", "head", (-1, 1, 1), ROT_ZXY, (0, 0, 1)),
    ]
    for s, k in (("l", 1.0), ("r", -1.0)):
        j += [
            (f"{s}Collar", "chest", (k * 1.0, 3.5, 0), ROT_YZX, None),
            (
                f"{s}Shldr",
                f"{s}Collar",
                (k * 2.5, 0, 0),
                ["Zrotation", "Yrotation", "Xrotation"],
                None,
            ),
            (f"{s}ForeArm", f"{s}Shldr", (k * 5.0, 0, 0), ROT_YZX, None),
            (
                f"{s}Hand",
                f"{s}ForeArm",
                (k * 4.0, 0, 0),
                ["Zrotation", "Yrotation", "Xrotation"],
                (k * 1.5, 0, 0),
            ),
        ]
    for s, k in (("l", 1.0), ("r", -1.0)):
        j += [
            (f"{s}Buttock", "hip", (k * 1.5, -0.5, 0), ROT_ZXY, None),
            (f"{s}Thigh", f"{s}Buttock", (0, -1.0, 0), ROT_ZXY, None),
            (f"{s}Shin", f"{s}Thigh", (0, -7.5, 0), ROT_ZXY, None),
            (
                f"{s}Foot",
                f"{s}Shin",
                (0, -7.0, 0),
                ["Yrotation", "Xrotation", "Zrotation"],
                (0, -1, 2),
            ),
        ]
    return _depth_first(j)


def _depth_first(joints: list[JointSpec]) -> list[JointSpec]:
    by_parent: dict[str | None, list[JointSpec]] = {}
    for j in joints:
        by_parent.setdefault(j[1], []).append(j)
    out: list[JointSpec] = []

    def visit(j: JointSpec) -> None:
        out.append(j)
        for c in by_parent.get(j[0], []):
            visit(c)

    visit(by_parent[None][0])
    return out


def random_motion(
    joints: list[JointSpec],
    n_frames: int,
    seed: int = 0,
    tpose_first: bool = True,
    still: tuple[str, ...] = (),
    amplitude_deg: float = 40.0,
) -> np.ndarray:
    """Smooth random channel values; frame 0 all zero (a CMU T-pose) if asked; ``still`` stay 0."""
    rng = np.random.default_rng(seed)
    n_ch = sum(len(j[3]) for j in joints)
    t = np.arange(n_frames)[:, None] / 30.0
    freq = rng.uniform(0.2, 1.0, size=n_ch)
    phase = rng.uniform(0, 2 * np.pi, size=n_ch)
    m = amplitude_deg * np.sin(2 * np.pi * freq * t + phase)
    col = 0
    for name, _, _, ch, _ in joints:
        for k, c in enumerate(ch):
            if c.endswith("position"):
                m[:, col + k] = [0.0, 35.0, 0.0]["XYZ".index(c[0])] + 5 * np.sin(t[:, 0] + k)
            if name in still:
                m[:, col + k] = 0.0 if c.endswith("rotation") else m[:, col + k]
        col += len(ch)
    if tpose_first:
        m[0] = 0.0
        m[0, :3] = m[1, :3]
    return m
