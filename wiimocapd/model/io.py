"""Model persistence without pickle: one compressed ``.npz`` of numeric arrays plus a JSON header.

scikit-learn's persistence guide warns that pickle/joblib "loading can execute arbitrary code", so
models are stored as plain arrays and a JSON header (format name, version, hyperparameters). This
is the only module in ``wiimocapd.model`` doing I/O.

The reader trusts nothing in the file. It reads the zip itself instead of ``np.load``: only
``.npy`` members with plain numeric dtypes, each array's size taken from its ``.npy`` header
and summed over the archive *before* anything is inflated, against a budget (at most
``max_bytes``, and at most :data:`MAX_INFLATION` times the file's size: float weights hardly
compress, a zip bomb does), and each member read to exactly that size. The header carries a
SHA-256 of the header and every array (:data:`HASH_KEY`), checked on load: a file changed after
it was written is refused (files written before the hash existed load without one).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import re
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any, Protocol, Self, TypeVar

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError

__all__ = [
    "FORMAT_VERSION",
    "HASH_KEY",
    "HEADER_KEY",
    "load_estimator",
    "load_model",
    "save_estimator",
    "save_model",
]

#: Version written by :func:`save_model` unless the header says otherwise.
FORMAT_VERSION = 1
#: Archive member holding the UTF-8 JSON header as a uint8 array.
HEADER_KEY = "__header__"
#: Header entry holding the SHA-256 (hex) of the rest of the header and of every array.
HASH_KEY = "content_sha256"
#: Decompressed size a model may have (the default model is 2.5 MB).
MAX_MODEL_BYTES = 512 << 20
#: Decompressed size may exceed the file size this many times (numeric arrays compress ~1-3x;
#: a zip bomb ~1000x) ...
MAX_INFLATION = 100
#: ... though any file may inflate to this much.
MIN_BUDGET_BYTES = 64 << 20
#: More members than any model has; a header of more than this is not a model's.
MAX_MEMBERS = 10_000
MAX_HEADER_BYTES = 16 << 20
_NPY_HEADER_MAX = 10_000
_MEMBER_RE = re.compile(r"[A-Za-z0-9_.\-]{1,200}\.npy")

# Everything np.load / zipfile / zlib raise on a damaged archive (found by the fuzz tests).
_LOAD_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    TypeError,
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    RuntimeError,  # zipfile: a member flagged encrypted / with unsupported features
    zlib.error,
    pickle.UnpicklingError,
    struct.error,
    NotImplementedError,
    OverflowError,
    MemoryError,
)


class _Persistable(Protocol):
    """What :func:`save_estimator` needs from an estimator."""

    def get_params(self) -> dict[str, Any]: ...

    def to_arrays(self) -> dict[str, NDArray[Any]]: ...


_P = TypeVar("_P", bound="_Restorable")


class _Restorable(Protocol):
    """What :func:`load_estimator` needs from an estimator class."""

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any]) -> Self: ...


def _json_default(obj: object) -> object:
    """Let numpy scalars/arrays in hyperparameters (e.g. ``feature_weights``) reach JSON."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def save_model(
    path: str | os.PathLike[str], arrays: Mapping[str, NDArray[Any]], header: Mapping[str, Any]
) -> None:
    """Write arrays and a JSON header to one compressed ``.npz`` file, atomically.

    The file is written to a temporary name in the same directory and renamed, so a reader never
    sees half a model. The path is used as given (numpy's automatic ``.npz`` suffix is avoided).

    Parameters
    ----------
    path : str or PathLike
    arrays : mapping of str to ndarray
        Numeric (bool/int/uint/float) arrays; keys must not be ``"__header__"``.
    header : mapping
        JSON-serialisable; must contain ``"format"`` (str). ``"version"`` defaults to
        :data:`FORMAT_VERSION`.

    Raises
    ------
    ValueError
        For object/string arrays, a reserved or non-str key, or a header without a format name
        or that is not JSON-serialisable.
    """
    hdr = {k: v for k, v in header.items() if k != HASH_KEY}
    if not isinstance(hdr.get("format"), str) or not hdr["format"]:
        raise ValueError(f"header: expected a non-empty str 'format', got {hdr.get('format')!r}")
    hdr.setdefault("version", FORMAT_VERSION)
    try:
        text = json.dumps(hdr, default=_json_default, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as err:
        raise ValueError(f"header: expected JSON-serialisable values, got {err}") from err
    payload: dict[str, NDArray[Any]] = {}
    for key, value in arrays.items():
        if not isinstance(key, str) or key == HEADER_KEY:
            raise ValueError(f"arrays: expected str keys other than {HEADER_KEY!r}, got {key!r}")
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"arrays[{key!r}]: expected a numeric dtype, got {arr.dtype}")
        payload[key] = arr
    hdr = json.loads(text)  # exactly what a reader will see
    hdr[HASH_KEY] = content_hash(hdr, payload)
    text = json.dumps(hdr, allow_nan=False, sort_keys=True)
    payload[HEADER_KEY] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)

    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **payload)  # type: ignore[arg-type, unused-ignore]  # numpy-version stubs
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask)
        # so e.g. the daemon's unprivileged user can read a model installed by root
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def content_hash(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> str:
    """SHA-256 (hex) of a header (without :data:`HASH_KEY`) and arrays: key, dtype, shape and
    bytes of each array in key order, after the header's canonical JSON."""
    h = hashlib.sha256()
    body = {k: v for k, v in header.items() if k != HASH_KEY}
    h.update(json.dumps(body, allow_nan=False, sort_keys=True).encode("utf-8"))
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key])
        h.update(f"\0{key}\0{arr.dtype.str}\0{arr.shape}\0".encode())
        h.update(arr.reshape(-1).view(np.uint8).data)
    return h.hexdigest()


def load_model(
    path: str | os.PathLike[str],
    expected_format: str,
    supported_versions: Collection[int] = (FORMAT_VERSION,),
    *,
    max_bytes: int = MAX_MODEL_BYTES,
) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Read a file written by :func:`save_model`, trusting nothing in it (module docstring).

    Parameters
    ----------
    path : str or PathLike
    expected_format : str
        Required value of the header's ``"format"``.
    supported_versions : collection of int, default=(FORMAT_VERSION,)
    max_bytes : int
        Largest total size of the arrays once inflated.

    Returns
    -------
    header : dict
        With :data:`HASH_KEY` when the file has one (then checked; absent in older files).
    arrays : dict of str to ndarray
        Every member except the header, fully read into memory.

    Raises
    ------
    ModelError
        Missing/unreadable file, not a zip archive, a member that is not a numeric ``.npy``,
        more data than the budget, truncated or corrupt data, missing or non-JSON header, wrong
        format name, unsupported version, or a content hash that does not match; the message
        starts with the path and says which.
    """

    def fail(reason: str, err: BaseException | None = None) -> ModelError:
        msg = f"{os.fspath(path)}: {reason}" + (f" ({type(err).__name__}: {err})" if err else "")
        return ModelError(msg)

    try:
        file_size = os.path.getsize(path)
        zf = zipfile.ZipFile(path)
    except FileNotFoundError as err:
        raise fail("model file not found", err) from err
    except _LOAD_ERRORS as err:
        if _is_npy(path):
            raise fail("expected an .npz archive, got a single .npy array") from None
        raise fail("not a readable .npz model archive", err) from err
    budget = min(max_bytes, max(MIN_BUDGET_BYTES, MAX_INFLATION * file_size))
    try:
        with zf:
            raw = _read_members(zf, budget, fail)
    except ModelError:
        raise
    except _LOAD_ERRORS as err:
        raise fail("corrupt or truncated archive", err) from err

    if HEADER_KEY not in raw:
        raise fail(f"missing {HEADER_KEY!r} member: not a wiimocapd model")
    hbytes = raw.pop(HEADER_KEY)
    if hbytes.dtype != np.uint8 or hbytes.ndim != 1:
        raise fail(f"header: expected a 1-D uint8 array, got {hbytes.dtype} {hbytes.shape}")
    try:
        header = json.loads(hbytes.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise fail("header is not valid UTF-8 JSON", err) from err
    if not isinstance(header, dict):
        raise fail(f"header: expected a JSON object, got {type(header).__name__}")
    fmt = header.get("format")
    if fmt != expected_format:
        raise fail(f"expected format {expected_format!r}, got {fmt!r}")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or (
        version not in supported_versions
    ):
        raise fail(f"unsupported version {version!r}: expected one of {sorted(supported_versions)}")
    stored = header.get(HASH_KEY)
    if stored is not None:
        try:
            actual = content_hash(header, raw)
        except (TypeError, ValueError, RecursionError) as err:
            raise fail("header cannot be hashed", err) from err
        if stored != actual:
            raise fail(f"content hash mismatch (file says {str(stored)[:16]}..., content is "
                       f"{actual[:16]}...): the file was changed after it was written")
    return header, raw


def _is_npy(path: str | os.PathLike[str]) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(6) == b"\x93NUMPY"
    except OSError:
        return False


def _read_members(zf: zipfile.ZipFile, budget: int, fail: Any) -> dict[str, NDArray[Any]]:
    """Every member as an array: names, dtypes and sizes checked first, then read exactly."""
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise fail(f"{len(infos)} members, more than a model has ({MAX_MEMBERS})")
    seen: set[str] = set()
    plan = []
    total = 0
    for info in infos:
        name = info.filename
        if not _MEMBER_RE.fullmatch(name):
            raise fail(f"member {name[:80]!r}: expected a plain '<name>.npy' array")
        key = name[:-4]
        if key in seen:
            raise fail(f"member {name!r} appears twice")
        seen.add(key)
        if info.flag_bits & 0x1:
            raise fail(f"member {name!r} is encrypted")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise fail(f"member {name!r}: compression {info.compress_type} not supported")
        with zf.open(info) as fh:
            shape, fortran, dtype = _npy_header(fh, name, fail)
        nbytes = math.prod(shape) * dtype.itemsize
        total += nbytes
        if total > budget:
            raise fail(f"arrays inflate to more than {budget >> 20} MiB (member {name!r} "
                       f"declares {shape}), refused before reading them")
        if key == HEADER_KEY and nbytes > MAX_HEADER_BYTES:
            raise fail(f"header of {nbytes} bytes, more than {MAX_HEADER_BYTES}")
        plan.append((info, key, shape, fortran, dtype, nbytes))
    out: dict[str, NDArray[Any]] = {}
    for info, key, shape, fortran, dtype, nbytes in plan:
        with zf.open(info) as member:
            reader: Any = member  # a ZipExtFile, which has readinto
            _npy_header(reader, info.filename, fail)
            buf = bytearray(nbytes)
            view = memoryview(buf)
            got = 0
            while got < nbytes:
                n = reader.readinto(view[got:])
                if not n:
                    raise fail(f"member {info.filename!r} is truncated ({got} of {nbytes} bytes)")
                got += n
            if reader.read(1):  # also makes zipfile check the member's CRC
                raise fail(f"member {info.filename!r} holds more data than its header says")
        arr = np.frombuffer(buf, dtype=dtype)
        out[key] = arr.reshape(shape, order="F" if fortran else "C")
    return out


def _npy_header(fh: Any, name: str, fail: Any) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """Shape, order and dtype from a ``.npy`` header; only plain numeric dtypes pass."""
    from numpy.lib import format as npy

    try:
        major, _ = npy.read_magic(fh)
        if major == 1:
            shape, fortran, dtype = npy.read_array_header_1_0(fh, max_header_size=_NPY_HEADER_MAX)
        elif major in (2, 3):
            shape, fortran, dtype = npy.read_array_header_2_0(fh, max_header_size=_NPY_HEADER_MAX)
        else:
            raise ValueError(f"npy format version {major}")
    except ValueError as err:
        if "object" in str(err).lower() or "pickle" in str(err).lower():
            raise fail(f"member {name!r} holds an object (pickled) array, refused", err) from err
        raise fail(f"corrupt member {name!r}: not a readable .npy array", err) from err
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None or \
            dtype.kind not in "biuf":
        raise fail(f"array {name[:-4]!r}: expected a numeric dtype, got {dtype}")
    if not all(isinstance(d, int) and 0 <= d < 1 << 40 for d in shape) or len(shape) > 32:
        raise fail(f"member {name!r}: unusable shape {shape}")
    return tuple(shape), bool(fortran), dtype


def estimator_format(cls: type) -> str:
    """Return the format name written for an estimator class, e.g. ``"wiimocapd.GaussianRBF"``."""
    return f"wiimocapd.{cls.__name__}"


def save_estimator(
    path: str | os.PathLike[str], est: _Persistable, extra_header: Mapping[str, Any] | None = None
) -> None:
    """Save one fitted estimator: ``to_arrays()`` as arrays, ``get_params()`` in the header.

    Parameters
    ----------
    path : str or PathLike
    est : estimator with ``to_arrays`` and ``get_params``
    extra_header : mapping, optional
        Further JSON-serialisable header entries (e.g. the feature layout).
    """
    header: dict[str, Any] = dict(extra_header or {})
    header.update(format=estimator_format(type(est)), version=FORMAT_VERSION,
                  params=est.get_params())
    save_model(path, est.to_arrays(), header)


def load_estimator(path: str | os.PathLike[str], cls: type[_P]) -> _P:
    """Load an estimator saved by :func:`save_estimator`, checking it is a ``cls``.

    Raises
    ------
    ModelError
        Any problem with the file (see :func:`load_model`) or with the state it holds.
    """
    header, arrays = load_model(path, estimator_format(cls))
    params = header.get("params")
    if not isinstance(params, dict):
        raise ModelError(f"{os.fspath(path)}: header: expected a 'params' object")
    try:
        return cls.from_arrays(arrays, params)
    except ModelError as err:
        raise ModelError(f"{os.fspath(path)}: {err}") from err
