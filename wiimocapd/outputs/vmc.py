"""VMC protocol output (Performer -> Marionette): the pose as OSC over UDP, one bundle per frame.

The VMC protocol (protocol.vmc.info) is what VSeeFace, Warudo, VMagicMirror, EVMC4U (Unity),
VMC4B (Blender) and VRM4U (Unreal) receive; SlimeVR sends it too. Per frame, in this order::

    /VMC/Ext/OK        i i i i  loaded=1, calibration state=3 (done), mode=0 (normal),
                                tracking=1 (0 while sensors are missing)
    /VMC/Ext/T         f        capture time, seconds
    /VMC/Ext/Root/Pos  s f*7    "root" at the origin, identity (no heading: root tilt only)
    /VMC/Ext/Bone/Pos  s f*7    per humanoid bone: Unity HumanBodyBones name, local position,
                                local rotation x, y, z, w

Units and axes are Unity's: metres, Y up, left-handed, the avatar facing +Z; the stream's
right-handed T-pose space (left along +X) maps to it by mirroring X: ``(x, y, z) -> (-x, y, z)``,
``[w, x, y, z] -> (x, -y, -z, w)`` (the receiver's side of this is SlimeVR's ``VMCHandler``,
which mirrors Z because its own space faces -Z). Rotations are relative to the T-pose
(:meth:`StreamSkeleton.tpose_local`): identity is a VRM T-pose, as VMC receivers expect. Bone
positions are the T-pose bones scaled to ``[body] height_m``; the Hips carry the height of the
pose standing on the floor. Messages are packed into bundles below 1,400 bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

from wiimocapd import osc
from wiimocapd.client import StreamSkeleton
from wiimocapd.outputs._udp import DEFAULT_HEIGHT_M, OscOutput
from wiimocapd.outputs.registry import register_output

DEFAULT_TARGET: Final = "127.0.0.1:39539"
"""The Marionette port of VSeeFace, EVMC4U and VMC4B."""

#: /VMC/Ext/OK calibration state "calibrated" and calibration mode "normal" (protocol v2.5+)
CALIBRATED, NORMAL_MODE = 3, 0


def unity_position(v: Sequence[float]) -> tuple[float, float, float]:
    """Right-handed T-pose space (left = +X) -> Unity (left-handed, right = +X)."""
    return (-float(v[0]), float(v[1]), float(v[2]))


def unity_rotation(q: Sequence[float]) -> tuple[float, float, float, float]:
    """``[w, x, y, z]`` in T-pose space -> Unity's ``(x, y, z, w)`` under the X mirror."""
    return (float(q[1]), -float(q[2]), -float(q[3]), float(q[0]))


class VmcEncoder:
    """Pose -> OSC packets for one skeleton. Pure: no sockets, no clock."""

    def __init__(self, skeleton: StreamSkeleton, height_m: float = DEFAULT_HEIGHT_M) -> None:
        self.skeleton = skeleton
        self.scale = height_m / skeleton.stature if height_m > 0 else 1.0
        self.bones = [(i, h) for i, h in enumerate(skeleton.humanoid) if h is not None]
        self.local_positions = {
            i: unity_position([c * self.scale for c in skeleton.tpose_offsets[i]])
            for i, _ in self.bones}

    def messages(self, quat: Sequence[Sequence[float]], t: float,
                 tracking: bool = True) -> list[bytes]:
        """The frame's messages in order: OK, T, Root/Pos, one Bone/Pos per humanoid bone."""
        sk = self.skeleton
        pos, rot, _ = sk.grounded(quat, self.scale)
        local = sk.tpose_local(quat, rot)
        out = [osc.message("/VMC/Ext/OK", 1, CALIBRATED, NORMAL_MODE, 1 if tracking else 0),
               osc.message("/VMC/Ext/T", float(t)),
               osc.message("/VMC/Ext/Root/Pos", "root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)]
        for i, name in self.bones:
            p = unity_position(pos[i]) if sk.parents[i] < 0 else self.local_positions[i]
            out.append(osc.message("/VMC/Ext/Bone/Pos", name, *p, *unity_rotation(local[i])))
        return out

    def packets(self, quat: Sequence[Sequence[float]], t: float,
                tracking: bool = True) -> list[bytes]:
        """The frame as bundles of at most :data:`osc.MAX_DATAGRAM` bytes."""
        return osc.bundles(self.messages(quat, t, tracking))


@register_output("vmc")
class VmcOutput(OscOutput):
    """The ``vmc`` output: VMC bundles to ``target`` (``HOST:PORT``) for every pose."""

    kind = "vmc"
    default_target = DEFAULT_TARGET

    def encoder_for(self, skeleton: StreamSkeleton) -> VmcEncoder:
        return VmcEncoder(skeleton, self.height_m)
