"""Per-cluster PCA: the paper reduces each cluster's 72-D poses to the components holding 99 % of
the variance (7 in their data) before regressing them from the sensors [XIE §5, Eq. 2]."""

from __future__ import annotations

from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wiimocapd.errors import ModelError
from wiimocapd.model._base import (
    BaseEstimator,
    check_2d,
    check_frames,
    check_is_fitted,
    dims_consistent,
    new_from_params,
    require_arrays,
)

__all__ = ["PCA"]

# Relative tolerance on the cumulative ratio so variance=1.0 is reached despite rounding.
_RATIO_TOL = 1e-12


class PCA(BaseEstimator):
    """Principal components keeping the fewest directions that explain ≥ ``variance``.

    Computed by an SVD of the centred data, so it works for n_samples < n_features (at most
    ``n_samples - 1`` informative directions) and for degenerate clusters: if every row is equal,
    ``n_components_`` is 0, ``transform`` returns an (n, 0) array and ``inverse_transform``
    returns the mean. Components whose singular value is numerically zero are never kept, so
    rank-deficient data are reconstructed exactly with ``variance=1.0``. Each component's sign is
    fixed (largest-magnitude loading positive) so refits give identical coefficients.

    Parameters
    ----------
    variance : float, default=0.99
        Fraction of the total variance to keep, in (0, 1].
    max_components : int or None, default=None
        Upper bound on the number of components (applied after the variance rule).

    Attributes
    ----------
    mean_ : ndarray of shape (n_features,)
    components_ : ndarray of shape (n_components, n_features)
        Orthonormal rows, by decreasing variance.
    explained_variance_ : ndarray of shape (n_components,)
        Variance along each component (divisor n_samples - 1; 0 when n_samples == 1).
    explained_variance_ratio_ : ndarray of shape (n_components,)
        Fraction of the total variance along each component.
    n_components_ : int
    n_features_in_ : int
    """

    def __init__(self, variance: float = 0.99, max_components: int | None = None) -> None:
        self.variance = variance
        self.max_components = max_components

    def _validate_params(self) -> None:
        """Check hyperparameters at fit time."""
        v = self.variance
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not 0 < v <= 1:
            raise ValueError(f"variance: expected a number in (0, 1], got {v!r}")
        mc = self.max_components
        if mc is not None and (
            isinstance(mc, bool) or not isinstance(mc, (int, np.integer)) or mc < 0
        ):
            raise ValueError(f"max_components: expected None or an int >= 0, got {mc!r}")

    def fit(self, X: ArrayLike, Y: ArrayLike | None = None) -> Self:
        """Learn the mean and the minimal set of components (Y is ignored).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        Y : ignored

        Returns
        -------
        self
        """
        self._validate_params()
        Xa = check_2d(X, "X")
        n, d = Xa.shape
        mean = Xa.mean(axis=0)
        Xc = Xa - mean
        _, s, vt = np.linalg.svd(Xc, full_matrices=False)
        # Singular values below this are rounding noise of an exactly rank-deficient matrix.
        rank_tol = s[0] * max(n, d) * np.finfo(np.float64).eps if s.size else 0.0
        rank = int(np.count_nonzero(s > rank_tol))
        sq = s[:rank] ** 2
        total = float(sq.sum())
        if rank == 0 or total <= 0.0:
            k = 0
        else:
            cum = np.cumsum(sq) / total
            k = min(int(np.count_nonzero(cum < self.variance * (1.0 - _RATIO_TOL))) + 1, rank)
        if self.max_components is not None:
            k = min(k, int(self.max_components))
        comps = vt[:k].copy()
        # Deterministic sign: the largest-|loading| entry of each component is positive.
        if k:
            signs = np.sign(comps[np.arange(k), np.argmax(np.abs(comps), axis=1)])
            comps *= signs[:, None]
        denom = max(n - 1, 1)
        self.mean_ = mean
        self.components_ = comps
        self.explained_variance_ = sq[:k] / denom
        self.explained_variance_ratio_ = sq[:k] / total if total > 0 else np.zeros(0)
        self.n_components_ = k
        self.n_features_in_ = d
        return self

    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Project onto the components: ``Z = (X - mean_) @ components_.T`` (paper Eq. 2).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features) or (n_features,)

        Returns
        -------
        Z : ndarray of shape (n_samples, n_components) or (n_components,)
        """
        check_is_fitted(self, "components_")
        Xa, single = check_frames(X, self.n_features_in_)
        Z = (Xa - self.mean_) @ self.components_.T
        return Z[0] if single else Z

    def inverse_transform(self, Z: ArrayLike) -> NDArray[np.float64]:
        """Map coefficients back to feature space: ``X = mean_ + Z @ components_``.

        Parameters
        ----------
        Z : array-like of shape (n_samples, n_components) or (n_components,)

        Returns
        -------
        X : ndarray of shape (n_samples, n_features) or (n_features,)
        """
        check_is_fitted(self, "components_")
        k = self.n_components_
        Za, single = check_frames(Z, k, name="Z")
        X = self.mean_ + Za @ self.components_
        return X[0] if single else X

    # -- persistence ----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Return the learned state as plain numeric arrays."""
        check_is_fitted(self, "components_")
        return {
            "mean": self.mean_,
            "components": self.components_,
            "explained_variance": self.explained_variance_,
            "explained_variance_ratio": self.explained_variance_ratio_,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any]) -> Self:
        """Rebuild a fitted PCA from :meth:`to_arrays` output and :meth:`get_params`.

        Raises
        ------
        ModelError
            If an array is missing, non-numeric or inconsistent with the others.
        """
        owner = cls.__name__
        a = require_arrays(
            arrays,
            {"mean": (None,), "components": (None, None), "explained_variance": (None,),
             "explained_variance_ratio": (None,)},
            owner,
        )
        k, d = a["components"].shape
        dims_consistent(owner, n_features=(a["mean"].shape[0], d),
                        n_components=(a["explained_variance"].shape[0], k),
                        ratio=(a["explained_variance_ratio"].shape[0], k))
        if d < 1:
            raise ModelError(f"{owner}: expected at least one feature, got {d}")
        est = new_from_params(cls, params)
        est.mean_ = a["mean"].astype(np.float64)
        est.components_ = a["components"].astype(np.float64)
        est.explained_variance_ = a["explained_variance"].astype(np.float64)
        est.explained_variance_ratio_ = a["explained_variance_ratio"].astype(np.float64)
        est.n_components_ = int(k)
        est.n_features_in_ = int(d)
        return est
