"""Model persistence without pickle: one compressed ``.npz`` of numeric arrays plus a JSON header.

scikit-learn's persistence guide warns that pickle/joblib "loading can execute arbitrary code", so
models are stored as plain arrays (loaded with ``allow_pickle=False``) and a JSON header
(format name, version, hyperparameters). This is the only module in ``wiimocapd.model`` doing I/O.
"""

from __future__ import annotations

import json
import os
import pickle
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
    hdr = dict(header)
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


def load_model(
    path: str | os.PathLike[str],
    expected_format: str,
    supported_versions: Collection[int] = (FORMAT_VERSION,),
) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Read a file written by :func:`save_model`, trusting nothing in it.

    Parameters
    ----------
    path : str or PathLike
    expected_format : str
        Required value of the header's ``"format"``.
    supported_versions : collection of int, default=(FORMAT_VERSION,)

    Returns
    -------
    header : dict
    arrays : dict of str to ndarray
        Every member except the header, fully read into memory.

    Raises
    ------
    ModelError
        Missing/unreadable file, not a zip archive, truncated or corrupt data, missing or
        non-JSON header, wrong format name, unsupported version, or a non-numeric (object)
        array; the message starts with the path and says which.
    """

    def fail(reason: str, err: BaseException | None = None) -> ModelError:
        msg = f"{os.fspath(path)}: {reason}" + (f" ({type(err).__name__}: {err})" if err else "")
        return ModelError(msg)

    raw: dict[str, NDArray[Any]] = {}
    try:
        loaded = np.load(path, allow_pickle=False)
    except FileNotFoundError as err:
        raise fail("model file not found", err) from err
    except _LOAD_ERRORS as err:
        raise fail("not a readable .npz model archive", err) from err
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise fail(f"expected an .npz archive, got a single {type(loaded).__name__}")
    try:
        with loaded:
            for key in loaded.files:
                raw[key] = loaded[key]
    except ValueError as err:
        if "pickle" in str(err).lower() or "object" in str(err).lower():
            raise fail("archive holds an object (pickled) array, refused", err) from err
        raise fail("corrupt or truncated archive", err) from err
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
    for key, arr in raw.items():
        if arr.dtype.hasobject or arr.dtype.kind not in "biuf":
            raise fail(f"array {key!r}: expected a numeric dtype, got {arr.dtype}")
    return header, raw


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
