"""Drive a Blender armature live from wiimocapd (Blender 3.6+ / 4.x), through its Python client.

Setup, once: give Blender's Python the client (``<blender python> -m pip install --no-deps
wiimocapd pyzmq msgpack``, or put this repository's ``wiimocapd/`` on its path). Select an
armature whose rest pose is a T-pose facing -Y (Blender's front; a VRM or Mixamo rig in T-pose),
with humanoid bone names (``Hips``, ``LeftUpperLeg`` ...) or a ``BONE_NAMES`` mapping, then run
this file from the Text editor. Stop with ``bpy.app.timers.unregister(wiimocapd_blender.tick)``
or by closing Blender. VMC4B is the other way in (``run --vmc``).

Each bone is rotated by its world rotation away from the T-pose (``StreamSkeleton.tpose_world``)
turned into Blender's axes (Z up: ``(x, y, z) -> (x, -z, y)``), so bones keep their own roll and
the armature need not have the daemon's joints: a bone without a humanoid name follows its parent.
MIT licence, like the rest of wiimocapd.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from wiimocapd.client import StreamSkeleton, qconj, qmul

ENDPOINT = "tcp://127.0.0.1:5556"
BONE_NAMES: dict[str, str] = {}
"""Humanoid name -> this armature's bone name where they differ ({"Hips": "mixamorig:Hips"})."""

Quat = Sequence[float]


def to_blender(q: Quat) -> list[float]:
    """A rotation ``[w, x, y, z]`` of the stream's Y-up space in Blender's Z-up space."""
    return [q[0], q[1], -q[3], q[2]]


def basis_rotations(bones: Iterable[tuple[str, str | None, Quat]],
                    deltas: Mapping[str, Quat]) -> dict[str, list[float]]:
    """``pose_bone.rotation_quaternion`` for every bone of an armature.

    ``bones``: (name, parent name or None, rest rotation in armature space, i.e.
    ``bone.matrix_local.to_quaternion()``), parents first. ``deltas``: bone name -> world rotation
    away from the T-pose (Blender axes). Blender composes ``M = M_parent R_parent^-1 R basis``;
    we want ``M = D R`` (the rest turned by D), so ``basis = R^-1 D_parent^-1 D R``.
    """
    out: dict[str, list[float]] = {}
    world: dict[str, Quat] = {}
    for name, parent, rest in bones:
        d_parent = world.get(parent, [1.0, 0.0, 0.0, 0.0]) if parent else [1.0, 0.0, 0.0, 0.0]
        d = deltas.get(name, d_parent)
        world[name] = d
        out[name] = qmul(qmul(qconj(rest), qmul(qconj(d_parent), d)), rest)
    return out


def deltas_for(skeleton: StreamSkeleton, quat: Sequence[Quat]) -> dict[str, list[float]]:
    """The pose's T-pose deltas keyed by this armature's bone names, in Blender axes."""
    world = skeleton.tpose_world(quat)
    return {BONE_NAMES.get(h, h): to_blender(q)
            for h, q in zip(skeleton.humanoid, world, strict=True) if h is not None}


def run_in_blender() -> None:  # pragma: no cover - needs Blender
    import bpy
    import zmq

    from wiimocapd.client import Subscriber

    arm = bpy.context.object
    if arm is None or arm.type != "ARMATURE":
        raise RuntimeError("select an armature first")
    bones = [(b.name, b.parent.name if b.parent else None,
              list(b.bone.matrix_local.to_quaternion())) for b in arm.pose.bones]
    for b in arm.pose.bones:
        b.rotation_mode = "QUATERNION"
    sub = Subscriber(ENDPOINT, ["pose", "skeleton"], rcvhwm=10)
    state: dict[str, StreamSkeleton] = {}

    def tick() -> float:
        latest = None
        try:
            while (msg := sub.recv(timeout_s=0.0)) is not None:  # drain: newest pose wins
                topic, body = msg
                if topic == "skeleton":
                    state["sk"] = StreamSkeleton.from_message(body)
                elif "sk" in state and body["joints_version"] == state["sk"].joints_version:
                    latest = body
        except zmq.ZMQError:
            return 1.0
        if latest is not None:
            for name, q in basis_rotations(bones, deltas_for(state["sk"], latest["quat"])).items():
                arm.pose.bones[name].rotation_quaternion = q
        return 1.0 / 60.0

    global wiimocapd_tick
    wiimocapd_tick = tick
    bpy.app.timers.register(tick)


if __name__ == "__main__":  # pragma: no cover
    run_in_blender()
