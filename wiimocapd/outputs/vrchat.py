"""VRChat OSC trackers: eight body trackers for VRChat's calibrated full-body IK.

VRChat (docs.vrchat.com "OSC Trackers") reads ``/tracking/trackers/1..8/position`` and
``/rotation``, three floats each: world position in metres and Euler angles in degrees, both in
Unity's space (Y up, left-handed) and Unity's Euler convention (``Transform.eulerAngles``: Z, then
X, then Y about the world axes). It supports hip, chest, feet, knees and elbows; it assigns them
to body parts when the user calibrates, by where they are, so the numbers are ours:

    1 hip, 2 chest, 3 left foot, 4 right foot, 5 left knee, 6 right knee, 7 left elbow,
    8 right elbow

Positions come from forward kinematics of the pose on the T-pose skeleton scaled to
``[body] height_m`` (default 1.70), standing on the floor (y = 0) above the origin; rotations are
each bone's world rotation relative to its T-pose (identity when the user stands in a T-pose).
The stream has no heading, so the body faces +Z of VRChat's tracking space: the user faces that
way when calibrating (or sends their own head tracker). One bundle per frame (~0.9 kB).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

from wiimocapd import osc
from wiimocapd.client import StreamSkeleton
from wiimocapd.outputs._udp import DEFAULT_HEIGHT_M, OscOutput
from wiimocapd.outputs.registry import register_output
from wiimocapd.outputs.vmc import unity_position, unity_rotation

DEFAULT_TARGET: Final = "127.0.0.1:9000"
"""VRChat's OSC input port."""

#: tracker number -> humanoid bone whose joint position and rotation it reports
TRACKERS: Final = (
    (1, "Hips"), (2, "Chest"), (3, "LeftFoot"), (4, "RightFoot"),
    (5, "LeftLowerLeg"), (6, "RightLowerLeg"), (7, "LeftLowerArm"), (8, "RightLowerArm"),
)


def unity_euler_deg(xyzw: Sequence[float]) -> tuple[float, float, float]:
    """Unity quaternion ``(x, y, z, w)`` -> ``eulerAngles`` (x, y, z) in degrees, -180..180:
    ``R = Ry(y) Rx(x) Rz(z)``."""
    x, y, z, w = xyzw
    r02 = 2.0 * (x * z + w * y)
    r12 = 2.0 * (y * z - w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    r10 = 2.0 * (x * y + w * z)
    r11 = 1.0 - 2.0 * (x * x + z * z)
    ax = math.asin(max(-1.0, min(1.0, -r12)))
    if abs(r12) < 0.999999:
        ay = math.atan2(r02, r22)
        az = math.atan2(r10, r11)
    else:  # gimbal lock: put all of the heading into y
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r20 = 2.0 * (x * z - w * y)
        ay = math.atan2(-r20, r00)
        az = 0.0
    return (math.degrees(ax), math.degrees(ay), math.degrees(az))


class VrchatEncoder:
    """Pose -> one OSC bundle of tracker positions and rotations. Pure."""

    def __init__(self, skeleton: StreamSkeleton, height_m: float = DEFAULT_HEIGHT_M) -> None:
        self.skeleton = skeleton
        self.scale = height_m / skeleton.stature if height_m > 0 else 1.0
        index = {h: i for i, h in enumerate(skeleton.humanoid) if h is not None}
        self.trackers = [(n, index[bone]) for n, bone in TRACKERS if bone in index]

    def positions(self, quat: Sequence[Sequence[float]]) -> dict[int, tuple[float, float, float]]:
        """Tracker number -> Unity world position (metres), for tests and tools."""
        pos, _, _ = self.skeleton.grounded(quat, self.scale)
        return {n: unity_position(pos[i]) for n, i in self.trackers}

    def messages(self, quat: Sequence[Sequence[float]]) -> list[bytes]:
        sk = self.skeleton
        pos, world, _ = sk.grounded(quat, self.scale)
        rot = sk.tpose_world(quat, world)
        out = []
        for n, i in self.trackers:
            out.append(osc.message(f"/tracking/trackers/{n}/position", *unity_position(pos[i])))
            out.append(osc.message(f"/tracking/trackers/{n}/rotation",
                                   *unity_euler_deg(unity_rotation(rot[i]))))
        return out

    def packets(self, quat: Sequence[Sequence[float]], t: float = 0.0,
                tracking: bool = True) -> list[bytes]:
        """One bundle (time and tracking state have no VRChat address)."""
        return osc.bundles(self.messages(quat))


@register_output("vrchat")
class VrchatOutput(OscOutput):
    """The ``vrchat`` output: tracker bundles to ``target`` (``HOST:PORT``) for every pose."""

    kind = "vrchat"
    default_target = DEFAULT_TARGET

    def encoder_for(self, skeleton: StreamSkeleton) -> VrchatEncoder:
        return VrchatEncoder(skeleton, self.height_m)
