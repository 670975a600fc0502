"""The baselines every method must beat: the mean pose, global ridge regression, plain kNN."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from wiimocapd.errors import ModelError
from wiimocapd.layout import SensorLayout
from wiimocapd.model.methods.base import (
    PoseMethod,
    Progress,
    availability_groups,
    need_arrays,
    register_method,
)

__all__ = ["KNNPose", "MeanPose", "RidgePose"]


@register_method
class MeanPose(PoseMethod):
    """The mean training pose vector (renormalised by the runtime): ignores the sensors."""

    name = "mean"
    default_cutoff_hz: ClassVar[float] = 0.0

    def __init__(self, random_state: int | None = None) -> None:
        self.random_state = random_state

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> MeanPose:
        self.mean_ = Y.mean(axis=0)
        return self

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        n = W.shape[0]
        return np.broadcast_to(self.mean_, (n, self.mean_.shape[0])).copy(), np.full(n, -1)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {"mean": self.mean_}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> MeanPose:
        (m,) = need_arrays(arrays, cls.name, "mean")
        est = cls.from_params(params)
        est.mean_ = m.astype(np.float64).reshape(-1)
        return est


@register_method
class RidgePose(PoseMethod):
    """Global linear ridge Y = b + Z A on the current standardised frame.

    The normal equations (Gram matrix of [Z, 1] and its cross-product with Y) are kept, so the
    solution for any subset of available sensors is the exact ridge fit on those columns,
    solved once per subset and cached. The penalty is ``alpha x n_samples`` on the slopes.
    """

    name = "ridge"
    default_cutoff_hz: ClassVar[float] = 6.0

    def __init__(self, alpha: float = 1e-3, random_state: int | None = None) -> None:
        self.alpha = alpha
        self.random_state = random_state

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> RidgePose:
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
            G[np.arange(len(cols) - 1), np.arange(len(cols) - 1)] += self.alpha * self.n_
            sol = np.linalg.solve(G, self.xty_[cols])
            c = np.zeros((self.gram_.shape[0], self.xty_.shape[1]))
            c[cols] = sol
            self._cache[key] = c
        return c

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        Z = W[:, 0]
        out = np.empty((Z.shape[0], self.xty_.shape[1]))
        for key, rows in availability_groups(avail):
            c = self._coef(key)
            out[rows] = Z[rows] @ c[:-1] + c[-1]
        return out, np.full(Z.shape[0], -1)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {"gram": self.gram_, "xty": self.xty_, "n": np.asarray(self.n_)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> RidgePose:
        g, x, n = need_arrays(arrays, cls.name, "gram", "xty", "n")
        if g.shape != (3 * n_sensors + 1, 3 * n_sensors + 1) or x.shape[0] != g.shape[0]:
            raise ModelError(f"ridge: arrays do not fit {n_sensors} sensors")
        est = cls.from_params(params)
        est.gram_, est.xty_, est.n_ = g.astype(np.float64), x.astype(np.float64), float(n)
        est._cache = {}
        return est


class _KNNTable:
    """cKDTree lookups over the training frames, one tree per (column weights) key, cached."""

    def __init__(self, X: NDArray[np.float64], Y: NDArray[np.float64], k: int) -> None:
        self.X, self.Y, self.k = X, Y, min(int(k), len(X))
        self._trees: dict[Any, tuple[cKDTree, NDArray[np.intp], NDArray[np.float64]]] = {}

    def tree(self, key: Any, weights: NDArray[np.float64]
             ) -> tuple[cKDTree, NDArray[np.intp], NDArray[np.float64]]:
        t = self._trees.get(key)
        if t is None:
            cols = np.nonzero(weights > 0)[0]
            w = weights[cols]
            t = (cKDTree(self.X[:, cols] * w), cols, w)
            self._trees[key] = t
        return t

    def query(self, Z: NDArray[np.float64], key: Any, weights: NDArray[np.float64],
              Y: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        tree, cols, w = self.tree(key, weights)
        dist, idx = tree.query(Z[:, cols] * w, k=self.k)
        dist = np.asarray(dist).reshape(len(Z), self.k)
        idx = np.asarray(idx).reshape(len(Z), self.k)
        inv = 1.0 / np.maximum(dist, 1e-6)
        inv /= inv.sum(axis=1, keepdims=True)
        T = self.Y if Y is None else Y
        return np.einsum("nk,nkt->nt", inv, T[idx])


@register_method
class KNNPose(PoseMethod):
    """Plain kNN: inverse-distance average of the k nearest training frames' pose vectors in
    standardised sensor space; with missing sensors the search uses the available columns only
    (one cKDTree per availability pattern, built on first use)."""

    name = "knn"
    default_cutoff_hz: ClassVar[float] = 6.0

    def __init__(self, k: int = 8, random_state: int | None = None) -> None:
        self.k = k
        self.random_state = random_state

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> KNNPose:
        # float32 storage (half the file); rounded here so save -> load predicts identically
        self.X_ = np.ascontiguousarray(W[:, 0], dtype=np.float32).astype(np.float64)
        self.Y_ = np.ascontiguousarray(Y, dtype=np.float32).astype(np.float64)
        self._table = _KNNTable(self.X_, self.Y_, self.k)
        return self

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        Z = W[:, 0]
        out = np.empty((Z.shape[0], self.Y_.shape[1]))
        for key, rows in availability_groups(avail):
            out[rows] = self._table.query(Z[rows], key, np.repeat(np.asarray(key, float), 3))
        return out, np.full(Z.shape[0], -1)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {"X": self.X_.astype(np.float32), "Y": self.Y_.astype(np.float32)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> KNNPose:
        X, Y = need_arrays(arrays, cls.name, "X", "Y")
        if X.ndim != 2 or X.shape[1] != 3 * n_sensors or Y.ndim != 2 or len(Y) != len(X):
            raise ModelError(f"knn: arrays do not fit {n_sensors} sensors")
        est = cls.from_params(params)
        est.X_, est.Y_ = X.astype(np.float64), Y.astype(np.float64)
        est._table = _KNNTable(est.X_, est.Y_, est.k)
        return est
