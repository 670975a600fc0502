"""Gaussian mixture with MDL order selection: a thin estimator around Bouman's ``gmcluster``.

The paper clusters the 72-D pose database with "Bouman's algorithm" (EM from a large start
order, merge the two closest clusters, repeat down to 1, keep the order of minimum description
length) and reports 81 clusters [XIE §5]. ``gmcluster`` is Bouman's own Python port of ``cluster``;
this module only validates input, guards its start order, and exposes sklearn-style attributes.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from wiimocapd.errors import CapacityWarning, ModelError
from wiimocapd.model._base import (
    BaseEstimator,
    check_2d,
    check_frames,
    check_is_fitted,
    dims_consistent,
    new_from_params,
    require_arrays,
)

__all__ = ["MDLGaussianMixture", "params_per_cluster", "max_start_clusters"]

_COV_TYPES = ("diagonal", "full")


def params_per_cluster(n_features: int, covariance_type: str) -> int:
    """Return Bouman's per-cluster parameter count L_c (weight + mean + covariance).

    ``1 + M + M(M+1)/2`` for full covariances, ``1 + 2M`` for diagonal ones [gmcluster].
    """
    m = int(n_features)
    if covariance_type == "full":
        return 1 + m + m * (m + 1) // 2
    if covariance_type == "diagonal":
        return 1 + 2 * m
    raise ValueError(f"covariance_type: expected one of {_COV_TYPES}, got {covariance_type!r}")


def max_start_clusters(n_samples: int, n_features: int, covariance_type: str) -> int:
    """Return Bouman's cap on the start order so the mixture has fewer than N·M/2 parameters.

    ``K0 <= ((N·M + 1)/L_c - 1)/2``, the exact rule in ``gmcluster._fit_mixture``. For the paper's
    database (N=5,082, M=72) it is 67 with full covariances (L_c=2,701) and 1,261 with diagonal
    ones (L_c=145), so 81 full-covariance clusters cannot be reached.
    """
    lc = params_per_cluster(n_features, covariance_type)
    return int(((n_samples * n_features + 1) / lc - 1) / 2)


class MDLGaussianMixture(BaseEstimator):
    """Gaussian mixture whose number of clusters is chosen by Rissanen's MDL (Bouman's ``cluster``).

    Wraps ``gmcluster.GMModel.estimate(X, num_clusters="auto", max_clusters=..., ...)``: EM at
    the start order, then repeated merges of the pair of clusters with the smallest increase in
    the EM objective, recording MDL = -log p(X) + ½ L log(N·M) at every order and keeping the
    minimum.

    **Why diagonal is the default.** Bouman caps the start order so that the total number of
    parameters stays below N·M/2 (see :func:`max_start_clusters`). With full covariances in the
    paper's 72-D pose space (2,701 parameters per cluster) and N=5,082 frames the cap is K0=67,
    already below the paper's 81 clusters, and MDL then prefers very few clusters (K=5 on
    synthetic 40-cluster data). Diagonal covariances (145 parameters per cluster) raise the cap to
    1,261 and recover the planted 40 clusters. Full covariances remain available for
    low-dimensional spaces (e.g. 24-D sensors or 7-D PCA coefficients).

    **Start order.** ``fit`` starts at ``min(max_clusters, K0_cap)`` and warns with
    :class:`~wiimocapd.errors.CapacityWarning` when it had to lower ``max_clusters``;
    the order used is ``start_clusters_``.

    **Initialisation is deterministic and depends on row order.** gmcluster seeds the K0 means
    with evenly spaced *rows* of X (row ⌊(k-1)(N-1)/(K0-1)⌋+1), all covariances with the
    whole-data covariance, and has no random state. With time-ordered mocap the seeds spread
    evenly over time (a reasonable cover of the motions); shuffling the rows changes the result.

    **Cost.** Every order runs EM to convergence and the merge search is O(K²) pairs, so a
    search from K0 costs O(K0³) distance evaluations plus K0 EM runs. Measured on a 2-vCPU Xeon
    (numpy 2.4): N=5,000, M=72, diagonal, ``max_clusters=100``, 40 planted clusters: 77 s with
    shuffled rows (K=39 found), 78 s with rows grouped by cluster as in time-ordered data (K=40).
    Fit offline (the ``train`` step), never in the live loop; tests use a few hundred rows.

    Parameters
    ----------
    max_clusters : int, default=100
        Start order of the merge search (the "auto" ceiling). gmcluster's own default is 20,
        too small to ever find the paper's 81.
    covariance_type : {"diagonal", "full"}, default="diagonal"
    alpha : float, default=0.1
        Covariance regularisation in (0, 1]: R ← (1-α²)R + α²·mean(diag(R_all))·I
        (1 → spherical clusters).
    whiten : bool, default=False
        Decorrelate the coordinates with the global covariance before clustering; with
        ``"diagonal"`` the clusters are then axis-aligned in the whitened space, so
        ``covariances_`` are full matrices in the original space.
    verbose : bool, default=False
        Let gmcluster report progress through the ``logging`` module (logger ``"gmcluster"``).
    n_clusters : int or "auto", default="auto"
        "auto" selects the order by MDL; an int fixes it (the search still starts at
        ``max(max_clusters, n_clusters)`` and merges down to it). An extension for ablations.

    Attributes
    ----------
    n_clusters_ : int
        Chosen number of clusters K.
    weights_ : ndarray of shape (n_clusters,)
    means_ : ndarray of shape (n_clusters, n_features)
    covariances_ : ndarray of shape (n_clusters, n_features, n_features)
        Always full-shaped (diagonal matrices for ``"diagonal"`` without whitening).
    mdl_path_ : ndarray of shape (n_orders, 2)
        Rows ``(K, MDL)`` for every order visited, ascending K.
    mdl_ : float
        MDL at the chosen order.
    start_clusters_ : int
        Order the search started from, after Bouman's cap.
    labels_ : ndarray of shape (n_samples,)
        Hard assignment (maximum posterior) of the training rows.
    n_features_in_ : int
    """

    def __init__(
        self,
        max_clusters: int = 100,
        covariance_type: Literal["diagonal", "full"] = "diagonal",
        alpha: float = 0.1,
        whiten: bool = False,
        verbose: bool = False,
        n_clusters: int | Literal["auto"] = "auto",
    ) -> None:
        self.max_clusters = max_clusters
        self.covariance_type = covariance_type
        self.alpha = alpha
        self.whiten = whiten
        self.verbose = verbose
        self.n_clusters = n_clusters

    def _validate_params(self) -> None:
        """Check hyperparameters at fit time (sklearn: ``__init__`` never validates)."""
        mc = self.max_clusters
        if isinstance(mc, bool) or not isinstance(mc, (int, np.integer)) or mc < 1:
            raise ValueError(f"max_clusters: expected a positive int, got {mc!r}")
        if self.covariance_type not in _COV_TYPES:
            raise ValueError(
                f"covariance_type: expected one of {_COV_TYPES}, got {self.covariance_type!r}"
            )
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, (int, float, np.number)) or not 0 < a <= 1:
            raise ValueError(f"alpha: expected a number in (0, 1], got {a!r}")
        for name in ("whiten", "verbose"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected a bool, got {getattr(self, name)!r}")
        k = self.n_clusters
        if k != "auto" and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1):
            raise ValueError(f'n_clusters: expected "auto" or a positive int, got {k!r}')

    def fit(self, X: ArrayLike, Y: ArrayLike | None = None) -> Self:
        """Estimate the mixture and its order from X (Y is ignored, as in sklearn clusterers).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        Y : ignored

        Returns
        -------
        self
        """
        from gmcluster import GMModel  # deferred: imports do no work (STYLE §5)

        self._validate_params()
        Xa = check_2d(X, "X", min_samples=2)
        n, m = Xa.shape
        cap = max_start_clusters(n, m, self.covariance_type)
        if cap < 1:
            lc = params_per_cluster(m, self.covariance_type)
            raise ValueError(
                f"X: expected at least {int(np.ceil((3 * lc - 1) / m))} rows for one "
                f"{self.covariance_type} cluster in {m}-D (Bouman's N·M/2 rule), got {n}"
            )
        fixed = None if self.n_clusters == "auto" else int(self.n_clusters)
        if fixed is not None and fixed > cap:
            raise ValueError(
                f"n_clusters: expected at most {cap} for {n}x{m} data with {self.covariance_type} "
                f"covariances (Bouman's N·M/2 rule), got {fixed}"
            )
        wanted = max(int(self.max_clusters), fixed or 0)
        start = min(wanted, cap)
        if start < wanted:
            warnings.warn(
                f"max_clusters={wanted} lowered to {start}: {n}x{m} data support at most {start} "
                f"{self.covariance_type} clusters (Bouman's N·M/2 parameter rule)",
                CapacityWarning,
                stacklevel=2,
            )
        try:
            gm, info = GMModel.estimate(
                Xa,
                num_clusters="auto" if fixed is None else fixed,
                max_clusters=start,
                covariance_type=self.covariance_type,
                alpha=float(self.alpha),
                whiten=self.whiten,
                verbose=self.verbose,
                return_info=True,
            )
        except (ValueError, np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError) as err:
            # gmcluster rejects its own result when a cluster's weight underflows to 0 or a
            # covariance turns singular (e.g. constant columns with whiten=True).
            raise ModelError(f"gmcluster failed on {n}x{m} data: {err}") from err

        weights = np.asarray(gm.weights, dtype=np.float64)
        means = np.asarray(gm.means, dtype=np.float64)
        covs = np.asarray(gm.covariances, dtype=np.float64)
        if not all(np.isfinite(a).all() for a in (weights, means, covs)):
            raise ModelError(f"gmcluster returned non-finite parameters on {n}x{m} data")

        self.n_features_in_ = m
        self.start_clusters_ = start
        self._set_params(weights, means, covs)
        self.n_clusters_ = int(weights.shape[0])
        self.mdl_path_ = np.array([(float(k), float(v)) for k, v in info.mdl_path])
        self.mdl_ = float(info.mdl)
        self.labels_ = self.predict(Xa)
        return self

    def _set_params(self, weights: NDArray[np.float64], means: NDArray[np.float64],
                    covs: NDArray[np.float64]) -> None:
        """Store the mixture and precompute what the per-frame density needs."""
        self.weights_ = weights
        self.means_ = means
        self.covariances_ = covs
        try:
            chol = np.linalg.cholesky(covs)
        except np.linalg.LinAlgError as err:
            raise ModelError("mixture covariance is not positive definite") from err
        m = means.shape[1]
        # log π_k N(x; mu_k, R_k) = const_k - ½‖L_k⁻¹(x - mu_k)‖²,
        # const_k = log π_k - ½(M log 2π + log|R_k|)
        self._inv_chol = np.linalg.inv(chol)
        logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        with np.errstate(divide="ignore"):
            self._log_const = np.log(weights) - 0.5 * (m * np.log(2.0 * np.pi) + logdet)

    def _weighted_log_prob(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return log π_k + log N(x_n; μ_k, R_k), shape (n_samples, n_clusters)."""
        out = np.empty((X.shape[0], self.means_.shape[0]))
        for k in range(self.means_.shape[0]):  # loop over K keeps memory at O(N·M)
            z = (X - self.means_[k]) @ self._inv_chol[k].T
            out[:, k] = self._log_const[k] - 0.5 * np.einsum("ij,ij->i", z, z)
        return out

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Return the posterior p(cluster | x), each row summing to 1.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features) or (n_features,)

        Returns
        -------
        P : ndarray of shape (n_samples, n_clusters) or (n_clusters,)
        """
        check_is_fitted(self, "means_")
        Xa, single = check_frames(X, self.n_features_in_)
        lp = self._weighted_log_prob(Xa)
        P = np.exp(lp - logsumexp(lp, axis=1, keepdims=True))
        return P[0] if single else P

    def predict(self, X: ArrayLike) -> NDArray[np.intp]:
        """Classify each row to its maximum-posterior cluster.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features) or (n_features,)

        Returns
        -------
        labels : ndarray of shape (n_samples,), or a 0-d int array for one frame
        """
        check_is_fitted(self, "means_")
        Xa, single = check_frames(X, self.n_features_in_)
        labels = np.argmax(self._weighted_log_prob(Xa), axis=1)
        return labels[0] if single else labels

    def score_samples(self, X: ArrayLike) -> NDArray[np.float64]:
        """Return the mixture log density log p(x) per row (nats).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features) or (n_features,)

        Returns
        -------
        log_p : ndarray of shape (n_samples,), or a float for one frame
        """
        check_is_fitted(self, "means_")
        Xa, single = check_frames(X, self.n_features_in_)
        ll = logsumexp(self._weighted_log_prob(Xa), axis=1)
        return ll[0] if single else ll

    def score(self, X: ArrayLike, Y: ArrayLike | None = None) -> float:
        """Return the mean log-likelihood per row, as sklearn's ``GaussianMixture.score``."""
        return float(np.mean(self.score_samples(np.atleast_2d(X))))

    # -- persistence ----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """Return the learned state as plain numeric arrays (for ``io.save_model``)."""
        check_is_fitted(self, "means_")
        return {
            "weights": self.weights_,
            "means": self.means_,
            "covariances": self.covariances_,
            "mdl_path": self.mdl_path_,
            "mdl": np.asarray(self.mdl_),
            "start_clusters": np.asarray(self.start_clusters_),
            "labels": np.asarray(self.labels_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], params: dict[str, Any]) -> Self:
        """Rebuild a fitted estimator from :meth:`to_arrays` output and :meth:`get_params`.

        Raises
        ------
        ModelError
            If an array is missing, non-numeric or inconsistent with the others.
        """
        owner = cls.__name__
        a = require_arrays(
            arrays,
            {"weights": (None,), "means": (None, None), "covariances": (None, None, None),
             "mdl_path": (None, 2), "mdl": (), "start_clusters": (), "labels": (None,)},
            owner,
        )
        k, m = a["means"].shape
        dims_consistent(owner, n_clusters=(a["weights"].shape[0], k),
                        covariances=(a["covariances"].shape, (k, m, m)))
        if k < 1 or m < 1:
            raise ModelError(f"{owner}: expected at least one cluster and feature, got {k}x{m}")
        est = new_from_params(cls, params)
        est.n_features_in_ = int(m)
        est.start_clusters_ = int(a["start_clusters"])
        est._set_params(a["weights"].astype(np.float64), a["means"].astype(np.float64),
                        a["covariances"].astype(np.float64))
        est.n_clusters_ = int(k)
        est.mdl_path_ = a["mdl_path"].astype(np.float64)
        est.mdl_ = float(a["mdl"])
        est.labels_ = a["labels"].astype(np.intp)
        return est
