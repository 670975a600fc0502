"""The synchronised motion database of the paper (section 4.1): pairs (sensor frame, pose).

Built from BVH clips with synthesised sensors (every clip goes through the simulated controllers
and the real capture pipeline), or from real recordings aligned with their mocap by the fist
strikes. Stored as ``.npz`` arrays plus a JSON header (joint set, skeleton, sensor layout,
profile, seed, source files and their hashes); never pickled.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ModelError
from .model.io import load_model, save_model
from .sensors.layout import DEFAULT_LAYOUT, SensorLayout
from .sensors.profiles import ErrorProfile, get_profile
from .sensors.synth import frames_for_take, synthesize_session
from .sensors.takes import Take, load_take
from .skeleton.jointset import JOINTS_18, Pose
from .skeleton.kinematics import Skeleton

DATABASE_FORMAT = "wiimocapd.database"
RATE_HZ = 60.0
#: Synthesised recordings start this long before the take (its first pose held), so the
#: controllers' bring-up (~50 ms) is over and every take frame has fresh sensor data.
PREROLL_S = 0.25
Progress = Callable[[int, int, str], None]


@dataclass
class Database:
    """Synchronised frames of many clips.

    Attributes
    ----------
    sensors_g : ndarray of shape (n_frames, 3 * n_sensors), float32
        Sensor frames in layout order (x, y, z per sensor).
    fresh : ndarray of shape (n_frames, n_sensors), bool
    quats : ndarray of shape (n_frames, n_joints, 4), float32
        Local joint rotations ``[w, x, y, z]`` in the joint set's order (root: global).
    root_position : ndarray of shape (n_frames, 3), float32
        Root position in metres.
    clip : ndarray of shape (n_frames,), int32
        Index into ``clips`` of each frame's source clip.
    clips : list of dict
        Per clip: name, source path, sha256, frames, offset_s (and recording path/hash).
    """

    sensors_g: NDArray[np.float32]
    fresh: NDArray[np.bool_]
    quats: NDArray[np.float32]
    root_position: NDArray[np.float32]
    clip: NDArray[np.int32]
    skeleton: Skeleton
    layout: SensorLayout
    clips: list[dict[str, Any]] = field(default_factory=list)
    profile: str = "realistic"
    seed: int = 0
    rate_hz: float = RATE_HZ

    @property
    def n_frames(self) -> int:
        return int(self.sensors_g.shape[0])

    def clip_frames(self, i: int) -> NDArray[np.int64]:
        """Row indices of clip ``i``."""
        return np.nonzero(self.clip == i)[0]

    def subset(self, clip_indices: Sequence[int]) -> Database:
        """A database of only some clips (for whole-clip train/test splits)."""
        keep = np.isin(self.clip, np.asarray(clip_indices))
        remap = {old: new for new, old in enumerate(clip_indices)}
        clip = np.array([remap[c] for c in self.clip[keep]], dtype=np.int32)
        return Database(self.sensors_g[keep], self.fresh[keep], self.quats[keep],
                        self.root_position[keep], clip, self.skeleton, self.layout,
                        [self.clips[i] for i in clip_indices], self.profile, self.seed,
                        self.rate_hz)

    @classmethod
    def concat(cls, dbs: Sequence[Database]) -> Database:
        """Several databases of the same skeleton and layout as one (e.g. the same clips
        synthesised with several seeds: more sensor-error sessions per pose)."""
        if not dbs:
            raise ModelError("no databases to concatenate")
        base = dbs[0]
        for d in dbs[1:]:
            if d.skeleton.names != base.skeleton.names or d.layout.names != base.layout.names:
                raise ModelError("databases differ in joint set or sensor layout")
        clip, off = [], 0
        for d in dbs:
            clip.append(np.asarray(d.clip, dtype=np.int64) + off)
            off += len(d.clips)
        return cls(np.concatenate([d.sensors_g for d in dbs]),
                   np.concatenate([d.fresh for d in dbs]),
                   np.concatenate([d.quats for d in dbs]),
                   np.concatenate([d.root_position for d in dbs]),
                   np.concatenate(clip).astype(np.int32), base.skeleton, base.layout,
                   [c for d in dbs for c in d.clips], base.profile, base.seed, base.rate_hz)

    def header(self) -> dict[str, Any]:
        sk = self.skeleton
        return {
            "format": DATABASE_FORMAT,
            "rate_hz": self.rate_hz,
            "jointset": {"joints": list(sk.names), "parents": list(sk.parents),
                         "offsets_m": np.asarray(sk.offsets).tolist()},
            "layout": self.layout.to_json(),
            "profile": self.profile,
            "seed": self.seed,
            "clips": self.clips,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``.npz`` + JSON header."""
        save_model(path, {
            "sensors_g": self.sensors_g, "fresh": self.fresh, "quats": self.quats,
            "root_position": self.root_position, "clip": self.clip,
        }, self.header())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Database:
        """Read a database written by :meth:`save`; a bad file raises ModelError."""
        header, arrays = load_model(path, DATABASE_FORMAT)
        try:
            js = header["jointset"]
            sk = Skeleton(tuple(js["joints"]), tuple(js["parents"]),
                          np.asarray(js["offsets_m"], dtype=np.float64))
            layout = SensorLayout.from_json(header["layout"])
            db = cls(arrays["sensors_g"], arrays["fresh"], arrays["quats"],
                     arrays["root_position"], arrays["clip"], sk, layout,
                     list(header["clips"]), str(header["profile"]), int(header["seed"]),
                     float(header["rate_hz"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{path}: not a valid database: {err!r}") from err
        n = db.n_frames
        if (db.sensors_g.shape != (n, 3 * len(layout)) or db.quats.shape[:2] != (n, sk.n_joints)
                or db.clip.shape != (n,)):
            raise ModelError(f"{path}: array shapes do not agree with the header")
        return db


def pairs_from_synthesis(take: Take, *, layout: SensorLayout, profile: ErrorProfile,
                         seed: int) -> tuple[NDArray[np.float64], NDArray[np.bool_],
                                             NDArray[np.int64]]:
    """Synthesise a session for ``take`` and pair its frames with the take's.

    Returns the sensor frames (n, 3 * n_sensors), freshness (n, n_sensors) and the take frame
    index of each pair; frames before every sensor has reported once are dropped.
    """
    result = synthesize_session(take, layout=layout, profile=profile, seed=seed,
                                offset_s=PREROLL_S)
    _, accel, fresh = result.arrays()
    since = np.stack([f.ticks_since_fresh for f in result.frames])
    ti, ri = frames_for_take(result, take.n_frames)
    seen = since[ri].max(axis=1) < 1000  # every sensor has reported at least once
    ti, ri = ti[seen], ri[seen]
    return accel[ri].reshape(len(ri), -1), fresh[ri], ti


def build_from_bvh(paths: Sequence[str | os.PathLike[str]], *, profile: str = "realistic",
                   seed: int = 0, layout: SensorLayout = DEFAULT_LAYOUT,
                   progress: Progress | None = None, mirror: bool = False,
                   speed: float = 1.0) -> Database:
    """Build a database from mocap clips with sensors synthesised by the simulated controllers.

    With ``mirror`` every clip is reflected left-right first (``sensors.mirror``): the same
    motions performed with the other hand and foot, for augmentation. ``speed`` plays every
    clip that many times faster (resampled, so a 0.8 is the same motion performed more slowly;
    the synthesised accelerations change accordingly), for tempo augmentation.

    Each clip gets its own seed derived from ``seed`` and its position, so adding a clip does
    not change the others' sensor errors... only their order does.
    """
    if not (np.isfinite(speed) and 0.25 <= speed <= 4.0):
        raise ModelError(f"speed: expected a factor in [0.25, 4], got {speed}")
    prof = get_profile(profile)
    parts: list[tuple[Any, ...]] = []
    clips: list[dict[str, Any]] = []
    skeleton: Skeleton | None = None
    for i, p in enumerate(paths):
        if progress:
            progress(i, len(paths), str(p))
        take = load_take(p, rate_hz=RATE_HZ / speed)
        if speed != 1.0:
            pose = take.pose
            take = take.with_pose(Pose(pose.jointset, pose.local_rotations, pose.root_position,
                                       1.0 / RATE_HZ), f"@{speed:g}x")
        if mirror:
            from .sensors.mirror import mirror_take

            take = mirror_take(take)
        if skeleton is None:
            skeleton = take.skeleton
        key = [seed, i] + ([int(mirror)] if mirror or speed != 1.0 else [])
        key += [int(round(speed * 1000))] if speed != 1.0 else []
        clip_seed = int(np.random.SeedSequence(key).generate_state(1)[0])
        sensors, fresh, ti = pairs_from_synthesis(take, layout=layout, profile=prof,
                                                  seed=clip_seed)
        parts.append((sensors, fresh, take.pose.local_rotations[ti],
                      take.pose.root_position[ti], np.full(len(ti), i, np.int32)))
        clips.append({"name": take.name, "source": str(p), "sha256": take.sha256,
                      "frames": int(len(ti)), "offset_s": PREROLL_S,
                      "seed": clip_seed})
    if progress:
        progress(len(paths), len(paths), "done")
    if skeleton is None:
        raise ModelError("no clips given")
    return _assemble(parts, skeleton, layout, clips, profile, seed)


def _assemble(parts: list[tuple[Any, ...]], skeleton: Skeleton, layout: SensorLayout,
              clips: list[dict[str, Any]], profile: str, seed: int) -> Database:
    cat = [np.concatenate([p[k] for p in parts]) for k in range(5)]
    return Database(cat[0].astype(np.float32), cat[1].astype(bool), cat[2].astype(np.float32),
                    cat[3].astype(np.float32), cat[4].astype(np.int32), skeleton, layout,
                    clips, profile, seed)


def build_from_recordings(bvh_paths: Sequence[str | os.PathLike[str]],
                          hid_paths: Sequence[str | os.PathLike[str]], *,
                          layout: SensorLayout = DEFAULT_LAYOUT,
                          progress: Progress | None = None) -> Database:
    """Build a database from real recordings, each aligned to its mocap take by the strikes."""
    from .sensors.sync_take import sync_recording

    if len(bvh_paths) != len(hid_paths):
        raise ModelError(f"expected as many recordings as BVH clips, got {len(hid_paths)} "
                         f"recordings for {len(bvh_paths)} clips")
    parts: list[tuple[Any, ...]] = []
    clips: list[dict[str, Any]] = []
    skeleton: Skeleton | None = None
    for i, (bvh, hid) in enumerate(zip(bvh_paths, hid_paths)):
        if progress:
            progress(i, len(bvh_paths), str(hid))
        take = load_take(bvh)
        skeleton = skeleton or take.skeleton
        sync, frames = sync_recording(take, Path(hid), layout=layout)
        t_rec = np.array([f.t for f in frames])
        accel = np.stack([f.accel_g for f in frames]).reshape(len(frames), -1)
        fresh = np.stack([f.fresh for f in frames])
        since = np.stack([f.ticks_since_fresh for f in frames])
        # drift: the offset moves linearly from the start strike to the end strike
        tau = np.arange(take.n_frames) / RATE_HZ
        span = max(take.n_frames / RATE_HZ, 1e-9)
        offset = sync.offset_s + sync.drift_s * tau / span
        rec = np.rint((tau + offset) * RATE_HZ).astype(int) - 1
        ok = (rec >= 0) & (rec < len(t_rec))
        ti, ri = np.nonzero(ok)[0], rec[ok]
        seen = since[ri].max(axis=1) < 1000
        ti, ri = ti[seen], ri[seen]
        parts.append((accel[ri], fresh[ri], take.pose.local_rotations[ti],
                      take.pose.root_position[ti], np.full(len(ti), i, np.int32)))
        from .sensors.takes import file_sha256

        clips.append({"name": take.name, "source": str(bvh), "sha256": take.sha256,
                      "recording": str(hid), "recording_sha256": file_sha256(hid),
                      "frames": int(len(ti)), "offset_s": sync.offset_s,
                      "drift_s": sync.drift_s, "confidence": sync.confidence})
    if skeleton is None:
        raise ModelError("no clips given")
    return _assemble(parts, skeleton, layout, clips, "recorded", 0)


__all__ = ["Database", "build_from_bvh", "build_from_recordings", "DATABASE_FORMAT", "JOINTS_18"]
