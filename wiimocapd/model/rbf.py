"""Gaussian RBF regression with per-centre ("dynamic") widths, the paper's per-cluster mapping
from sensor readings to pose coefficients [XIE §5, Eq. 3]: φ(r) = exp(-r²/σ²) with σ "dependent
on the density of local data"."""

from __future__ import annotations

from typing import Any, Self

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

__all__ = ["GaussianRBF", "dynamic_sigmas", "farthest_point_indices"]

#: Widths are floored at this fraction of the median positive width, so runs of duplicate
#: frames (a still pose sampled at 100 Hz) never give a zero-width, delta-like basis function.
SIGMA_FLOOR_FRACTION = 0.05


def dynamic_sigmas(
    centres: NDArray[np.float64], k_sigma: int, sigma_scale: float
) -> NDArray[np.float64]:
    """Return σ_j = sigma_scale × mean distance from centre j to its k_sigma nearest other centres.

    Widths therefore grow in sparse regions and shrink in dense ones (the "dynamic σ" of the
    paper; its exact formula is not given, this is the common local-density rule). ``k_sigma`` is
    clipped to ``n_centres - 1``. Widths are floored at ``SIGMA_FLOOR_FRACTION`` × the median
    positive width; with a single distinct centre there is no length scale and σ = sigma_scale.

    Parameters
    ----------
    centres : ndarray of shape (n_centres, n_features)
    k_sigma : int
    sigma_scale : float

    Returns
    -------
    sigmas : ndarray of shape (n_centres,)
    """
    m = centres.shape[0]
    if m > 1:
        k = min(int(k_sigma), m - 1)
        dist, _ = cKDTree(centres).query(centres, k=k + 1)
        # Column 0 is the point itself (or an exact duplicate: same distance 0, same multiset).
        raw = np.asarray(dist, dtype=np.float64).reshape(m, k + 1)[:, 1:].mean(axis=1)
    else:
        raw = np.zeros(1)
    positive = raw[raw > 0]
    if positive.size == 0:
        return np.full(m, float(sigma_scale))
    floor = SIGMA_FLOOR_FRACTION * float(np.median(positive))
    return float(sigma_scale) * np.maximum(raw, floor)


def farthest_point_indices(
    X: NDArray[np.float64], n_select: int, rng: np.random.Generator
) -> NDArray[np.intp]:
    """Pick ``n_select`` rows by greedy farthest-point sampling from a random first row.

    Farthest-point sampling keeps the sparse, rarely visited poses that a random subsample would
    drop, which matters because those are exactly where the dynamic widths are largest.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_features)
    n_select : int
    rng : numpy Generator

    Returns
    -------
    indices : ndarray of shape (n_select,)
    """
    n = X.shape[0]
    idx = np.empty(n_select, dtype=np.intp)
    idx[0] = rng.integers(n)
    dmin = np.einsum("ij,ij->i", X - X[idx[0]], X - X[idx[0]])
    for i in range(1, n_select):
        idx[i] = int(np.argmax(dmin))
        diff = X - X[idx[i]]
        np.minimum(dmin, np.einsum("ij,ij->i", diff, diff), out=dmin)
    return idx


class GaussianRBF(BaseEstimator):
    """Gaussian radial-basis regression ŷ(x) = b + Σ_j w_j exp(-‖x - c_j‖²/σ_j²) with dynamic σ_j.

    **Centres** are the training rows; with more than ``max_centres`` rows a farthest-point
    subset (first point drawn from ``random_state``) is used, and all rows still enter the fit.

    **Widths** follow :func:`dynamic_sigmas`: σ_j = sigma_scale × mean distance to the
    ``k_sigma`` nearest other centres, floored at 5 % of the median.

    **Weights** solve the ridge-regularised least-squares problem
    min_W ‖Φ W - (Y - b)‖² + μ‖W‖² with μ = ridge · tr(ΦᵀΦ)/m, i.e.
    W = (ΦᵀΦ + μI)⁻¹ Φᵀ(Y - b). Why this form and not the square system (Φ + λI)W = Y:
    (1) with per-centre widths Φ is not symmetric, so Φ + λI has no positive-definiteness
    guarantee, whereas ΦᵀΦ + μI always has; (2) the same code covers subsampled centres
    (rectangular Φ); (3) scaling λ by the mean squared column norm tr(ΦᵀΦ)/m makes ``ridge``
    dimensionless and independent of the number of rows and centres. It is solved through the
    SVD of Φ (filter factors s/(s² + μ)), which never squares Φ's condition number, so
    ``ridge=0`` gives the minimum-norm interpolant (exact on distinct centres).

    **Constant term.** With ``fit_intercept=True`` (default) b is the training mean of Y and the
    RBFs fit the residual, so far from every centre (Φ → 0) the prediction falls back to the mean
    pose instead of 0 (an all-zero quaternion vector). b is the mean rather than a jointly fitted
    bias column because a jointly fitted bias is not the mean far away; a linear term is omitted
    on purpose since it would extrapolate without bound outside the cluster.

    Inputs are used in their own units (all accelerometer channels are in g); no scaling.

    Parameters
    ----------
    k_sigma : int, default=5
        Neighbours used for each centre's width.
    sigma_scale : float, default=1.0
        Multiplier on every width.
    ridge : float, default=1e-3
        Relative ridge λ ≥ 0 (see above).
    max_centres : int or None, default=None
        Cap on the number of centres.
    random_state : int, Generator or None, default=0
        Seeds the first farthest-point centre (only used when subsampling).
    fit_intercept : bool, default=True
        Fit the residual about the mean of Y (see above); False gives the plain RBF sum.

    Attributes
    ----------
    centres_ : ndarray of shape (n_centres, n_features)
    centre_indices_ : ndarray of shape (n_centres,)
        Training rows used as centres.
    sigmas_ : ndarray of shape (n_centres,)
    weights_ : ndarray of shape (n_centres, n_targets)
    intercept_ : ndarray of shape (n_targets,)
    ridge_penalty_ : float
        The absolute μ used.
    n_features_in_ : int
    n_targets_ : int
    """

    def __init__(
        self,
        k_sigma: int = 5,
        sigma_scale: float = 1.0,
        ridge: float = 1e-3,
        max_centres: int | None = None,
        random_state: int | np.random.Generator | None = 0,
        fit_intercept: bool = True,
    ) -> None:
        self.k_sigma = k_sigma
        self.sigma_scale = sigma_scale
        self.ridge = ridge
        self.max_centres = max_centres
        self.random_state = random_state
        self.fit_intercept = fit_intercept

    def _validate_params(self) -> None:
        """Check hyperparameters at fit time."""
        k = self.k_sigma
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k_sigma: expected a positive int, got {k!r}")
        s = self.sigma_scale
        if isinstance(s, bool) or not isinstance(s, (int, float, np.number)) or not s > 0:
            raise ValueError(f"sigma_scale: expected a number > 0, got {s!r}")
        r = self.ridge
        if isinstance(r, bool) or not isinstance(r, (int, float, np.number)) or not r >= 0:
            raise ValueError(f"ridge: expected a number >= 0, got {r!r}")
        mc = self.max_centres
        if mc is not None and (
            isinstance(mc, bool) or not isinstance(mc, (int, np.integer)) or mc < 1
        ):
            raise ValueError(f"max_centres: expected None or a positive int, got {mc!r}")
        if not isinstance(self.fit_intercept, bool):
            raise ValueError(f"fit_intercept: expected a bool, got {self.fit_intercept!r}")

    def fit(self, X: ArrayLike, Y: ArrayLike) -> Self:
        """Choose centres and widths, then solve the ridge system for the weights.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        Y : array-like of shape (n_samples, n_targets)

        Returns
        -------
        self
        """
        self._validate_params()
        Xa, Ya = check_xy(X, Y)
        n, d = Xa.shape
        if self.max_centres is not None and self.max_centres < n:
            rng = np.random.default_rng(self.random_state)
            idx = farthest_point_indices(Xa, int(self.max_centres), rng)
        else:
            idx = np.arange(n, dtype=np.intp)
        centres = Xa[idx].copy()
        m = centres.shape[0]
        self.n_features_in_ = d
        self.n_targets_ = Ya.shape[1]
        self.centre_indices_ = idx
        self._set_basis(centres, dynamic_sigmas(centres, self.k_sigma, self.sigma_scale))
        self.intercept_ = Ya.mean(axis=0) if self.fit_intercept else np.zeros(Ya.shape[1])

        phi = self._design(Xa)
        u, s, vt = np.linalg.svd(phi, full_matrices=False)
        mu = float(self.ridge) * float(np.sum(s**2)) / m  # λ·tr(ΦᵀΦ)/m
        if mu > 0:
            filt = s / (s**2 + mu)
        else:  # minimum-norm least squares, dropping directions lost to rounding
            keep = s > s[0] * max(phi.shape) * np.finfo(np.float64).eps
            filt = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        self.weights_ = vt.T @ (filt[:, None] * (u.T @ (Ya - self.intercept_)))
        self.ridge_penalty_ = mu
        return self

    def _set_basis(self, centres: NDArray[np.float64], sigmas: NDArray[np.float64]) -> None:
        """Store centres/widths and precompute what predict needs (shifted centres, 1/σ²)."""
        self.centres_ = centres
        self.sigmas_ = sigmas
        # Shifting by the centroid keeps ‖x‖² - 2x·c + ‖c‖² from cancelling badly far from 0.
        self._shift = centres.mean(axis=0)
        self._c0 = centres - self._shift
        self._c0_sq = np.einsum("ij,ij->i", self._c0, self._c0)
        self._inv_s2 = 1.0 / sigmas**2

    def _design(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return Φ with φ_ij = exp(-‖x_i - c_j‖² / σ_j²), shape (n_samples, n_centres)."""
        xs = X - self._shift
        d2 = np.einsum("ij,ij->i", xs, xs)[:, None] - 2.0 * (xs @ self._c0.T) + self._c0_sq
        np.maximum(d2, 0.0, out=d2)
        d2 *= -self._inv_s2
        return np.exp(d2, out=d2)

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the RBF model; a 1-D input is one frame (the live path).

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_features,)

        Returns
        -------
        Y : ndarray of shape (n_frames, n_targets) or (n_targets,)
        """
        check_is_fitted(self, "weights_")
        Xa, single = check_frames(X, self.n_features_in_)
        if single:
            diff = self._c0 - (Xa[0] - self._shift)
            phi = np.exp(-np.einsum("ij,ij->i", diff, diff) * self._inv_s2)
            return phi @ self.weights_ + self.intercept_
        return self._design(Xa) @ self.weights_ + self.intercept_

    # -- persistence ----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Return the learned state as plain numeric arrays."""
        check_is_fitted(self, "weights_")
        return {
            "centres": self.centres_,
            "centre_indices": self.centre_indices_,
            "sigmas": self.sigmas_,
            "weights": self.weights_,
            "intercept": self.intercept_,
            "ridge_penalty": np.asarray(self.ridge_penalty_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any]) -> Self:
        """Rebuild a fitted model from :meth:`to_arrays` output and :meth:`get_params`.

        Raises
        ------
        ModelError
            If an array is missing, non-numeric or inconsistent with the others.
        """
        owner = cls.__name__
        a = require_arrays(
            arrays,
            {"centres": (None, None), "centre_indices": (None,), "sigmas": (None,),
             "weights": (None, None), "intercept": (None,), "ridge_penalty": ()},
            owner,
        )
        m, d = a["centres"].shape
        t = a["weights"].shape[1]
        dims_consistent(owner, n_centres=(a["sigmas"].shape[0], m),
                        weights=(a["weights"].shape[0], m),
                        indices=(a["centre_indices"].shape[0], m),
                        n_targets=(a["intercept"].shape[0], t))
        if m < 1 or d < 1 or t < 1:
            raise ModelError(f"{owner}: expected non-empty centres and targets, got {m}x{d}, {t}")
        if not np.all(a["sigmas"] > 0):
            raise ModelError(f"{owner}: expected positive widths")
        est = new_from_params(cls, params)
        est.n_features_in_ = int(d)
        est.n_targets_ = int(t)
        est.centre_indices_ = a["centre_indices"].astype(np.intp)
        est._set_basis(a["centres"].astype(np.float64), a["sigmas"].astype(np.float64))
        est.weights_ = a["weights"].astype(np.float64)
        est.intercept_ = a["intercept"].astype(np.float64)
        est.ridge_penalty_ = float(a["ridge_penalty"])
        return est
