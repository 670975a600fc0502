"""The Python client: subscribe to the stream and read poses on a T-pose humanoid.

Needs only ``pyzmq`` and ``msgpack`` (no numpy): a game, a Blender add-on or a notebook can use it
without the daemon's dependencies (``pip install --no-deps wiimocapd pyzmq msgpack``, or copy
this file with ``publish/``)::

    from wiimocapd.client import poses
    for skeleton, pose in poses("tcp://127.0.0.1:5556"):
        local = skeleton.tpose_local(pose["quat"])      # per joint, relative to the T-pose
        bones = skeleton.humanoid_pose(pose["quat"])    # {"LeftUpperLeg": [w, x, y, z], ...}

Quaternions are ``[w, x, y, z]`` lists. The maths (forward kinematics, the T-pose conversion) is
the one the daemon's VMC and VRChat outputs use, so what a client computes is what they send.
The conventions are in docs/wire-format.md ("T-pose rest").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from wiimocapd.errors import WireError
from wiimocapd.publish.publisher import Subscriber, subscribe

__all__ = ["Subscriber", "subscribe", "poses", "StreamSkeleton", "qmul", "qconj", "qrot",
           "qangle_deg"]

Quat = list[float]
Vec = list[float]

MAX_JOINTS = 256
"""A skeleton message with more joints is refused (the daemon sends 18)."""

IDENTITY: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------------- quaternion helpers


def qmul(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a * b`` of ``[w, x, y, z]`` quaternions (``b`` applied first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw]


def qconj(q: Sequence[float]) -> Quat:
    """The conjugate, i.e. the inverse of a unit quaternion."""
    return [q[0], -q[1], -q[2], -q[3]]


def qnormalize(q: Sequence[float]) -> Quat:
    """``q`` scaled to unit length (identity for a zero quaternion)."""
    n = math.sqrt(sum(c * c for c in q))
    return list(IDENTITY) if n == 0.0 else [c / n for c in q]


def qrot(q: Sequence[float], v: Sequence[float]) -> Vec:
    """The vector ``v`` rotated by the unit quaternion ``q``."""
    w, x, y, z = q
    # v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    return [v[0] + 2.0 * (w * cx + y * cz - z * cy),
            v[1] + 2.0 * (w * cy + z * cx - x * cz),
            v[2] + 2.0 * (w * cz + x * cy - y * cx)]


def qangle_deg(q: Sequence[float]) -> float:
    """Rotation angle of a unit quaternion in degrees, 0..180."""
    return math.degrees(2.0 * math.acos(min(1.0, abs(q[0]) / math.sqrt(sum(c * c for c in q)))))


# ---------------------------------------------------------------------------- the skeleton


def _rows(msg: Mapping[str, Any], key: str, n: int, width: int,
          optional: bool = False) -> list[list[float] | None]:
    value = msg.get(key)
    if value is None:
        if optional:
            return [None] * n
        raise WireError(f"skeleton.{key}: missing")
    if not isinstance(value, list) or len(value) != n:
        raise WireError(f"skeleton.{key}: expected {n} rows")
    out: list[list[float] | None] = []
    for i, row in enumerate(value):
        if row is None and optional:
            out.append(None)
            continue
        if (not isinstance(row, list) or len(row) != width
                or not all(isinstance(c, int | float) and not isinstance(c, bool)
                           and math.isfinite(c) for c in row)):
            raise WireError(f"skeleton.{key}[{i}]: expected {width} finite numbers")
        out.append([float(c) for c in row])
    return out


@dataclass(frozen=True)
class StreamSkeleton:
    """A ``skeleton`` message ready for forward kinematics and T-pose-relative rotations.

    ``offsets`` and ``pose.quat`` describe the skeleton the daemon streams; with ``rest`` =
    ``"tpose"`` (the daemon's), ``rest_rotations[i]`` is joint *i*'s local rotation in the T-pose
    on it (identity when the rotations are already relative to the T-pose), so ``tpose_offsets``
    are the bones of the T-pose in world axes (Y up, facing +Z, the body's left along +X,
    right-handed, metres). A ``"bind"`` rest is not a T-pose: the ``tpose_*`` methods refuse it.
    """

    joints: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: tuple[Vec, ...]
    joints_version: int
    rest: str
    rest_rotations: tuple[Quat, ...]
    end_sites: tuple[Vec | None, ...]
    humanoid: tuple[str | None, ...]
    rest_world: tuple[Quat, ...]
    tpose_offsets: tuple[Vec, ...]
    tpose_end_sites: tuple[Vec | None, ...]

    @classmethod
    def from_message(cls, msg: Mapping[str, Any]) -> StreamSkeleton:
        """Build from a decoded ``skeleton`` body; WireError naming the key when malformed."""
        joints = msg.get("joints")
        parents = msg.get("parents")
        if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
            raise WireError("skeleton.joints: expected a list of names")
        n = len(joints)
        if not 0 < n <= MAX_JOINTS:
            raise WireError(f"skeleton.joints: expected 1..{MAX_JOINTS} joints, got {n}")
        if (not isinstance(parents, list) or len(parents) != n
                or not all(isinstance(p, int) and not isinstance(p, bool) for p in parents)
                or parents[0] != -1 or any(not 0 <= p < i for i, p in enumerate(parents) if i)):
            raise WireError("skeleton.parents: expected -1 for joint 0, then earlier indices")
        version = msg.get("joints_version")
        if not isinstance(version, int) or isinstance(version, bool):
            raise WireError("skeleton.joints_version: expected an int")
        offsets = [r for r in _rows(msg, "offsets", n, 3) if r is not None]
        rest_kind = msg.get("rest", "tpose")
        if rest_kind not in ("tpose", "bind"):
            raise WireError(f"skeleton.rest: expected 'tpose' or 'bind', "
                            f"got {str(rest_kind)[:20]!r}")
        rest = [qnormalize(r) if r is not None else list(IDENTITY)
                for r in _rows(msg, "rest_rotations", n, 4, optional=True)]
        ends = _rows(msg, "end_sites", n, 3, optional=True)
        human = msg.get("humanoid")
        if human is None:
            human = [None] * n
        if (not isinstance(human, list) or len(human) != n
                or not all(h is None or isinstance(h, str) for h in human)):
            raise WireError(f"skeleton.humanoid: expected {n} names or nulls")
        rest_world: list[Quat] = []
        tpose: list[Vec] = []
        for i, p in enumerate(parents):
            if p < 0:
                rest_world.append(rest[i])
                tpose.append(list(offsets[i]))
            else:
                rest_world.append(qnormalize(qmul(rest_world[p], rest[i])))
                tpose.append(qrot(rest_world[p], offsets[i]))
        tends = [None if e is None else qrot(rest_world[i], e) for i, e in enumerate(ends)]
        return cls(tuple(joints), tuple(parents), tuple(offsets), version, rest_kind, tuple(rest),
                   tuple(ends), tuple(human), tuple(rest_world), tuple(tpose), tuple(tends))

    @property
    def stature(self) -> float:
        """The standing height of this skeleton's body (its metres): what ``[body] height_m``
        scales to. From the legs, which every humanoid skeleton has and whose joints sit where
        anthropometry measures them (hip joint to ankle is 0.530 - 0.039 of stature, Drillis &
        Contini 1966); a skeleton without legs: the height of its T-pose."""
        index = {h: i for i, h in enumerate(self.humanoid) if h}
        if {"LeftLowerLeg", "LeftFoot"} <= set(index):
            leg = sum(math.sqrt(sum(c * c for c in self.tpose_offsets[index[b]]))
                      for b in ("LeftLowerLeg", "LeftFoot"))
            return leg / (0.530 - 0.039)
        ys = [p[1] for p in self._tpose_points()]
        return max(ys) - min(ys)

    def _tpose_points(self) -> list[Vec]:
        pos: list[Vec] = []
        for i, p in enumerate(self.parents):
            o = self.tpose_offsets[i]
            pos.append(list(o) if p < 0 else [pos[p][k] + o[k] for k in range(3)])
        ends = [[pos[i][k] + e[k] for k in range(3)]
                for i, e in enumerate(self.tpose_end_sites) if e is not None]
        return pos + ends

    def grounded(self, quat: Sequence[Sequence[float]], scale: float = 1.0
                 ) -> tuple[list[Vec], list[Quat], list[Vec | None]]:
        """Forward kinematics standing on the floor: joint positions, world rotations and end
        points, shifted so the lowest foot point (ankle or toe) is at y = 0, hips above the
        origin, then scaled. The stream has no root translation, so this is the best height
        a client can give: a crouch lowers the hips, a jump does not lift them."""
        pos, rot = self.world(quat)
        ends = self.end_points(pos, rot)
        feet = [p for p, h in zip(pos, self.humanoid, strict=True) if h and h.endswith("Foot")]
        feet += [e for e, h in zip(ends, self.humanoid, strict=True)
                 if e is not None and h and h.endswith("Foot")]
        floor = min(p[1] for p in (feet or pos))
        x0, z0 = pos[0][0], pos[0][2]

        def place(p: Vec) -> Vec:
            return [(p[0] - x0) * scale, (p[1] - floor) * scale, (p[2] - z0) * scale]

        return [place(p) for p in pos], rot, [None if e is None else place(e) for e in ends]

    # -- per pose --------------------------------------------------------------------------------
    def _check(self, quat: Sequence[Sequence[float]]) -> None:
        if len(quat) != len(self.joints):
            raise WireError(f"pose.quat: {len(quat)} rotations for {len(self.joints)} joints")

    def world(self, quat: Sequence[Sequence[float]]) -> tuple[list[Vec], list[Quat]]:
        """World positions and rotations of every joint (root at its rest offset, no yaw)."""
        self._check(quat)
        pos: list[Vec] = []
        rot: list[Quat] = []
        for i, p in enumerate(self.parents):
            if p < 0:
                rot.append(list(quat[i]))
                pos.append(list(self.offsets[i]))
            else:
                rot.append(qmul(rot[p], quat[i]))
                d = qrot(rot[p], self.offsets[i])
                pos.append([pos[p][0] + d[0], pos[p][1] + d[1], pos[p][2] + d[2]])
        return pos, rot

    def end_points(self, positions: Sequence[Vec], rotations: Sequence[Quat]) -> list[Vec | None]:
        """World position of each joint's end site (head top, hands, toes), None without one."""
        out: list[Vec | None] = []
        for i, e in enumerate(self.end_sites):
            if e is None:
                out.append(None)
            else:
                d = qrot(rotations[i], e)
                out.append([positions[i][0] + d[0], positions[i][1] + d[1], positions[i][2] + d[2]])
        return out

    def tpose_world(self, quat: Sequence[Sequence[float]],
                    world_rotations: Sequence[Quat] | None = None) -> list[Quat]:
        """Each joint's world rotation relative to its T-pose orientation (identity in T-pose).
        ``world_rotations``: those of ``quat`` if already computed (:meth:`world`,
        :meth:`grounded`), so forward kinematics runs once."""
        if self.rest != "tpose":
            raise WireError("skeleton.rest is 'bind': this skeleton has no T-pose to relate to")
        rot = self.world(quat)[1] if world_rotations is None else world_rotations
        return [qnormalize(qmul(r, qconj(t))) for r, t in zip(rot, self.rest_world, strict=True)]

    def tpose_local(self, quat: Sequence[Sequence[float]],
                    world_rotations: Sequence[Quat] | None = None) -> list[Quat]:
        """Local rotations relative to the T-pose, in T-pose bone frames aligned with the world.

        This is what a humanoid rig whose T-pose has identity bone rotations (VRM, a Unity
        humanoid's normalised pose, Godot's and Blender's rest after a T-pose apply) takes as
        its bones' local rotations: with ``tpose_offsets`` it reproduces this pose exactly.
        """
        d = self.tpose_world(quat, world_rotations)
        return [d[i] if p < 0 else qnormalize(qmul(qconj(d[p]), d[i]))
                for i, p in enumerate(self.parents)]

    def humanoid_pose(self, quat: Sequence[Sequence[float]]) -> dict[str, Quat]:
        """``tpose_local`` keyed by humanoid bone name (Unity ``HumanBodyBones``); joints
        without a humanoid name are left out."""
        local = self.tpose_local(quat)
        return {h: q for h, q in zip(self.humanoid, local, strict=True) if h is not None}


# ----------------------------------------------------------------------------- the stream


def poses(endpoint: str, *, timeout_s: float = 5.0, max_poses: int | None = None,
          topics: Iterable[str] = (), **subscriber: Any
          ) -> Iterator[tuple[StreamSkeleton, dict[str, Any]]]:
    """Yield ``(skeleton, pose)`` pairs, following the late-joiner rule of the wire format.

    Poses are dropped until a skeleton with their ``joints_version`` arrived; the iterator ends
    after ``timeout_s`` of silence or ``max_poses`` poses. Extra ``topics`` (e.g. ``"sensors"``)
    are subscribed too and skipped here; use :class:`Subscriber` to read them.
    """
    skeletons: dict[int, StreamSkeleton] = {}
    n = 0
    with Subscriber(endpoint, ["pose", "skeleton", *topics], **subscriber) as sub:
        for topic, body in sub.messages(timeout_s):
            if topic == "skeleton":
                sk = StreamSkeleton.from_message(body)
                skeletons = {sk.joints_version: sk}  # the newest skeleton only
            elif topic == "pose":
                sk_or_none = skeletons.get(body["joints_version"])
                if sk_or_none is None:
                    continue
                yield sk_or_none, body
                n += 1
                if max_poses is not None and n >= max_poses:
                    return
