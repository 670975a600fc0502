"""The one skeleton type: what a pose's rotations are relative to, wherever a skeleton travels.

A :class:`Skeleton` is the fixed part of a motion (joint names, tree, bone offsets, rest
rotations, end sites) plus, for a humanoid joint-set skeleton, its *rest offsets*: per joint the
rotation that takes the canonical T-pose frame of that body segment to this skeleton's joint
frame (``wiimocapd.skeleton.canonical``). The same object is read from BVH, carried by takes and
databases, written into model and database headers (:meth:`Skeleton.to_json`), and turned into
the stream's ``skeleton`` message (``wiimocapd.publish.wire.skeleton_message_of``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wiimocapd.skeleton import quat

__all__ = ["Skeleton"]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint names, tree and bone offsets: the fixed part of a motion."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    """Parent index per joint, -1 for the root (joint 0); every parent comes before its children."""
    offsets: NDArray[np.float64]
    """Shape (n_joints, 3): translation from the parent joint in the parent's frame (clip units)."""
    rest_rotations: NDArray[np.float64] = field(default=None)  # type: ignore[arg-type]
    """Shape (n_joints, 4): local rotations of the rest pose (identity for BVH)."""
    end_sites: tuple[NDArray[np.float64] | None, ...] = ()
    """Per joint the End Site offset (3,) or None; empty means none anywhere."""
    name: str = ""
    """Where the skeleton comes from: a BVH convention (``bandai``, ``cmu-daz`` ...),
    ``canonical`` for the canonical T-pose body, or empty."""
    rest_offsets: NDArray[np.float64] | None = None
    """Shape (n_joints, 4) or None: per joint the rotation ``A_j`` from the canonical T-pose
    frame of the segment to this skeleton's joint frame, so that a global orientation in the
    canonical space is ``G_own ⊗ A_j``. Identity throughout for a canonical skeleton; None for
    a skeleton that is not mapped onto the canonical humanoid (a raw BVH hierarchy)."""

    def __post_init__(self) -> None:
        n = len(self.names)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (n, 3):
            raise ValueError(f"offsets must have shape ({n}, 3), got {offsets.shape}")
        if len(self.parents) != n or n == 0:
            raise ValueError(f"need one parent per joint ({n} names, {len(self.parents)} parents)")
        if self.parents[0] != -1 or any(not (0 <= p < j)
                                        for j, p in enumerate(self.parents) if j > 0):
            raise ValueError("joint 0 must be the only root and every parent must precede "
                             "its child")
        if len(set(self.names)) != n:
            raise ValueError("joint names must be unique")
        rest = (quat.identity(n) if self.rest_rotations is None
                else np.asarray(self.rest_rotations, float))
        if rest.shape != (n, 4):
            raise ValueError(f"rest_rotations must have shape ({n}, 4), got {rest.shape}")
        ends = tuple(self.end_sites) if self.end_sites else (None,) * n
        if len(ends) != n:
            raise ValueError(f"end_sites must have {n} entries, got {len(ends)}")
        if self.rest_offsets is not None:
            ro = np.asarray(self.rest_offsets, dtype=np.float64)
            if ro.shape != (n, 4) or not np.isfinite(ro).all():
                raise ValueError(f"rest_offsets must be finite with shape ({n}, 4), got {ro.shape}")
            object.__setattr__(self, "rest_offsets", quat.normalize(ro))
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "rest_rotations", quat.normalize(rest))
        object.__setattr__(self, "end_sites", tuple(
            None if e is None else np.asarray(e, dtype=np.float64) for e in ends))

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.names)

    @property
    def is_canonical(self) -> bool:
        """True if rotations on this skeleton already are canonical (rest offsets identity)."""
        return self.rest_offsets is not None and bool(
            np.all(np.abs(np.abs(self.rest_offsets[:, 0]) - 1.0) < 1e-12))

    def index(self, name: str) -> int:
        """Index of joint ``name`` (KeyError naming the joint if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in skeleton") from None

    def children(self, j: int) -> list[int]:
        """Indices of the direct children of joint ``j``."""
        return [i for i, p in enumerate(self.parents) if p == j]

    def ancestors(self, j: int) -> list[int]:
        """Indices from ``j``'s parent up to the root."""
        out = []
        p = self.parents[j]
        while p >= 0:
            out.append(p)
            p = self.parents[p]
        return out

    def bone_lengths(self) -> NDArray[np.float64]:
        """Length of every offset (n_joints,): the root's is its rest height above the origin."""
        return np.linalg.norm(self.offsets, axis=1)

    def scaled(self, factor: float) -> Skeleton:
        """The same skeleton with offsets and end sites times ``factor`` (a unit change)."""
        return Skeleton(self.names, self.parents, self.offsets * factor, self.rest_rotations,
                        tuple(None if e is None else e * factor for e in self.end_sites),
                        self.name, self.rest_offsets)

    # -- persistence ------------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        """The skeleton as JSON values (offsets in metres: joint-set skeletons are metric).

        Keys ``joints``, ``parents``, ``offsets_m`` are what model and database headers have
        always held; ``rest_rotations``, ``end_sites_m``, ``name`` and ``rest_offsets`` are
        additive (readers of older files fill them in, see :meth:`from_json`)."""
        out: dict[str, Any] = {
            "joints": list(self.names),
            "parents": list(self.parents),
            "offsets_m": self.offsets.tolist(),
            "rest_rotations": self.rest_rotations.tolist(),
            "end_sites_m": [None if e is None else e.tolist() for e in self.end_sites],
            "name": self.name,
        }
        if self.rest_offsets is not None:
            out["rest_offsets"] = self.rest_offsets.tolist()
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Skeleton:
        """Inverse of :meth:`to_json`; also reads the older header forms (``end_sites`` for
        ``end_sites_m``, no rest rotations, no rest offsets). ValueError/KeyError/TypeError on
        malformed input (callers name the file)."""
        try:
            return cls._from_json(data)
        except (OverflowError, IndexError, AttributeError) as err:
            raise ValueError(f"malformed skeleton: {err}") from None

    @classmethod
    def _from_json(cls, data: Mapping[str, Any]) -> Skeleton:
        names = tuple(str(n) for n in data["joints"])
        n = len(names)
        if n > 4096:
            raise ValueError(f"{n} joints: more than a skeleton has")
        ends_raw = data.get("end_sites_m", data.get("end_sites")) or [None] * n
        if len(ends_raw) != n:
            raise ValueError(f"end sites: {len(ends_raw)} entries for {n} joints")
        rest = data.get("rest_rotations")
        ro = data.get("rest_offsets")
        for key in ("offsets_m", "rest_rotations", "rest_offsets"):
            if data.get(key) is not None and not np.isfinite(
                    np.asarray(data[key], dtype=np.float64)).all():
                raise ValueError(f"{key}: non-finite values")
        if any(e is not None and not np.isfinite(np.asarray(e, dtype=np.float64)).all()
               for e in ends_raw):
            raise ValueError("end sites: non-finite values")
        return cls(names, tuple(int(p) for p in data["parents"]),
                   np.asarray(data["offsets_m"], dtype=np.float64),
                   quat.identity(n) if rest is None else np.asarray(rest, dtype=np.float64),
                   tuple(None if e is None else np.asarray(e, dtype=np.float64).reshape(3)
                         for e in ends_raw),
                   str(data.get("name", "")),
                   None if ro is None else np.asarray(ro, dtype=np.float64))
