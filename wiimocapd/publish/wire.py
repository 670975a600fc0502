"""Versioned wire format for the ZeroMQ PUB stream: message dicts <-> frames, no sockets.

Every message is two ZeroMQ frames, ``[topic, body]``: the topic is ASCII (subscribers filter on
it by prefix) and the body is a msgpack map that always carries ``"v": WIRE_VERSION``. This is
pyzmq's serialisation advice ("start with a function that turns a message into a sequence of
sendable buffers, and the inverse"); msgpack only builds plain data, so decoding untrusted frames
never runs code (no pickle anywhere). The schema is documented in ``docs/wire-format.md``.

The builders (:func:`pose_message` & co.) validate their arguments, turn numpy arrays and scalars
into plain Python ``int``/``float``/``bool`` and return the body dict; :func:`encode` packs it.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import msgpack

from wiimocapd.errors import WireError
from wiimocapd.layout import DEFAULT_LAYOUT

WIRE_VERSION: Final = 1
"""Bumped only for changes an old client would misread; adding keys or topics does not bump it."""

TOPIC_POSE: Final = "pose"
TOPIC_SENSORS: Final = "sensors"
TOPIC_STATUS: Final = "status"
TOPIC_SKELETON: Final = "skeleton"
TOPICS: Final = (TOPIC_POSE, TOPIC_SENSORS, TOPIC_STATUS, TOPIC_SKELETON)

N_SENSORS: Final = len(DEFAULT_LAYOUT)
"""Four remotes plus four Nunchuks; per-sensor lists are always this long, in config slot order."""

MAX_BODY_BYTES: Final = 1 << 20
"""Refuse bigger bodies before unpacking: a pose is < 2 kB, so 1 MiB only stops abuse."""

KNOWN_FLAGS: Final = frozenset(
    {"sensor_missing", "extrapolated", "stale", "no_model", "cluster_switch", "calibrating"}
)
"""Flags the daemon emits today; clients must ignore flags they do not know."""

CONTROLLER_STATES: Final = frozenset(
    {"searching", "connecting", "calibrating", "streaming", "stale", "lost"}
)
"""Values of ``status.controllers[].state`` (see docs/wire-format.md for the life cycle)."""

_TOPIC_RE: Final = re.compile(r"[a-z][a-z0-9_.]{0,31}")
_FLAG_RE: Final = _TOPIC_RE


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """One row of the ``status`` message: what a game UI shows per Wii Remote slot."""

    slot: int
    serial: str | None
    segments: tuple[str, ...]
    connected: bool
    state: str
    battery: float | None = None
    reports_per_s: float = 0.0
    dropped: int = 0
    max_gap_ms: float = 0.0
    extension: str | None = None


# ---------------------------------------------------------------- plain-value coercion helpers


def _float(x: Any, what: str) -> float:
    """Return ``x`` as a finite plain float (numpy scalars included), else raise WireError."""
    if type(x) is float and math.isfinite(x):  # the daemon's own values: no conversion
        return x
    if isinstance(x, bool):
        raise WireError(f"{what}: expected a number, got bool")
    try:
        f = float(x)
    except (TypeError, ValueError):
        raise WireError(f"{what}: expected a number, got {type(x).__name__}") from None
    if not math.isfinite(f):
        raise WireError(f"{what}: expected a finite number, got {f!r}")
    return f


def _int(x: Any, what: str) -> int:
    """Return ``x`` as a plain int (numpy integers included), refusing bools and floats."""
    if type(x) is int:
        return x
    if isinstance(x, bool) or not hasattr(x, "__index__"):
        raise WireError(f"{what}: expected an int, got {type(x).__name__}")
    return int(x.__index__())


def _bool(x: Any, what: str) -> bool:
    """Return ``x`` as a plain bool (``numpy.bool_`` included), refusing ints and strings."""
    if isinstance(x, bool) or type(x).__name__ in ("bool_", "bool"):
        return bool(x)
    raise WireError(f"{what}: expected a bool, got {type(x).__name__}")


def _str(x: Any, what: str) -> str:
    """Return ``x`` if it is a str, else raise WireError."""
    if not isinstance(x, str):
        raise WireError(f"{what}: expected a str, got {type(x).__name__}")
    return x


def _float_array(x: Any, width: int, finite: bool = True) -> Any:
    """``x`` as a finite float64 numpy array of shape (n, width), or None for anything else
    (other types, shapes or non-finite values take the checked path and its error);
    ``finite=False`` leaves the finiteness to the caller."""
    if type(x).__module__ != "numpy" or getattr(x, "ndim", 0) != 2 or x.shape[1] != width \
            or x.dtype.kind != "f":
        return None
    import numpy as np  # only ever here for a numpy array: the lean client never gets one

    a = x.astype(np.float64, copy=False)
    if not finite:
        return a
    return a if np.logical_and.reduce(np.isfinite(a), axis=None) else None


def _rows(x: Any, width: int, what: str) -> list[list[float]]:
    """Turn an (n, width) array-like into a list of lists of finite plain floats."""
    a = _float_array(x, width)
    if a is not None:  # the live path: checked and converted in C, the same floats
        rows: list[list[float]] = a.tolist()
        return rows
    if hasattr(x, "tolist"):  # numpy: one C-level conversion instead of n*width float() calls
        x = x.tolist()
    if not isinstance(x, Sequence) or isinstance(x, str | bytes):
        raise WireError(f"{what}: expected a sequence of {width}-vectors")
    out = []
    for i, row in enumerate(x):
        if hasattr(row, "tolist"):
            row = row.tolist()
        if not isinstance(row, Sequence) or isinstance(row, str | bytes) or len(row) != width:
            raise WireError(f"{what}[{i}]: expected {width} numbers, got {row!r}")
        out.append([_float(c, f"{what}[{i}]") for c in row])
    return out


def _list(x: Any, what: str) -> list[Any]:
    """Turn an iterable (list, tuple, numpy array) into a list, refusing str/bytes/None."""
    if type(x) is tuple or type(x) is list:
        return list(x)
    if hasattr(x, "tolist"):
        x = x.tolist()
    if x is None or isinstance(x, str | bytes) or not isinstance(x, Iterable):
        raise WireError(f"{what}: expected a list, got {type(x).__name__}")
    return list(x)


def _numpy_of(x: Any, kind: str, n: int) -> list[Any] | None:
    """A 1-D numpy array of dtype kind ``kind`` and length ``n`` as a list (one C call: the
    live path), None for anything else (the checked path)."""
    if type(x).__module__ != "numpy" or getattr(x, "ndim", 0) != 1 or len(x) != n \
            or x.dtype.kind != kind:
        return None
    out: list[Any] = x.tolist()
    return out


def _n_bools(x: Any, n: int, what: str) -> list[bool]:
    """Exactly ``n`` bools as a list."""
    fast = _numpy_of(x, "b", n)
    if fast is not None:
        return fast
    xs = _list(x, what)
    if len(xs) != n:
        raise WireError(f"{what}: expected {n} values, got {len(xs)}")
    return [_bool(b, f"{what}[{i}]") for i, b in enumerate(xs)]


def _unit_quats(quat: Any) -> list[list[float]]:
    """Validate (n_joints, 4) ``[w, x, y, z]`` rows and renormalise them to unit length."""
    a = _float_array(quat, 4, finite=False)
    if a is not None:  # the live path, vectorised: the same operations in the same order
        import numpy as np

        sq = a * a
        n2 = sq[:, 0] + sq[:, 1]
        n2 += sq[:, 2]
        n2 += sq[:, 3]
        norm = np.sqrt(n2)
        # NaN or inf anywhere makes its norm fail this, and the checked path says which
        if np.minimum.reduce(norm) > 0.5 and np.maximum.reduce(norm) < 2.0:
            unit: list[list[float]] = (a / norm[:, None]).tolist()
            return unit
    rows = _rows(quat, 4, "quat")
    for i, q in enumerate(rows):
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        # a model output far from unit length is a bug upstream, not rounding to fix here
        if not 0.5 < norm < 2.0:
            raise WireError(f"quat[{i}]: expected a unit quaternion, got norm {norm:.3g}")
        rows[i] = [c / norm for c in q]
    return rows


# ---------------------------------------------------------------------------------- builders


def pose_message(
    *,
    seq: int,
    t: float,
    t_pub: float,
    joints_version: int,
    quat: Any,
    fresh: Sequence[bool] | Any,
    cluster: int = -1,
    blend: Iterable[tuple[int, float]] | None = None,
    missing: Iterable[str] = (),
    flags: Iterable[str] = (),
) -> dict[str, Any]:
    """Body of a ``pose`` message: one 60 Hz tick's local joint rotations.

    Parameters
    ----------
    seq : int
        Tick counter, 0 for the first pose after start, +1 per published pose.
    t : float
        Capture time of the tick in seconds (monotonic or recording clock).
    t_pub : float
        ``time.time()`` when the caller publishes (lets clients measure latency across hosts).
    joints_version : int
        Identifies the skeleton the rotations refer to (see :func:`joints_version_of`).
    quat : array-like of shape (n_joints, 4)
        Local rotation of each joint relative to its parent, ``[w, x, y, z]``, model joint order;
        rows are renormalised to unit length. The root row carries tilt only (no heading).
    fresh : sequence of 8 bools
        Whether each sensor delivered a new sample for this tick.
    cluster : int
        Motion-model cluster used, or -1 when not applicable.
    blend : iterable of (cluster, weight), optional
        Clusters blended into this pose, weights summing to about 1.
    missing : iterable of str
        Names of sensors with no usable data; adds the ``sensor_missing`` flag when non-empty.
    flags : iterable of str
        Lower-case tags such as ``extrapolated``; clients ignore ones they do not know.
    """
    missing_l = [_str(m, f"missing[{i}]") for i, m in enumerate(_list(missing, "missing"))]
    flags_l = [_str(f, f"flags[{i}]") for i, f in enumerate(_list(flags, "flags"))]
    if missing_l and "sensor_missing" not in flags_l:
        flags_l.append("sensor_missing")
    for i, f in enumerate(flags_l):
        if not _FLAG_RE.fullmatch(f):
            raise WireError(f"flags[{i}]: expected a lower-case tag, got {f!r}")
    blend_l = None
    if blend is not None:
        blend_l = []
        for i, pair in enumerate(_list(blend, "blend")):
            if not isinstance(pair, Sequence) or len(pair) != 2:
                raise WireError(f"blend[{i}]: expected [cluster, weight], got {pair!r}")
            blend_l.append([_int(pair[0], f"blend[{i}][0]"), _float(pair[1], f"blend[{i}][1]")])
    seq_i = _int(seq, "seq")
    if seq_i < 0:
        raise WireError(f"seq: expected >= 0, got {seq_i}")
    return {
        "v": WIRE_VERSION,
        "seq": seq_i,
        "t": _float(t, "t"),
        "t_pub": _float(t_pub, "t_pub"),
        "joints_version": _int(joints_version, "joints_version"),
        "quat": _unit_quats(quat),
        # accelerometers measure gravity, not heading: the root's yaw is always identity
        "root_tilt_only": True,
        "cluster": _int(cluster, "cluster"),
        "blend": blend_l,
        "fresh": _n_bools(fresh, N_SENSORS, "fresh"),
        "missing": missing_l,
        "flags": flags_l,
    }


def sensors_message(
    *,
    seq: int,
    t: float,
    names: Sequence[str],
    accel_g: Any,
    fresh: Sequence[bool] | Any,
    ticks_since_fresh: Sequence[int] | Any,
) -> dict[str, Any]:
    """Body of a ``sensors`` message: the calibrated accelerations the pose was computed from.

    Parameters
    ----------
    seq : int
        Same ``seq`` as the pose of this tick.
    t : float
        Capture time of the tick in seconds.
    names : sequence of 8 str
        Body segment of each sensor, e.g. ``"forearm_l"``.
    accel_g : array-like of shape (8, 3)
        Acceleration in g in each sensor's own frame (held values for stale sensors).
    fresh : sequence of 8 bools
        Whether each sensor delivered a new sample for this tick.
    ticks_since_fresh : sequence of 8 ints
        Ticks since each sensor's last new sample (0 when fresh).
    """
    names_l = [_str(n, f"names[{i}]") for i, n in enumerate(_list(names, "names"))]
    if len(names_l) != N_SENSORS:
        raise WireError(f"names: expected {N_SENSORS} values, got {len(names_l)}")
    accel = _rows(accel_g, 3, "accel_g")
    if len(accel) != N_SENSORS:
        raise WireError(f"accel_g: expected {N_SENSORS} rows, got {len(accel)}")
    ticks = _numpy_of(ticks_since_fresh, "i", N_SENSORS)
    if ticks is None:
        ticks_l = _list(ticks_since_fresh, "ticks_since_fresh")
        ticks = [_int(k, f"ticks_since_fresh[{i}]") for i, k in enumerate(ticks_l)]
    if len(ticks) != N_SENSORS or min(ticks) < 0:
        raise WireError(f"ticks_since_fresh: expected {N_SENSORS} ints >= 0, got {ticks}")
    return {
        "v": WIRE_VERSION,
        "seq": _int(seq, "seq"),
        "t": _float(t, "t"),
        "names": names_l,
        "accel_g": accel,
        "fresh": _n_bools(fresh, N_SENSORS, "fresh"),
        "ticks_since_fresh": ticks,
    }


def _controller_row(c: ControllerStatus | Mapping[str, Any], i: int) -> dict[str, Any]:
    """One validated ``status.controllers`` map from a ControllerStatus or an equivalent mapping."""
    d: Mapping[str, Any] = c if isinstance(c, Mapping) else {
        f: getattr(c, f) for f in ControllerStatus.__dataclass_fields__
    }
    w = f"controllers[{i}]"
    unknown = set(d) - set(ControllerStatus.__dataclass_fields__)
    if unknown:
        raise WireError(f"{w}: unknown keys {sorted(unknown)}")
    try:
        state = _str(d["state"], f"{w}.state")
        battery = d.get("battery")
        serial = d["serial"]
        extension = d.get("extension")
        row: dict[str, Any] = {
            "slot": _int(d["slot"], f"{w}.slot"),
            "serial": None if serial is None else _str(serial, f"{w}.serial"),
            "segments": [_str(s, f"{w}.segments") for s in _list(d["segments"], f"{w}.segments")],
            "connected": _bool(d["connected"], f"{w}.connected"),
            "state": state,
            "battery": None if battery is None else _float(battery, f"{w}.battery"),
            "reports_per_s": _float(d.get("reports_per_s", 0.0), f"{w}.reports_per_s"),
            "dropped": _int(d.get("dropped", 0), f"{w}.dropped"),
            "max_gap_ms": _float(d.get("max_gap_ms", 0.0), f"{w}.max_gap_ms"),
            "extension": None if extension is None else _str(extension, f"{w}.extension"),
        }
    except KeyError as err:
        raise WireError(f"{w}: missing key {err.args[0]!r}") from None
    if state not in CONTROLLER_STATES:
        raise WireError(f"{w}.state: expected one of {sorted(CONTROLLER_STATES)}, got {state!r}")
    if row["battery"] is not None and not 0.0 <= row["battery"] <= 1.0:
        raise WireError(f"{w}.battery: expected 0..1 or None, got {row['battery']}")
    return row


def status_message(
    *, t: float, controllers: Iterable[ControllerStatus | Mapping[str, Any]],
    mounting: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Body of a ``status`` message: link health per controller slot (sent about once a second),
    and the mounting calibration's state (``mounting``: state, pose, instruction ...; optional,
    see docs/wire-format.md)."""
    rows = [_controller_row(c, i) for i, c in enumerate(_list(controllers, "controllers"))]
    body = {"v": WIRE_VERSION, "t": _float(t, "t"), "controllers": rows}
    if mounting is not None:
        if not isinstance(mounting, Mapping) or not isinstance(mounting.get("state"), str):
            raise WireError("mounting: expected a map with a state")
        body["mounting"] = dict(mounting)
    return body


def joints_version_of(joints: Sequence[str], parents: Sequence[int], offsets: Any) -> int:
    """A stable 31-bit skeleton id (CRC-32 of its canonical msgpack) for ``joints_version``."""
    canon = msgpack.packb(
        [list(joints), [int(p) for p in _list(parents, "parents")], _rows(offsets, 3, "offsets")]
    )
    return zlib.crc32(canon) & 0x7FFF_FFFF  # non-negative and fits every client's int32


def skeleton_message(
    *,
    joints: Sequence[str],
    parents: Sequence[int] | Any,
    offsets: Any,
    joints_version: int | None = None,
) -> dict[str, Any]:
    """Body of a ``skeleton`` message: the joint tree poses refer to (re-sent at least every 1 s).

    Parameters
    ----------
    joints : sequence of str, length n_joints
        Joint names in model order (the order of ``pose.quat``).
    parents : sequence of int, length n_joints
        Parent index of each joint; -1 for the single root, which comes first. Parents precede
        their children, so forward kinematics is one pass in list order.
    offsets : array-like of shape (n_joints, 3)
        Rest-pose offset of each joint from its parent, metres, Y up.
    joints_version : int, optional
        Defaults to :func:`joints_version_of` of the other arguments.
    """
    names = [_str(j, f"joints[{i}]") for i, j in enumerate(_list(joints, "joints"))]
    par = [_int(p, f"parents[{i}]") for i, p in enumerate(_list(parents, "parents"))]
    off = _rows(offsets, 3, "offsets")
    n = len(names)
    if n == 0 or len(par) != n or len(off) != n:
        raise WireError(f"skeleton: {n} joints, {len(par)} parents, {len(off)} offsets")
    if len(set(names)) != n:
        raise WireError("joints: names must be unique")
    if par[0] != -1:
        raise WireError(f"parents[0]: the root comes first with parent -1, got {par[0]}")
    for i, p in enumerate(par[1:], start=1):
        if not 0 <= p < i:
            raise WireError(f"parents[{i}]: expected an earlier joint index 0..{i - 1}, got {p}")
    version = joints_version_of(names, par, off) if joints_version is None else joints_version
    return {
        "v": WIRE_VERSION,
        "joints_version": _int(version, "joints_version"),
        "joints": names,
        "parents": par,
        "offsets": off,
        "up_axis": "Y",
        "units": "m",
        "quat_order": "wxyz",
    }


def skeleton_message_of(skeleton: Any) -> dict[str, Any]:
    """The ``skeleton`` message of a :class:`~wiimocapd.skeleton.skeleton.Skeleton` (metres).

    The fields of :func:`skeleton_message`, plus (additive, wire version 1): ``rest`` —
    ``"tpose"`` when the rotations are canonical (every rest rotation identity, the body in the
    T-pose: Y up, facing +Z, left arm along +X), else ``"bind"``; ``rest_rotations`` (n, 4) the
    local rotations of that rest pose; ``end_sites`` per joint the end-site offset (3,) or None
    (head, hands, feet); ``humanoid`` per joint its :data:`HUMANOID_BONES` name or None."""
    body = skeleton_message(joints=list(skeleton.names), parents=list(skeleton.parents),
                            offsets=skeleton.offsets)
    body["rest"] = "tpose" if skeleton.is_canonical else "bind"
    body["rest_rotations"] = _rows(skeleton.rest_rotations, 4, "rest_rotations")
    body["end_sites"] = [None if e is None else _rows([e], 3, f"end_sites[{i}]")[0]
                         for i, e in enumerate(skeleton.end_sites)]
    body["humanoid"] = [HUMANOID_BONES.get(n) for n in skeleton.names]
    return body


#: Pose-set joint -> Unity ``HumanBodyBones`` / VRM bone name (the VMC protocol's names): the
#: skeleton message's ``humanoid`` key, so an engine maps joints without a table of its own.
HUMANOID_BONES: Final[Mapping[str, str]] = {
    "Hips": "Hips", "Spine": "Spine", "Chest": "Chest", "Neck": "Neck", "Head": "Head",
    **{f"{part}_{s}": f"{side}{part}"
       for s, side in (("L", "Left"), ("R", "Right"))
       for part in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot")},
}


# ------------------------------------------------------------------------------ encode/decode


def _plain(obj: Any) -> Any:
    """msgpack ``default`` hook: numpy arrays and scalars become lists and Python numbers."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, tuple | frozenset | set):
        return list(obj)
    raise TypeError(f"cannot put {type(obj).__name__} on the wire")


def encode(topic: str, body: Mapping[str, Any]) -> list[bytes]:
    """Turn a message into its two ZeroMQ frames ``[topic, msgpack(body)]``."""
    if not isinstance(topic, str) or not _TOPIC_RE.fullmatch(topic):
        raise WireError(f"topic: expected lower-case ASCII like 'pose', got {topic!r}")
    if not isinstance(body, Mapping):
        raise WireError(f"body: expected a mapping, got {type(body).__name__}")
    if body.get("v") != WIRE_VERSION:
        raise WireError(f"body.v: expected {WIRE_VERSION}, got {body.get('v')!r}")
    try:
        packed = msgpack.packb(dict(body), use_bin_type=True, default=_plain)
    except (TypeError, ValueError, OverflowError) as err:
        raise WireError(f"{topic}: cannot encode body: {err}") from err
    return [topic.encode("ascii"), packed]


def _no_ext(code: int, data: bytes) -> Any:
    """msgpack ``ext_hook``: the schema has no extension types, so any is an error."""
    raise WireError(f"msgpack extension type {code} is not part of the schema")


_PLAIN_TYPES: Final = (str, int, float, bool, type(None))


def _check_plain(x: Any, what: str, depth: int = 0) -> None:
    """Refuse anything but maps with str keys, lists, str, numbers, bools and nil."""
    if isinstance(x, _PLAIN_TYPES):
        return
    if depth > 8:  # the schema nests 3 deep; deeper input is hostile
        raise WireError(f"{what}: nested too deeply")
    if isinstance(x, list):
        for i, item in enumerate(x):
            _check_plain(item, f"{what}[{i}]", depth + 1)
    elif isinstance(x, dict):
        for k, item in x.items():
            if not isinstance(k, str):
                raise WireError(f"{what}: map key {k!r} is not a str")
            _check_plain(item, f"{what}.{k}", depth + 1)
    else:
        raise WireError(f"{what}: {type(x).__name__} is not part of the schema")


def _is_num(x: Any) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _is_int(x: Any) -> bool:
    """An int that is not a bool."""
    return isinstance(x, int) and not isinstance(x, bool)


def _is_list_of(pred: Any, n: int | None = None) -> Any:
    """A checker for a list whose items all satisfy ``pred`` (and of length ``n`` if given)."""
    return lambda x: isinstance(x, list) and (n is None or len(x) == n) and all(map(pred, x))


def _is_vec(width: int) -> Any:
    """A checker for a list of ``width`` finite numbers."""
    return _is_list_of(_is_num, width)


_IS_STR = lambda x: isinstance(x, str)  # noqa: E731
_IS_BOOL = lambda x: isinstance(x, bool)  # noqa: E731

_SCHEMA: Final[dict[str, dict[str, Any]]] = {
    TOPIC_POSE: {
        "seq": _is_int,
        "t": _is_num,
        "t_pub": _is_num,
        "joints_version": _is_int,
        "quat": _is_list_of(_is_vec(4)),
        "root_tilt_only": _IS_BOOL,
        "cluster": _is_int,
        "blend": lambda x: x is None or _is_list_of(_is_vec(2))(x),
        "fresh": _is_list_of(_IS_BOOL),
        "missing": _is_list_of(_IS_STR),
        "flags": _is_list_of(_IS_STR),
    },
    TOPIC_SENSORS: {
        "seq": _is_int,
        "t": _is_num,
        "names": _is_list_of(_IS_STR),
        "accel_g": _is_list_of(_is_vec(3)),
        "fresh": _is_list_of(_IS_BOOL),
        "ticks_since_fresh": _is_list_of(_is_int),
    },
    TOPIC_STATUS: {"t": _is_num, "controllers": _is_list_of(lambda c: isinstance(c, dict))},
    TOPIC_SKELETON: {
        "joints_version": _is_int,
        "joints": _is_list_of(_IS_STR),
        "parents": _is_list_of(_is_int),
        "offsets": _is_list_of(_is_vec(3)),
        "up_axis": _IS_STR,
        "units": _IS_STR,
        "quat_order": _IS_STR,
    },
}


def _as_bytes(frame: Any, what: str) -> bytes:
    """Bytes of a frame given as bytes, bytearray, memoryview or ``zmq.Frame`` (buffer protocol)."""
    if isinstance(frame, bytes):
        return frame
    try:
        return bytes(memoryview(frame))
    except TypeError:
        raise WireError(f"{what}: expected bytes, got {type(frame).__name__}") from None


def decode(frames: Sequence[Any]) -> tuple[str, dict[str, Any]]:
    """Turn two received frames back into ``(topic, body)``, checking the v1 schema strictly.

    Raises :class:`WireError` for anything else: wrong frame count, unknown topic, bad msgpack,
    extension types, a ``v`` other than 1, missing or mistyped keys. Unknown extra keys are kept
    (additive changes do not bump the version).
    """
    if isinstance(frames, bytes | str) or not isinstance(frames, Sequence):
        raise WireError(f"expected a list of 2 frames, got {type(frames).__name__}")
    if len(frames) != 2:
        raise WireError(f"expected 2 frames (topic, body), got {len(frames)}")
    raw_topic = _as_bytes(frames[0], "topic")
    try:
        topic = raw_topic.decode("ascii")
    except UnicodeDecodeError:
        raise WireError(f"topic: not ASCII: {raw_topic[:32]!r}") from None
    if topic not in _SCHEMA:
        raise WireError(f"topic: expected one of {list(TOPICS)}, got {topic[:32]!r}")
    raw_body = _as_bytes(frames[1], "body")
    if len(raw_body) > MAX_BODY_BYTES:
        raise WireError(f"{topic}: body of {len(raw_body)} bytes exceeds {MAX_BODY_BYTES}")
    try:
        body = msgpack.unpackb(
            raw_body, raw=False, strict_map_key=True, ext_hook=_no_ext, use_list=True
        )
    except WireError:
        raise
    except (ValueError, TypeError, msgpack.UnpackException) as err:
        # UnicodeDecodeError (raw=False) and ExtraData are ValueErrors
        raise WireError(f"{topic}: body is not valid msgpack: {err}") from err
    if not isinstance(body, dict):
        raise WireError(f"{topic}: body is a {type(body).__name__}, expected a map")
    _check_plain(body, topic)
    if not _is_int(body.get("v")) or body["v"] != WIRE_VERSION:
        raise WireError(f"{topic}.v: expected {WIRE_VERSION}, got {body.get('v')!r}")
    for key, ok in _SCHEMA[topic].items():
        if key not in body:
            raise WireError(f"{topic}.{key}: missing")
        if not ok(body[key]):
            raise WireError(f"{topic}.{key}: unexpected value {str(body[key])[:60]}")
    return topic, body
