"""The still poses of the mounting calibration, in body axes, and what each sensor should read.

A pose says, for every limb segment, where the bone points and where the strap's nominal button
face points, in body axes ``(left, up, forward)`` (right-handed: left x up = forward). The nominal
device frame is the training layout's (``wiimocapd/layout.py``): +Y along the bone towards the
child joint, +Z the button face (the lateral side of a hanging arm with the palm turned to the
thigh, the front of thigh and shin), +X = Y x Z. At rest an accelerometer reads +1 g along world
up, so the reading a nominally strapped sensor gives in a pose is ``(up.X, up.Y, up.Z)``.

Why these two poses. Roll about the bone axis, the usual strap error, shows only in the part of
gravity perpendicular to the bone; standing with the arms down puts gravity along every bone, so
it fixes the bone axis in the device frame and nothing else. The second pose must tilt every
bone away from vertical in a way a person reproduces: arms straight forward with the palms
facing each other puts gravity fully across forearm and upper arm (the best case, sin 90°), with
the forearm in its neutral rotation (the training skeleton's forearm does not pronate, so neutral
is where its frame and a real forearm agree); a slight squat with the knees over the toes tilts
thigh (~40°) and shin (~25°) about the knee's hinge, whose direction people keep (knees forward)
better than any other leg roll. A T-pose fixes the arm roll only through "palms down", a
pronation the skeleton does not have; sitting leaves the shins vertical. Standing is the primary
pose (people hang arms and legs straight far more reproducibly than they raise them to an exact
angle): the estimate aligns it exactly and takes only the rotation about the bone from the second
pose, so an arm raised to 70° instead of 90°, or a deeper squat, changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: Body axes: index of left, up and forward in a 3-vector.
LEFT, UP, FORWARD = np.eye(3)

#: Squat of the second pose: thigh and shin from vertical, knees forward.
THIGH_SQUAT_DEG = 40.0
SHIN_SQUAT_DEG = 25.0

SEGMENTS = ("forearm", "upperarm", "shin", "thigh")


@dataclass(frozen=True)
class CalibrationPose:
    """One still pose: its name, what the user is told, and each segment's bone and face."""

    name: str
    instruction: str
    #: segment ("forearm", ...) -> (bone direction, face direction) for the LEFT side, body axes;
    #: the right side mirrors left/right.
    segments: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]


def _tilt_forward(deg: float, sign: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bone and face of a leg segment hanging down, swung about the left axis by ``deg``:
    sign +1 moves the lower end forward (thigh in a squat), -1 backward (shin)."""
    a = np.deg2rad(deg)
    bone = -np.cos(a) * UP + sign * np.sin(a) * FORWARD
    face = np.cos(a) * FORWARD + sign * np.sin(a) * UP
    return bone, face


def _v(x: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


STAND = CalibrationPose(
    "stand",
    "stand straight, arms hanging at your sides, palms to your thighs, feet forward",
    {"forearm": (_v(-UP), _v(LEFT)), "upperarm": (_v(-UP), _v(LEFT)),
     "shin": (_v(-UP), _v(FORWARD)), "thigh": (_v(-UP), _v(FORWARD))},
)
_thigh = _tilt_forward(THIGH_SQUAT_DEG, +1.0)
_shin = _tilt_forward(SHIN_SQUAT_DEG, -1.0)
FORWARD_SQUAT = CalibrationPose(
    "forward",
    "arms straight forward at shoulder height, palms facing each other; "
    "bend the knees into a slight squat, knees over the toes",
    {"forearm": (_v(FORWARD), _v(LEFT)), "upperarm": (_v(FORWARD), _v(LEFT)),
     "shin": (_v(_shin[0]), _v(_shin[1])), "thigh": (_v(_thigh[0]), _v(_thigh[1]))},
)

#: The guided sequence, in order; the first is the primary pose (aligned exactly).
POSES: tuple[CalibrationPose, ...] = (STAND, FORWARD_SQUAT)


def segment_of(sensor: str) -> tuple[str, str] | None:
    """``"forearm_l"`` -> ``("forearm", "l")``; None for a name that is not a limb segment."""
    base, _, side = sensor.rpartition("_")
    if base in SEGMENTS and side in ("l", "r"):
        return base, side
    return None


def device_axes(sensor: str, pose: CalibrationPose) -> NDArray[np.float64]:
    """Nominal device axes of ``sensor`` in ``pose``: columns X, Y, Z in body axes."""
    seg = segment_of(sensor)
    if seg is None:
        raise KeyError(f"{sensor!r} is not a limb segment (expected e.g. forearm_l)")
    bone, face = (np.array(v) for v in pose.segments[seg[0]])
    if seg[1] == "r":  # mirror left/right
        bone, face = bone * [-1, 1, 1], face * [-1, 1, 1]
    y = bone / np.linalg.norm(bone)
    z = face - face.dot(y) * y
    z /= np.linalg.norm(z)
    return np.stack([np.cross(y, z), y, z], axis=1)


def expected_gravity(sensor: str, pose: CalibrationPose) -> NDArray[np.float64]:
    """The unit reading (g) of a nominally strapped, still ``sensor`` in ``pose``."""
    return device_axes(sensor, pose).T @ UP
