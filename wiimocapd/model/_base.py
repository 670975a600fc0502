"""Shared estimator plumbing: the sklearn-style contract, input checks, persisted-state checks."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wiimocapd.errors import ModelError, NotFittedError

_E = TypeVar("_E")

__all__ = [
    "BaseEstimator",
    "dims_consistent",
    "new_from_params",
    "check_2d",
    "check_frames",
    "check_is_fitted",
    "check_xy",
    "require_arrays",
]


class BaseEstimator:
    """Mixin giving ``get_params`` and ``repr`` from the ``__init__`` signature, as sklearn does."""

    @classmethod
    def _param_names(cls) -> list[str]:
        """Return the ``__init__`` keyword names, which are exactly the hyperparameters."""
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values() if p.name != "self"]

    def get_params(self) -> dict[str, Any]:
        """Return the hyperparameters exactly as given to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"


def _as_float(X: ArrayLike, name: str) -> NDArray[np.float64]:
    """Convert to a float64 array or raise ValueError naming the argument."""
    try:
        arr = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name}: expected a numeric array, got {type(X).__name__} ({err})"
        raise ValueError(msg) from err
    return arr


def _check_finite(arr: NDArray[np.float64], name: str) -> None:
    """Reject NaN/inf: every estimator here would silently propagate them."""
    if not np.isfinite(arr).all():
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: expected finite values, got {bad} NaN/inf entries")


def check_2d(
    X: ArrayLike, name: str = "X", *, n_features: int | None = None, min_samples: int = 1
) -> NDArray[np.float64]:
    """Validate a training matrix.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
    name : str
        Argument name used in error messages.
    n_features : int, optional
        Required number of columns.
    min_samples : int
        Minimum number of rows.

    Returns
    -------
    X : ndarray of shape (n_samples, n_features), float64
    """
    arr = _as_float(X, name)
    if arr.ndim != 2:
        raise ValueError(
            f"{name}: expected a 2-D array of shape (n_samples, n_features), got shape {arr.shape}"
        )
    if arr.shape[0] < min_samples:
        raise ValueError(f"{name}: expected at least {min_samples} rows, got {arr.shape[0]}")
    if arr.shape[1] < 1:
        raise ValueError(f"{name}: expected at least 1 column, got {arr.shape[1]}")
    if n_features is not None and arr.shape[1] != n_features:
        raise ValueError(f"{name}: expected {n_features} features, got {arr.shape[1]}")
    _check_finite(arr, name)
    return arr


def check_frames(
    X: ArrayLike, n_features: int, name: str = "X"
) -> tuple[NDArray[np.float64], bool]:
    """Validate prediction input: ``(n_frames, n_features)`` or one frame ``(n_features,)``.

    Returns
    -------
    X : ndarray of shape (n_frames, n_features)
    single : bool
        True when a 1-D frame was given, so the caller returns a 1-D result.
    """
    arr = _as_float(X, name)
    if arr.ndim == 1:
        if arr.shape[0] != n_features:
            raise ValueError(
                f"{name}: expected a frame of {n_features} features, got {arr.shape[0]}"
            )
        _check_finite(arr, name)
        return arr[None, :], True
    if arr.ndim != 2:
        raise ValueError(
            f"{name}: expected shape (n_frames, {n_features}) or ({n_features},), got {arr.shape}"
        )
    if arr.shape[1] != n_features:
        raise ValueError(f"{name}: expected {n_features} features, got {arr.shape[1]}")
    _check_finite(arr, name)
    return arr, False


def check_xy(
    X: ArrayLike, Y: ArrayLike, *, min_samples: int = 1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate a regression pair; Y must be 2-D so output shapes never depend on input rank.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
    Y : array-like of shape (n_samples, n_targets)

    Returns
    -------
    X, Y : ndarrays, float64
    """
    Xa = check_2d(X, "X", min_samples=min_samples)
    Ya = _as_float(Y, "Y")
    if Ya.ndim != 2:
        raise ValueError(
            f"Y: expected a 2-D array of shape (n_samples, n_targets), got shape {Ya.shape}"
            + ("; use Y.reshape(-1, 1) for one target" if Ya.ndim == 1 else "")
        )
    if Ya.shape[0] != Xa.shape[0]:
        raise ValueError(f"Y: expected {Xa.shape[0]} rows (as X), got {Ya.shape[0]}")
    if Ya.shape[1] < 1:
        raise ValueError(f"Y: expected at least 1 target column, got {Ya.shape[1]}")
    _check_finite(Ya, "Y")
    return Xa, Ya


def check_is_fitted(est: object, attr: str) -> None:
    """Raise NotFittedError unless ``fit`` has set ``attr``."""
    if attr not in vars(est):
        raise NotFittedError(f"{type(est).__name__} is not fitted yet; call fit() first")


def require_arrays(
    arrays: Mapping[str, NDArray[Any]], shapes: Mapping[str, tuple[int | None, ...]], owner: str
) -> dict[str, NDArray[Any]]:
    """Check persisted state for missing keys, wrong rank or non-numeric dtype; raise ModelError.

    ``shapes`` maps a key to its expected shape, ``None`` meaning "any length" for that axis.
    Cross-array consistency is checked by the caller.
    """
    out: dict[str, NDArray[Any]] = {}
    for key, shape in shapes.items():
        if key not in arrays:
            raise ModelError(f"{owner}: missing array {key!r}")
        arr = np.asarray(arrays[key])
        if arr.dtype.hasobject or arr.dtype.kind not in "biuf":
            raise ModelError(f"{owner}: array {key!r}: expected a numeric dtype, got {arr.dtype}")
        if arr.ndim != len(shape) or any(
            want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
        ):
            raise ModelError(f"{owner}: array {key!r}: expected shape {shape}, got {arr.shape}")
        out[key] = arr
    return out


def dims_consistent(owner: str, **dims: tuple[object, object]) -> None:
    """Raise ModelError when two persisted arrays disagree on a shared dimension."""
    for name, (a, b) in dims.items():
        if a != b:
            raise ModelError(f"{owner}: inconsistent {name}: {a} vs {b}")


def new_from_params(cls: type[_E], params: Mapping[str, Any]) -> _E:
    """Construct ``cls(**params)`` for a loaded model; unknown or missing keys raise ModelError."""
    try:
        return cls(**dict(params))
    except TypeError as err:
        raise ModelError(f"{cls.__name__}: hyperparameters do not match the class: {err}") from err
