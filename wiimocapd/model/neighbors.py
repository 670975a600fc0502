"""k-nearest-neighbour regression: the lazy-learning baseline (Chai & Hodgins 2005, Tautges 2011)
that has no cluster boundaries, so it is also a cross-check for the clustered RBF model."""

from __future__ import annotations

from typing import Any, Literal, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from wiimocapd.errors import ModelError
from wiimocapd.model._base import (
    BaseEstimator,
    check_frames,
    check_is_fitted,
    check_xy,
    dims_consistent,
    new_from_params,
    require_arrays,
)

__all__ = ["KNNRegressor"]

_WEIGHTS = ("distance", "uniform")


class KNNRegressor(BaseEstimator):
    """Predict the (weighted) average target of the k nearest training rows (cKDTree search).

    The average is plain arithmetic on the target columns: for quaternion targets the caller
    aligns hemispheres beforehand and renormalises afterwards.

    Parameters
    ----------
    k : int, default=8
        Number of neighbours; clipped to the number of training rows (``n_neighbors_``).
    weights : {"distance", "uniform"}, default="distance"
        "distance" weights each neighbour by 1/d; if the query coincides with training rows
        (d = 0) only those rows are averaged. "uniform" averages the k targets equally.
    feature_weights : array-like of shape (n_features,) or None, default=None
        Non-negative per-feature multipliers applied to the coordinates before the Euclidean
        distance, i.e. d(x, y) = ‖w ⊙ (x - y)‖ (e.g. to balance Wiimote and Nunchuk channels).

    Attributes
    ----------
    X_fit_ : ndarray of shape (n_samples, n_features)
        Training inputs (unscaled).
    Y_fit_ : ndarray of shape (n_samples, n_targets)
    feature_scale_ : ndarray of shape (n_features,)
        The multipliers actually applied (ones without ``feature_weights``).
    n_neighbors_ : int
    n_features_in_ : int
    n_targets_ : int
    """

    def __init__(
        self,
        k: int = 8,
        weights: Literal["distance", "uniform"] = "distance",
        feature_weights: ArrayLike | None = None,
    ) -> None:
        self.k = k
        self.weights = weights
        self.feature_weights = feature_weights

    def _validate_params(self, n_features: int) -> NDArray[np.float64]:
        """Check hyperparameters at fit time; return the feature scale vector."""
        k = self.k
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k: expected a positive int, got {k!r}")
        if self.weights not in _WEIGHTS:
            raise ValueError(f"weights: expected one of {_WEIGHTS}, got {self.weights!r}")
        if self.feature_weights is None:
            return np.ones(n_features)
        fw = np.asarray(self.feature_weights, dtype=np.float64)
        if fw.shape != (n_features,):
            raise ValueError(f"feature_weights: expected shape ({n_features},), got {fw.shape}")
        if not (np.isfinite(fw).all() and (fw >= 0).all()):
            raise ValueError("feature_weights: expected finite non-negative values")
        return fw

    def fit(self, X: ArrayLike, Y: ArrayLike) -> Self:
        """Store the training set and build the KD-tree on the scaled inputs.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        Y : array-like of shape (n_samples, n_targets)

        Returns
        -------
        self
        """
        Xa, Ya = check_xy(X, Y)
        scale = self._validate_params(Xa.shape[1])
        self._store(Xa, Ya, scale, min(int(self.k), Xa.shape[0]))
        return self

    def _store(self, X: NDArray[np.float64], Y: NDArray[np.float64],
               scale: NDArray[np.float64], n_neighbors: int) -> None:
        """Set the fitted state and the tree (shared by fit and from_arrays)."""
        self.X_fit_ = X
        self.Y_fit_ = Y
        self.feature_scale_ = scale
        self.n_neighbors_ = n_neighbors
        self.n_features_in_ = X.shape[1]
        self.n_targets_ = Y.shape[1]
        self._tree = cKDTree(X * scale)

    def predict_with_neighbours(
        self, X: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.float64]]:
        """Predict and also return which training rows were used and how far they are.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_features,)

        Returns
        -------
        Y : ndarray of shape (n_frames, n_targets) or (n_targets,)
        indices : ndarray of shape (n_frames, n_neighbors) or (n_neighbors,)
            Training-row indices, nearest first.
        distances : ndarray of shape (n_frames, n_neighbors) or (n_neighbors,)
            Distances in the scaled feature space.
        """
        check_is_fitted(self, "Y_fit_")
        Xa, single = check_frames(X, self.n_features_in_)
        k = self.n_neighbors_
        dist, idx = self._tree.query(Xa * self.feature_scale_, k=k)
        dist = np.asarray(dist, dtype=np.float64).reshape(Xa.shape[0], k)
        idx = np.asarray(idx, dtype=np.intp).reshape(Xa.shape[0], k)
        if self.weights == "uniform":
            w = np.full(dist.shape, 1.0 / k)
        else:
            exact = dist == 0.0
            hit = exact.any(axis=1, keepdims=True)
            with np.errstate(divide="ignore"):
                inv = np.where(hit, exact.astype(np.float64), 1.0 / dist)
            w = inv / inv.sum(axis=1, keepdims=True)
        Y = np.einsum("nk,nkt->nt", w, self.Y_fit_[idx])
        if single:
            return Y[0], idx[0], dist[0]
        return Y, idx, dist

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Return the weighted neighbour average of the targets.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_features,)

        Returns
        -------
        Y : ndarray of shape (n_frames, n_targets) or (n_targets,)
        """
        return self.predict_with_neighbours(X)[0]

    # -- persistence ----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Return the learned state (the training set and feature scale) as plain arrays."""
        check_is_fitted(self, "Y_fit_")
        return {
            "X_fit": self.X_fit_,
            "Y_fit": self.Y_fit_,
            "feature_scale": self.feature_scale_,
            "n_neighbors": np.asarray(self.n_neighbors_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any]) -> Self:
        """Rebuild a fitted regressor (and its tree) from :meth:`to_arrays` and :meth:`get_params`.

        Raises
        ------
        ModelError
            If an array is missing, non-numeric or inconsistent with the others.
        """
        owner = cls.__name__
        a = require_arrays(
            arrays,
            {"X_fit": (None, None), "Y_fit": (None, None), "feature_scale": (None,),
             "n_neighbors": ()},
            owner,
        )
        n, d = a["X_fit"].shape
        k = int(a["n_neighbors"])
        dims_consistent(owner, n_samples=(a["Y_fit"].shape[0], n),
                        n_features=(a["feature_scale"].shape[0], d))
        if not 1 <= k <= n or d < 1 or a["Y_fit"].shape[1] < 1:
            raise ModelError(f"{owner}: expected 1 <= n_neighbors <= {n}, got {k}")
        est = new_from_params(cls, params)
        if est.weights not in _WEIGHTS:
            raise ModelError(f"{owner}: weights: expected one of {_WEIGHTS}, got {est.weights!r}")
        est._store(a["X_fit"].astype(np.float64), a["Y_fit"].astype(np.float64),
                   a["feature_scale"].astype(np.float64), k)
        return est
