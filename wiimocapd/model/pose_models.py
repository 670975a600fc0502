"""Pose models: sensor window -> hemisphere-aligned pose vector (pure numpy/scipy, no I/O).

Every method sees standardised sensor windows ``W`` of shape (n, n_lags, d) (d = 3 x sensors
used, lag 0 first; unavailable sensors are 0, i.e. their training mean) and an availability
mask (n, n_sensors), and predicts (n, 4J) pose vectors aligned to the per-joint reference (see
:mod:`wiimocapd.model.features`). Smoothing, renormalisation and persistence of the whole model
live in :mod:`wiimocapd.model.runtime`; here each method has ``fit``, ``predict``, ``to_arrays``
and ``from_arrays``. ``predict`` on one row is the live path and must give what ``predict`` on
many rows gives (up to float rounding), so the stream equals the batch prediction.

Methods
-------
``mean``     the mean training pose (a floor every method must beat).
``ridge``    global linear ridge regression from the current frame to the pose vector.
``knn``      plain k-nearest-neighbour average in standardised sensor space (cKDTree).
``xie2008``  the paper: MDL Gaussian mixture on poses (Bouman's gmcluster, diagonal), per-cluster
             PCA 99 %, per-cluster Gaussian RBF with dynamic sigma from sensors to PCA coefficients,
             nearest cluster mean in sensor space.
``limbnet``  the default: an ensemble of small MLPs on a 0.5 s causal sensor window with an
             availability mask, trained with sensor dropout and input noise.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from wiimocapd.errors import ModelError
from wiimocapd.model.gmm import MDLGaussianMixture
from wiimocapd.model.pca import PCA
from wiimocapd.model.rbf import GaussianRBF

Progress = Callable[[int, int, str], None]

__all__ = ["METHODS", "PoseMethod", "MeanPose", "RidgePose", "KNNPose", "Xie2008", "LimbNet",
           "DEFAULT_METHOD"]

DEFAULT_METHOD = "limbnet"


def _col_mask(avail: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """(n, s) sensor availability -> (n, 3s) column availability."""
    return np.repeat(np.asarray(avail, dtype=bool), 3, axis=1)


def _groups(avail: NDArray[np.bool_]) -> list[tuple[tuple[bool, ...], NDArray[np.intp]]]:
    """Rows grouped by availability pattern (the all-available group first when present)."""
    if avail.all():
        return [(tuple([True] * avail.shape[1]), np.arange(avail.shape[0]))]
    keys, inv = np.unique(avail, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    return [(tuple(bool(v) for v in keys[g]), np.nonzero(inv == g)[0]) for g in range(len(keys))]


class PoseMethod:
    """Common interface; subclasses set ``name``, ``lags`` and implement the four methods."""

    name: ClassVar[str] = ""
    lags: tuple[int, ...] = (0,)

    def __init__(self, **params: Any) -> None:
        unknown = set(params) - set(self.defaults())
        if unknown:
            raise ValueError(f"{self.name}: unknown parameters {sorted(unknown)}; "
                             f"known: {sorted(self.defaults())}")
        self.params = {**self.defaults(), **params}

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        return {}

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            rng: np.random.Generator, progress: Progress | None = None) -> PoseMethod:
        raise NotImplementedError

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Return pose vectors (n, T) and a cluster id per row (-1 when not applicable)."""
        raise NotImplementedError

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        raise NotImplementedError

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any],
                    n_sensors: int) -> PoseMethod:
        raise NotImplementedError


def _need(arrays: dict[str, NDArray[Any]], owner: str, *keys: str) -> list[NDArray[Any]]:
    out = []
    for k in keys:
        if k not in arrays:
            raise ModelError(f"{owner}: missing array {k!r}")
        out.append(np.asarray(arrays[k]))
    return out


# ---------------------------------------------------------------------------------------------


class MeanPose(PoseMethod):
    """The mean training pose vector (renormalised by the runtime): ignores the sensors."""

    name = "mean"

    def fit(self, W, Y, clip, rng, progress=None):  # type: ignore[no-untyped-def]
        self.mean_ = Y.mean(axis=0)
        return self

    def predict(self, W, avail):  # type: ignore[no-untyped-def]
        n = W.shape[0]
        return np.broadcast_to(self.mean_, (n, self.mean_.shape[0])).copy(), np.full(n, -1)

    def to_arrays(self):  # type: ignore[no-untyped-def]
        return {"mean": self.mean_}

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        (m,) = _need(arrays, cls.name, "mean")
        est = cls(**params)
        est.mean_ = m.astype(np.float64).reshape(-1)
        return est


class RidgePose(PoseMethod):
    """Global linear ridge Y = b + Z A on the current standardised frame.

    The normal equations (Gram matrix of [Z, 1] and its cross-product with Y) are kept, so the
    solution for any subset of available sensors is the exact ridge fit on those columns,
    solved once per subset and cached. The penalty is ``alpha x n_samples`` on the slopes.
    """

    name = "ridge"

    @classmethod
    def defaults(cls):  # type: ignore[no-untyped-def]
        return {"alpha": 1e-3}

    def fit(self, W, Y, clip, rng, progress=None):  # type: ignore[no-untyped-def]
        Z = W[:, 0]
        A = np.c_[Z, np.ones(len(Z))]
        self.gram_ = A.T @ A
        self.xty_ = A.T @ Y
        self.n_ = float(len(Z))
        self._cache: dict[tuple[bool, ...], NDArray[np.float64]] = {}
        return self

    def _coef(self, key: tuple[bool, ...]) -> NDArray[np.float64]:
        c = self._cache.get(key)
        if c is None:
            cols = np.r_[np.nonzero(np.repeat(key, 3))[0], self.gram_.shape[0] - 1]
            G = self.gram_[np.ix_(cols, cols)].copy()
            G[np.arange(len(cols) - 1), np.arange(len(cols) - 1)] += self.params["alpha"] * self.n_
            sol = np.linalg.solve(G, self.xty_[cols])
            c = np.zeros((self.gram_.shape[0], self.xty_.shape[1]))
            c[cols] = sol
            self._cache[key] = c
        return c

    def predict(self, W, avail):  # type: ignore[no-untyped-def]
        Z = W[:, 0]
        out = np.empty((Z.shape[0], self.xty_.shape[1]))
        for key, rows in _groups(avail):
            c = self._coef(key)
            out[rows] = Z[rows] @ c[:-1] + c[-1]
        return out, np.full(Z.shape[0], -1)

    def to_arrays(self):  # type: ignore[no-untyped-def]
        return {"gram": self.gram_, "xty": self.xty_, "n": np.asarray(self.n_)}

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        g, x, n = _need(arrays, cls.name, "gram", "xty", "n")
        if g.shape != (3 * n_sensors + 1, 3 * n_sensors + 1) or x.shape[0] != g.shape[0]:
            raise ModelError(f"ridge: arrays do not fit {n_sensors} sensors")
        est = cls(**params)
        est.gram_, est.xty_, est.n_ = g.astype(np.float64), x.astype(np.float64), float(n)
        est._cache = {}
        return est


class _KNNTable:
    """cKDTree lookups over the training frames, one tree per (column weights) key, cached."""

    def __init__(self, X: NDArray[np.float64], Y: NDArray[np.float64], k: int) -> None:
        self.X, self.Y, self.k = X, Y, min(int(k), len(X))
        self._trees: dict[Any, tuple[cKDTree, NDArray[np.float64]]] = {}

    def tree(self, key: Any, weights: NDArray[np.float64]) -> tuple[cKDTree, NDArray[np.float64]]:
        t = self._trees.get(key)
        if t is None:
            cols = np.nonzero(weights > 0)[0]
            w = weights[cols]
            t = (cKDTree(self.X[:, cols] * w), cols, w)  # type: ignore[assignment]
            self._trees[key] = t  # type: ignore[assignment]
        return t

    def query(self, Z: NDArray[np.float64], key: Any, weights: NDArray[np.float64],
              Y: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        tree, cols, w = self.tree(key, weights)  # type: ignore[misc]
        dist, idx = tree.query(Z[:, cols] * w, k=self.k)
        dist = np.asarray(dist).reshape(len(Z), self.k)
        idx = np.asarray(idx).reshape(len(Z), self.k)
        inv = 1.0 / np.maximum(dist, 1e-6)
        inv /= inv.sum(axis=1, keepdims=True)
        T = self.Y if Y is None else Y
        return np.einsum("nk,nkt->nt", inv, T[idx])


class KNNPose(PoseMethod):
    """Plain kNN: inverse-distance average of the k nearest training frames' pose vectors in
    standardised sensor space; with missing sensors the search uses the available columns only
    (one cKDTree per availability pattern, built on first use)."""

    name = "knn"

    @classmethod
    def defaults(cls):  # type: ignore[no-untyped-def]
        return {"k": 8}

    def fit(self, W, Y, clip, rng, progress=None):  # type: ignore[no-untyped-def]
        # float32 storage (half the file); rounded here so save -> load predicts identically
        self.X_ = np.ascontiguousarray(W[:, 0], dtype=np.float32).astype(np.float64)
        self.Y_ = np.ascontiguousarray(Y, dtype=np.float32).astype(np.float64)
        self._table = _KNNTable(self.X_, self.Y_, self.params["k"])
        return self

    def predict(self, W, avail):  # type: ignore[no-untyped-def]
        Z = W[:, 0]
        out = np.empty((Z.shape[0], self.Y_.shape[1]))
        for key, rows in _groups(avail):
            out[rows] = self._table.query(Z[rows], key, np.repeat(np.asarray(key, float), 3))
        return out, np.full(Z.shape[0], -1)

    def to_arrays(self):  # type: ignore[no-untyped-def]
        return {"X": self.X_.astype(np.float32), "Y": self.Y_.astype(np.float32)}

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        X, Y = _need(arrays, cls.name, "X", "Y")
        if X.ndim != 2 or X.shape[1] != 3 * n_sensors or Y.ndim != 2 or len(Y) != len(X):
            raise ModelError(f"knn: arrays do not fit {n_sensors} sensors")
        est = cls(**params)
        est.X_, est.Y_ = X.astype(np.float64), Y.astype(np.float64)
        est._table = _KNNTable(est.X_, est.Y_, est.params["k"])
        return est


for _cls in (MeanPose, RidgePose, KNNPose):
    _cls.default_cutoff_hz = 6.0  # type: ignore[attr-defined]
MeanPose.default_cutoff_hz = 0.0  # type: ignore[attr-defined]

METHODS: dict[str, type[PoseMethod]] = {"mean": MeanPose, "ridge": RidgePose, "knn": KNNPose}
