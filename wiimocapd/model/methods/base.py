"""The interface every pose method implements, and the registry that names them.

A method maps standardised sensor windows ``W`` of shape (n, n_lags, d) (d = 3 x sensors used,
lag 0 first; unavailable sensors are 0, i.e. their training mean) and an availability mask
(n, n_sensors) to (n, 4J) pose vectors aligned to the per-joint reference (see
:mod:`wiimocapd.model.features`). Smoothing, renormalisation and persistence of the whole model
live in :mod:`wiimocapd.model.runtime`; here each method has ``fit``, ``predict``, ``to_arrays``
and ``from_arrays``. ``predict`` on one row is the live path and must give what ``predict`` on
many rows gives (up to float rounding), so the stream equals the batch prediction.

Methods follow the estimator contract of the building blocks (scikit-learn's): ``__init__``
takes every hyperparameter as an explicit keyword (``random_state`` among them) and stores it
unchanged, ``get_params``/``set_params`` read and change them, ``fit`` learns attributes ending
in ``_`` and returns the method. A new method is one module with one class decorated with
:func:`register_method`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError
from wiimocapd.layout import SensorLayout
from wiimocapd.model._base import BaseEstimator

Progress = Callable[[int, int, str], None]
_M = TypeVar("_M", bound="PoseMethod")

__all__ = ["METHODS", "PoseMethod", "Progress", "register_method"]


class PoseMethod(BaseEstimator):
    """Common interface; subclasses set ``name`` and the cutoffs and implement four methods."""

    name: ClassVar[str] = ""
    #: default low-pass cutoff of the runtime smoothing for this method (0 = none)
    default_cutoff_hz: ClassVar[float] = 6.0
    #: the live (causal) filter's default cutoff; None: the same as ``default_cutoff_hz``
    default_causal_cutoff_hz: ClassVar[float | None] = None
    #: how many frames past its newest input the method learns to predict (train_model's
    #: ``lead_frames``): the delay of the live filter and the link, paid for in training
    default_lead_frames: ClassVar[int] = 0
    #: whether ``fit`` takes per-row sampling weights (train_model's ``balance``)
    takes_sample_weight: ClassVar[bool] = False
    #: blend weights of the last predict call, for ``StreamStep.blend`` (None: no blending)
    last_blend: list[tuple[int, float]] | None = None

    random_state: int | None

    @property
    def window_lags(self) -> tuple[int, ...]:
        """The lags (frames back) of the window entries the method reads."""
        return (0,)

    @property
    def window_pool(self) -> str:
        """How the window's entries combine past frames (``features.lag_weights``)."""
        return "point"

    @classmethod
    def from_params(cls: type[_M], params: Mapping[str, Any]) -> _M:
        """The method with ``params``; ValueError names any that it does not have."""
        known = cls._param_names()
        unknown = set(params) - set(known)
        if unknown:
            raise ValueError(f"{cls.name}: unknown parameters {sorted(unknown)}; "
                             f"known: {sorted(known)}")
        return cls(**dict(params))

    def set_params(self: _M, **params: Any) -> _M:
        """Change hyperparameters (the fitted state is kept; see ``refold`` where it applies)."""
        known = self._param_names()
        unknown = set(params) - set(known)
        if unknown:
            raise ValueError(f"{self.name}: unknown parameters {sorted(unknown)}; "
                             f"known: {sorted(known)}")
        for key, value in params.items():
            setattr(self, key, value)
        return self

    def _rng(self) -> np.random.Generator:
        return np.random.default_rng(self.random_state)

    def fit(self: _M, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> _M:
        """Learn from windows ``W``, pose vectors ``Y`` and each row's clip. ``layout``: the
        sensors of the columns (their slots and kinds); ``input_scaler``: the (mean, sd) per
        raw feature behind the standardised windows, for methods that augment in physical
        units; ``sample_weight`` (per row) only for methods with ``takes_sample_weight``."""
        raise NotImplementedError

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Return pose vectors (n, T) and a cluster id per row (-1 when not applicable)."""
        raise NotImplementedError

    def predict_one(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                    ) -> tuple[NDArray[np.float64], int]:
        """One frame, the live path: window (n_lags, 3 * n_sensors) -> (pose vector, cluster)."""
        V, cl = self.predict(W[None], avail[None])
        return V[0], int(cl[0])

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        raise NotImplementedError

    @classmethod
    def from_arrays(cls: type[_M], arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> _M:
        raise NotImplementedError


METHODS: dict[str, type[PoseMethod]] = {}
"""Every registered method by name (the model file's ``method``, ``train --method``)."""


def register_method(cls: type[_M]) -> type[_M]:
    """Class decorator: make a method known by its ``name``."""
    if not cls.name or cls.name in METHODS:
        raise ValueError(f"pose method name {cls.name!r} is empty or taken")
    METHODS[cls.name] = cls
    return cls


def need_arrays(arrays: Mapping[str, NDArray[Any]], owner: str, *keys: str) -> list[NDArray[Any]]:
    """The named arrays of a model file, ModelError for a missing one."""
    out = []
    for k in keys:
        if k not in arrays:
            raise ModelError(f"{owner}: missing array {k!r}")
        out.append(np.asarray(arrays[k]))
    return out


def availability_groups(avail: NDArray[np.bool_]
                        ) -> list[tuple[tuple[bool, ...], NDArray[np.intp]]]:
    """Rows grouped by availability pattern (the all-available group first when present)."""
    if avail.all():
        return [(tuple([True] * avail.shape[1]), np.arange(avail.shape[0]))]
    keys, inv = np.unique(avail, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    return [(tuple(bool(v) for v in keys[g]), np.nonzero(inv == g)[0]) for g in range(len(keys))]
