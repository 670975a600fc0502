"""The synchronised motion database of the paper (section 4.1): pairs (sensor frame, pose).

Poses are canonical (``skeleton.canonical``): clips of different skeletons mix, and the
database's skeleton is the first clip's body in the canonical T-pose. Built from BVH clips with
synthesised sensors (every clip goes through the simulated controllers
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

from ..errors import ModelError
from ..model.io import load_model, save_model
from ..layout import DEFAULT_LAYOUT, SensorLayout
from ..synthesis.profiles import ErrorProfile, get_profile
from ..synthesis.synth import frames_for_take, synthesize_session
from ..synthesis.takes import Take, load_take
from ..skeleton.jointset import JOINTS_18, Pose
from ..skeleton.canonical import ensure_rest_offsets
from ..skeleton.skeleton import Skeleton

DATABASE_FORMAT = "wiimocapd.database"
#: Decompressed size a database may have (the 2,586 clips of mocap-large: ~1.2 GB).
DATABASE_MAX_BYTES = 64 << 30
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
            if d.skeleton.is_canonical != base.skeleton.is_canonical:
                raise ModelError("databases differ in pose space (canonical and not): rebuild "
                                 "the older one")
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
            "jointset": sk.to_json(),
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
        # databases of many clips are large; the loader still holds them to 100x the file
        header, arrays = load_model(path, DATABASE_FORMAT, max_bytes=DATABASE_MAX_BYTES)
        try:
            sk = ensure_rest_offsets(Skeleton.from_json(header["jointset"]))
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
        if not all(isinstance(c, dict) for c in db.clips):
            raise ModelError(f"{path}: header clips: expected a list of objects (name, source, "
                             f"sha256 ...)")
        if n and (not np.issubdtype(db.clip.dtype, np.integer) or db.clip.min() < 0
                  or db.clip.max() >= len(db.clips)):
            raise ModelError(f"{path}: array clip: expected indices into the {len(db.clips)} "
                             f"clips of the header")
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


#: Bumped whenever synthesis would give other sensor data for the same clip and seed, so a
#: database cache written by older code is not reused.
SYNTH_VERSION = 2  # 2: poses stored in the canonical T-pose space


def clip_seed(seed: int, clip_sha256: str, mirror: bool, speed: float) -> int:
    """The synthesis seed of one clip variant: from the database seed and the clip's content,
    so a clip gets the same sensor errors whichever set (or order) it is built in, and a
    cached clip can be reused by every database that contains it."""
    key = [int(seed), int(clip_sha256[:8], 16), int(mirror), int(round(speed * 1000))]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def _clip_pairs(path: str, profile: str, seed: int, layout: SensorLayout, mirror: bool,
                speed: float) -> tuple[tuple[Any, ...], dict[str, Any], Skeleton]:
    """Synthesise one clip variant: (sensors, fresh, quats, root), its clip entry, skeleton."""
    take = load_take(path, rate_hz=RATE_HZ / speed)
    if speed != 1.0:
        pose = take.pose
        take = take.with_pose(Pose(pose.jointset, pose.local_rotations, pose.root_position,
                                   1.0 / RATE_HZ), f"@{speed:g}x")
    if mirror:
        from ..synthesis.mirror import mirror_take

        take = mirror_take(take)
    cs = clip_seed(seed, take.sha256, mirror, speed)
    sensors, fresh, ti = pairs_from_synthesis(take, layout=layout, profile=get_profile(profile),
                                              seed=cs)
    arrays = (sensors.astype(np.float32), fresh.astype(bool),
              take.pose.local_rotations[ti].astype(np.float32),
              take.pose.root_position[ti].astype(np.float32))
    entry = {"name": take.name, "source": str(path), "sha256": take.sha256,
             "frames": int(len(ti)), "offset_s": PREROLL_S, "seed": cs,
             "mirror": bool(mirror), "speed": float(speed)}
    return arrays, entry, take.skeleton


class ClipCache:
    """Synthesised clips on disk, one ``.npz`` per clip variant, keyed by everything that
    decides its content (clip bytes, profile, seed, variant, layout, synthesis version), so a
    database of thousands of clips is synthesised once and every later build or subset of it
    reads the files back."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)

    def key(self, clip_sha256: str, profile: str, seed: int, layout: SensorLayout,
            mirror: bool, speed: float) -> str:
        import hashlib
        import json

        blob = json.dumps([SYNTH_VERSION, clip_sha256, profile, int(seed), bool(mirror),
                           float(speed), layout.to_json()], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.npz"

    def get(self, key: str) -> tuple[tuple[Any, ...], dict[str, Any], Skeleton] | None:
        p = self.path(key)
        if not p.exists():
            return None
        try:
            header, a = load_model(p, "wiimocapd.clip")
            sk = Skeleton.from_json(header["jointset"])
            return ((a["sensors_g"], a["fresh"], a["quats"], a["root_position"]),
                    dict(header["clip"]), sk)
        except (ModelError, KeyError, TypeError, ValueError):
            return None  # a damaged cache entry is synthesised again

    def put(self, key: str, item: tuple[tuple[Any, ...], dict[str, Any], Skeleton]) -> None:
        arrays, entry, sk = item
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp.npz")
        save_model(tmp, dict(zip(("sensors_g", "fresh", "quats", "root_position"), arrays)),
                   {"format": "wiimocapd.clip", "clip": entry,
                    "jointset": sk.to_json()})
        os.replace(tmp, p)


def _cached_clip(args: tuple[Any, ...]) -> tuple[tuple[Any, ...], dict[str, Any], Skeleton]:
    """One clip variant from the cache, synthesised (and stored) when missing; a worker."""
    path, profile, seed, layout, mirror, speed, folder = args
    if folder is None:
        return _clip_pairs(path, profile, seed, layout, mirror, speed)
    from ..synthesis.takes import file_sha256

    cache = ClipCache(folder)
    key = cache.key(file_sha256(path), profile, seed, layout, mirror, speed)
    item = cache.get(key)
    if item is None:
        item = _clip_pairs(path, profile, seed, layout, mirror, speed)
        cache.put(key, item)
    return item


def build_from_bvh(paths: Sequence[str | os.PathLike[str]], *, profile: str = "realistic",
                   seed: int = 0, layout: SensorLayout = DEFAULT_LAYOUT,
                   progress: Progress | None = None, mirror: bool = False,
                   speed: float = 1.0, cache: str | os.PathLike[str] | None = None,
                   jobs: int = 1) -> Database:
    """Build a database from mocap clips with sensors synthesised by the simulated controllers.

    With ``mirror`` every clip is reflected left-right first (``synthesis.mirror``): the same
    motions performed with the other hand and foot, for augmentation. ``speed`` plays every
    clip that many times faster (resampled, so a 0.8 is the same motion performed more slowly;
    the synthesised accelerations change accordingly), for tempo augmentation.

    Each clip variant's seed comes from ``seed`` and the clip's content (:func:`clip_seed`).
    ``cache`` (a folder) keeps every synthesised clip for later builds (:class:`ClipCache`);
    ``jobs`` > 1 synthesises that many clips at once in worker processes (same result).
    """
    if not (np.isfinite(speed) and 0.25 <= speed <= 4.0):
        raise ModelError(f"speed: expected a factor in [0.25, 4], got {speed}")
    get_profile(profile)  # an unknown profile fails here, not in a worker
    if not paths:
        raise ModelError("no clips given")
    folder = None if cache is None else str(cache)
    work = [(str(p), profile, int(seed), layout, bool(mirror), float(speed), folder)
            for p in paths]
    items: list[Any] = [None] * len(work)
    if jobs > 1 and len(work) > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_cached_clip, w): i for i, w in enumerate(work)}
            for done, fut in enumerate(as_completed(futures)):
                i = futures[fut]
                items[i] = fut.result()
                if progress:
                    progress(done, len(work), work[i][0])
    else:
        for i, w in enumerate(work):
            if progress:
                progress(i, len(work), w[0])
            items[i] = _cached_clip(w)
    if progress:
        progress(len(work), len(work), "done")
    skeleton = items[0][2]
    parts: list[tuple[Any, ...]] = []
    for i, (arrays, entry, sk) in enumerate(items):
        if sk.names != skeleton.names or sk.parents != skeleton.parents:
            raise ModelError(f"{work[i][0]}: another joint set than {work[0][0]} "
                             f"({len(sk.names)} joints); one database holds one joint set")
        parts.append((*arrays, np.full(len(arrays[0]), i, np.int32)))
    return _assemble(parts, skeleton, layout, [e for _, e, _ in items], profile, seed)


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
    from ..synthesis.sync_take import sync_recording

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
        from ..synthesis.takes import file_sha256

        clips.append({"name": take.name, "source": str(bvh), "sha256": take.sha256,
                      "recording": str(hid), "recording_sha256": file_sha256(hid),
                      "frames": int(len(ti)), "offset_s": sync.offset_s,
                      "drift_s": sync.drift_s, "confidence": sync.confidence})
    if skeleton is None:
        raise ModelError("no clips given")
    return _assemble(parts, skeleton, layout, clips, "recorded", 0)


__all__ = ["Database", "build_from_bvh", "build_from_recordings", "DATABASE_FORMAT", "JOINTS_18"]
