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
``limbnet``  an ensemble of small MLPs on a 0.5 s causal sensor window with an availability
             mask, trained with sensor dropout and input noise.
``limbheads`` the default: ``limbnet`` plus small networks per limb on that limb's own two
             sensors, blended into the limb's joints with a weight per joint.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from wiimocapd.errors import ModelError
from wiimocapd.model import features as F
from wiimocapd.model.gmm import MDLGaussianMixture
from wiimocapd.model.pca import PCA
from wiimocapd.model.rbf import GaussianRBF

Progress = Callable[[int, int, str], None]

__all__ = ["METHODS", "PoseMethod", "MeanPose", "RidgePose", "KNNPose", "Xie2008", "LimbNet",
           "LimbHeads", "DEFAULT_ALPHA_PER_JOINT", "DEFAULT_PRIOR_PER_JOINT",
           "DEFAULT_METHOD"]

DEFAULT_METHOD = "limbheads"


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
    #: how the window's entries combine past frames (``features.lag_weights``)
    lag_pool: str = "point"
    #: default low-pass cutoff of the runtime smoothing for this method (0 = none)
    default_cutoff_hz: ClassVar[float] = 6.0
    #: the live (causal) filter's default cutoff; None: the same as ``default_cutoff_hz``
    default_causal_cutoff_hz: ClassVar[float | None] = None
    #: blend weights of the last predict call, for ``StreamStep.blend`` (None: no blending)
    last_blend: list[tuple[int, float]] | None = None
    #: (mean, sd) of the raw sensor features behind the standardised windows given to ``fit``;
    #: set by ``train_model`` for methods that augment in physical units
    input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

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
            rng: np.random.Generator, progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> PoseMethod:
        """``sample_weight`` (per row) only for methods with ``takes_sample_weight``."""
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



# ---------------------------------------------------------------------------------------------


class Xie2008(PoseMethod):
    """The paper's local model [XIE §5], faithfully, with the choices it leaves open:

    - **Clustering**: ``MDLGaussianMixture`` (Bouman's gmcluster, MDL order selection) on the
      72-D pose vectors with **diagonal** covariances: with full ones Bouman's own parameter cap
      (fewer than N·M/2 parameters) limits the start order far below the paper's 81 clusters and
      MDL then keeps only a handful. Start order ``max_clusters=100`` (diagonal cap at ~4.7k
      frames is > 1,000, so it is not binding). gmcluster's merge search costs O(K0³) and ~77 s
      on 5,000 frames, so it runs on every ``subsample``-th training frame (default 4: 60 Hz
      → 15 Hz, ~4.6k frames for our 48 training clips, the size of the paper's 5,082-frame
      database); all training frames are then assigned to their maximum-posterior cluster (the
      paper's one-to-one mapping of sensor frames to pose clusters). Clusters left with fewer
      than ``min_frames`` frames are merged into the nearest cluster (by sensor mean).
    - **PCA** per cluster keeping ``variance`` (99 %) of the pose variance (paper: 72 → 7).
    - **RBF** per cluster (``GaussianRBF``): Gaussian kernels on the cluster's standardised
      sensor frames (at most ``max_centres``, farthest-point subset), dynamic width σ_j =
      ``sigma_scale`` × mean distance to the ``k_sigma`` nearest other centres, relative ridge
      ``ridge``, intercept = the cluster's mean coefficients (0).
    - **Classification**: nearest cluster mean in (standardised) sensor space; with missing
      sensors the distance uses the available columns and the missing ones are filled in with
      that cluster's sensor mean before the RBF.
    - Low-pass smoothing is the runtime's (zero-phase offline, causal live).
    """

    name = "xie2008"

    @classmethod
    def defaults(cls):  # type: ignore[no-untyped-def]
        return {"max_clusters": 100, "subsample": 4, "alpha": 0.1, "variance": 0.99,
                "k_sigma": 5, "sigma_scale": 1.0, "ridge": 1e-3, "max_centres": 300,
                "min_frames": 10}

    def fit(self, W, Y, clip, rng, progress=None):  # type: ignore[no-untyped-def]
        import warnings

        p = self.params
        Z = W[:, 0]
        sub = np.arange(0, len(Y), int(p["subsample"]))
        if progress:
            progress(0, 3, f"gmcluster on {len(sub)} frames from {p['max_clusters']} clusters")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gmm = MDLGaussianMixture(max_clusters=int(p["max_clusters"]),
                                     covariance_type="diagonal", alpha=float(p["alpha"])
                                     ).fit(Y[sub])
        self.gmm_k_ = int(gmm.n_clusters_)
        self.gmm_start_ = int(gmm.start_clusters_)
        labels = np.asarray(gmm.predict(Y))
        ks = [k for k in range(gmm.n_clusters_) if np.count_nonzero(labels == k) >= 1]
        means = np.stack([Z[labels == k].mean(axis=0) for k in ks])
        counts = np.array([np.count_nonzero(labels == k) for k in ks])
        small = counts < int(p["min_frames"])
        if small.any() and (~small).any():
            big = np.nonzero(~small)[0]
            for j in np.nonzero(small)[0]:
                tgt = big[np.argmin(np.linalg.norm(means[big] - means[j], axis=1))]
                labels[labels == ks[j]] = ks[tgt]
            ks = [ks[j] for j in big]
        remap = {k: i for i, k in enumerate(ks)}
        lab = np.array([remap[k] for k in labels])
        if progress:
            progress(1, 3, f"{len(ks)} clusters (MDL chose {self.gmm_k_}): PCA + RBF per cluster")
        self.labels_ = lab
        self.pcas_: list[PCA] = []
        self.rbfs_: list[GaussianRBF | None] = []
        cm = []
        for i in range(len(ks)):
            rows = lab == i
            pca = PCA(variance=float(p["variance"])).fit(Y[rows])
            self.pcas_.append(pca)
            cm.append(Z[rows].mean(axis=0))
            if pca.n_components_ == 0 or rows.sum() < 2:
                self.rbfs_.append(None)
                continue
            rbf = GaussianRBF(k_sigma=int(p["k_sigma"]), sigma_scale=float(p["sigma_scale"]),
                              ridge=float(p["ridge"]), max_centres=int(p["max_centres"]),
                              random_state=int(rng.integers(1 << 31)))
            self.rbfs_.append(rbf.fit(Z[rows], pca.transform(Y[rows])))
        self.sensor_means_ = np.stack(cm)
        if progress:
            progress(2, 3, "done")
        return self

    @property
    def n_clusters(self) -> int:
        return len(self.pcas_)

    def _map(self, k: int, Z: NDArray[np.float64]) -> NDArray[np.float64]:
        pca, rbf = self.pcas_[k], self.rbfs_[k]
        if rbf is None:
            return np.broadcast_to(pca.mean_, (len(Z), pca.mean_.shape[0])).copy()
        return pca.inverse_transform(rbf.predict(Z))

    def predict(self, W, avail):  # type: ignore[no-untyped-def]
        Z = W[:, 0]
        n = len(Z)
        out = np.empty((n, self.pcas_[0].mean_.shape[0]))
        cl = np.empty(n, dtype=np.int64)
        for key, rows in _groups(avail):
            cols = np.repeat(np.asarray(key, bool), 3)
            Zg = Z[rows]
            d = ((Zg[:, None, cols] - self.sensor_means_[None, :, cols]) ** 2).sum(axis=2)
            k = np.argmin(d, axis=1)
            cl[rows] = k
            if not cols.all():
                Zg = np.where(cols, Zg, self.sensor_means_[k])
            for kk in np.unique(k):
                r = k == kk
                out[rows[r]] = self._map(int(kk), Zg[r])
        self.last_blend = None
        return out, cl

    def to_arrays(self):  # type: ignore[no-untyped-def]
        a: dict[str, NDArray[Any]] = {"sensor_means": self.sensor_means_,
                                      "gmm": np.array([self.gmm_k_, self.gmm_start_])}
        for i, (pca, rbf) in enumerate(zip(self.pcas_, self.rbfs_)):
            for k, v in pca.to_arrays().items():
                a[f"c{i}.pca.{k}"] = v
            if rbf is not None:
                for k, v in rbf.to_arrays().items():
                    a[f"c{i}.rbf.{k}"] = v
        return a

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        sm, g = _need(arrays, cls.name, "sensor_means", "gmm")
        if sm.ndim != 2 or sm.shape[1] != 3 * n_sensors:
            raise ModelError(f"xie2008: sensor means do not fit {n_sensors} sensors")
        est = cls(**params)
        est.sensor_means_ = sm.astype(np.float64)
        est.gmm_k_, est.gmm_start_ = int(g[0]), int(g[1])
        est.pcas_, est.rbfs_ = [], []
        p = est.params
        for i in range(len(sm)):
            pa = {k.split(".", 2)[2]: v for k, v in arrays.items() if k.startswith(f"c{i}.pca.")}
            ra = {k.split(".", 2)[2]: v for k, v in arrays.items() if k.startswith(f"c{i}.rbf.")}
            pca = PCA.from_arrays(pa, {"variance": p["variance"], "max_components": None})
            est.pcas_.append(pca)
            if ra:
                rbf = GaussianRBF.from_arrays(ra, {
                    "k_sigma": p["k_sigma"], "sigma_scale": p["sigma_scale"], "ridge": p["ridge"],
                    "max_centres": p["max_centres"], "random_state": 0, "fit_intercept": True})
                if rbf.n_features_in_ != 3 * n_sensors or rbf.n_targets_ != pca.n_components_:
                    raise ModelError(f"xie2008: cluster {i}: RBF and PCA shapes disagree")
                est.rbfs_.append(rbf)
            else:
                est.rbfs_.append(None)
        return est


# ---------------------------------------------------------------------------------------------


class _MLP:
    """A small ReLU multilayer perceptron, trained with Adam on mean squared error (numpy).

    Inference is three matrix-vector products per frame with precomputed weights.
    """

    def __init__(self, Ws: list[NDArray[np.float64]], bs: list[NDArray[np.float64]]) -> None:
        self.Ws, self.bs = Ws, bs

    @classmethod
    def train(cls, X: NDArray[np.float64], Y: NDArray[np.float64], hidden: tuple[int, ...],
              epochs: int, lr: float, batch: int, weight_decay: float,
              rng: np.random.Generator, augment: Callable[[NDArray[np.float64],
                                                           np.random.Generator],
                                                          NDArray[np.float64]] | None = None,
              progress: Callable[[int, int], None] | None = None,
              loss: str = "mse", group: int = 4, huber: float = 0.05,
              steps: int = 0, sample_weight: NDArray[np.float64] | None = None) -> _MLP:
        """``loss="mse"``: mean squared error. ``loss="joint"``: the mean over joints (groups of
        ``group`` columns) of the Euclidean distance per joint, smoothed below ``huber``
        (sqrt(d² + huber²)); on hemisphere-aligned quaternions that distance is the chordal
        distance, ~ half the joint angle, so this loss is the reported mean angle error and its
        minimiser is the conditional median pose instead of the mean (better when the sensors
        leave a joint ambiguous).

        ``steps`` > 0 trains for that many optimiser steps on minibatches drawn with replacement
        (rows in proportion to ``sample_weight``, uniform without), instead of ``epochs``
        passes over the rows: the cost is then the steps chosen, whatever the data's size, and
        the weights balance what the model sees. ``progress`` is told of tenths of the run."""
        if loss not in ("mse", "joint"):
            raise ValueError(f"loss: expected 'mse' or 'joint', got {loss!r}")
        if loss == "joint" and Y.shape[1] % group:
            raise ValueError(f"loss='joint': {Y.shape[1]} targets are not groups of {group}")
        sizes = [X.shape[1], *hidden, Y.shape[1]]
        Ws = [rng.normal(0, np.sqrt(2.0 / a), (a, b)) for a, b in zip(sizes[:-1], sizes[1:])]
        Ws[-1] *= 0.1
        bs = [np.zeros(b) for b in sizes[1:]]
        params = [*Ws, *bs]
        m1 = [np.zeros_like(p) for p in params]
        m2 = [np.zeros_like(p) for p in params]
        b1, b2, eps = 0.9, 0.999, 1e-8
        n = len(X)
        if steps > 0:
            rounds, steps_per = 10, -(-steps // 10)
            total = steps
            cdf = None
            if sample_weight is not None:
                w = np.asarray(sample_weight, dtype=np.float64)
                if w.shape != (n,) or not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
                    raise ValueError("sample_weight: expected one finite weight >= 0 per row")
                cdf = np.cumsum(w / w.sum())
        else:
            rounds, steps_per = epochs, max(1, n // batch)
            total = epochs * steps_per
        t = 0
        L = len(Ws)
        for ep in range(rounds):
            perm = rng.permutation(n) if steps <= 0 else None
            for s in range(steps_per):
                if perm is not None:
                    idx = perm[s * batch:(s + 1) * batch]
                elif t >= total:
                    break
                elif cdf is None:
                    idx = rng.integers(0, n, batch)
                else:
                    idx = np.minimum(np.searchsorted(cdf, rng.random(batch), side="right"),
                                     n - 1)
                xb = X[idx]
                if augment is not None:
                    xb = augment(xb, rng)
                yb = Y[idx]
                hs = [xb]
                h = xb
                for i in range(L - 1):
                    h = np.maximum(h @ Ws[i] + bs[i], 0.0)
                    hs.append(h)
                out = h @ Ws[-1] + bs[-1]
                e = out - yb
                if loss == "mse":
                    g = (2.0 / len(idx)) * e / yb.shape[1]
                else:
                    m = len(idx)
                    eg = e.reshape(m, -1, group)
                    dist = np.sqrt(np.einsum("njk,njk->nj", eg, eg) + huber * huber)
                    g = (eg / dist[..., None]).reshape(m, -1) / (m * eg.shape[1])
                gW: list[NDArray[np.float64]] = [None] * L  # type: ignore[list-item]
                gb: list[NDArray[np.float64]] = [None] * L  # type: ignore[list-item]
                for i in range(L - 1, -1, -1):
                    gW[i] = hs[i].T @ g + weight_decay * Ws[i]
                    gb[i] = g.sum(axis=0)
                    if i:
                        g = (g @ Ws[i].T) * (hs[i] > 0)
                t += 1
                # cosine learning-rate decay to 5 % over the run
                a = lr * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * t / total)))
                corr = np.sqrt(1 - b2**t) / (1 - b1**t)
                for j, (p, gr) in enumerate(zip(params, [*gW, *gb])):
                    m1[j] *= b1
                    m1[j] += (1 - b1) * gr
                    m2[j] *= b2
                    m2[j] += (1 - b2) * gr * gr
                    p -= a * corr * m1[j] / (np.sqrt(m2[j]) + eps)
            if progress:
                progress(ep + 1, rounds)
        return cls(Ws, bs)

    def __call__(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        h = X
        for W, b in zip(self.Ws[:-1], self.bs[:-1]):
            h = h @ W
            h += b
            np.maximum(h, 0.0, out=h)
        return h @ self.Ws[-1] + self.bs[-1]


def _fixed16(W: NDArray[np.float64]) -> tuple[NDArray[np.int16], NDArray[np.float32]]:
    """``W`` (a, b) as int16 with one float32 scale per row: ``W ~ q * scale[:, None]``, each
    row's largest weight at ±32767, so a weight is off by at most 1/65534 of its row's largest
    (the outputs by ~1e-5 of their range: 0.002° of joint angle)."""
    top = np.abs(W).max(axis=1) if W.shape[1] else np.zeros(len(W))
    sc = (top / 32767.0).astype(np.float32)
    sc[~(sc >= np.finfo(np.float32).tiny)] = 1.0  # zero (or subnormal-scale) rows: all q = 0
    q = np.clip(np.rint(W / sc[:, None].astype(np.float64)), -32767, 32767)
    return q.astype(np.int16), sc


def _on_fixed16_grid(W: NDArray[np.float64]) -> NDArray[np.float64]:
    """``W`` rounded to its :func:`_fixed16` grid (the product in float32, as stored)."""
    q, sc = _fixed16(W)
    return (q.astype(np.float32) * sc[:, None]).astype(np.float64)


_Unit = tuple[list[NDArray[np.float64]], list[NDArray[np.float64]],
              NDArray[np.intp], NDArray[np.intp] | None]
"""One :class:`_NetBank` unit: layer weights, layer biases, output columns, input columns."""


class _NetBank:
    """Several ReLU MLPs of equal depth evaluated as one network, for the per-frame step.

    A *unit* is one MLP whose output layer is already de-standardised, weighted and aimed at
    output columns ``cols``, and whose first layer reads the input columns ``src`` (``None``:
    the whole row). Units with the same layer widths and the same number of inputs form a
    *stack*, evaluated as one batched matmul per layer: the default's 3 global networks are one
    stack, its 8 limb networks (each on its own 74 columns, gathered with one ``take``) another.
    A batch is then ~20 numpy calls whatever the ensemble, and only real weights are read. The
    last hidden layers of all stacks meet in one GEMM into the summed output. One frame
    (:meth:`one`, the live step) is a batch of one.
    """

    def __init__(self, n_in: int, const: NDArray[np.float64], units: list[_Unit]) -> None:
        if len({len(Ws) for Ws, _, _, _ in units}) != 1:
            raise ModelError("networks of one model must have the same number of layers")
        f32 = np.float32
        # the weights on a 16-bit fixed-point grid, one scale per row (one input's weights):
        # the model every published figure was measured with (docs/model.md, Inference)
        units = [([_on_fixed16_grid(W) for W in Ws], bs, cols, src)
                 for Ws, bs, cols, src in units]
        groups: dict[tuple[int, ...], list[int]] = {}
        for u, (Ws, _bs, _cols, src) in enumerate(units):
            n_src = -1 if src is None else len(src)
            if Ws[0].shape[0] != (n_in if src is None else n_src):
                raise ModelError("a network's first layer does not fit its input columns")
            if src is not None and len(src) and not (0 <= src.min() and src.max() < n_in):
                raise ModelError("a network reads input columns outside the row")
            groups.setdefault((n_src, *(W.shape[1] for W in Ws[:-1])), []).append(u)
        self.stacks: list[tuple[NDArray[np.intp] | None, int, NDArray[np.float32],
                                NDArray[np.float32], list[NDArray[np.float32]],
                                list[NDArray[np.float32]]]] = []
        rows: list[tuple[int, int]] = []  # (unit, offset of its last hidden layer in the concat)
        offset = 0
        for key, members in groups.items():
            U, H = len(members), key[1:]
            Ws_ = [units[u][0] for u in members]
            bs_ = [units[u][1] for u in members]
            if key[0] < 0:  # whole row: the first layers side by side, one GEMV
                src = None
                W0 = np.concatenate([W[0] for W in Ws_], axis=1).astype(f32)
                b0 = np.concatenate([b[0] for b in bs_]).astype(f32)
            else:
                src = np.concatenate([units[u][3] for u in members]).astype(np.intp)
                W0 = np.stack([W[0] for W in Ws_]).astype(f32)
                b0 = np.stack([b[0] for b in bs_])[:, None, :].astype(f32)
            Wh = [np.stack([W[j] for W in Ws_]).astype(f32) for j in range(1, len(H))]
            bh = [np.stack([b[j] for b in bs_])[:, None, :].astype(f32) for j in range(1, len(H))]
            self.stacks.append((src, U, W0, b0, Wh, bh))
            for i, u in enumerate(members):
                rows.append((u, offset + i * H[-1]))
            offset += U * H[-1]
        Wo = np.zeros((offset, len(const)))
        bo = np.array(const, dtype=np.float64)
        for u, r0 in rows:
            Ws, bs, cols, _src = units[u]
            Wo[np.ix_(np.arange(r0, r0 + Ws[-1].shape[0]), cols)] += Ws[-1]
            bo[cols] += bs[-1]
        self.Wo, self.bo = Wo.astype(f32), bo

    def one(self, x: NDArray[Any]) -> NDArray[np.float64]:
        """One input row (n_in,) -> the output (n_out,), the live step: the batch path on a
        one-row batch, ~20 numpy calls (~0.1 ms for the default model, docs/model.md)."""
        return self(np.asarray(x, dtype=np.float32)[None])[0]

    def __call__(self, X: NDArray[np.float32]) -> NDArray[np.float64]:
        n = len(X)
        last = []
        for src, U, W0, b0, Wh, bh in self.stacks:
            if src is None:
                h = X @ W0
                h += b0
                np.maximum(h, 0.0, out=h)
                h = h.reshape(n, U, -1).transpose(1, 0, 2)
            else:
                h = np.matmul(X.take(src, axis=1).reshape(n, U, -1).transpose(1, 0, 2), W0)
                h += b0
                np.maximum(h, 0.0, out=h)
            for Wm, b in zip(Wh, bh):
                h = np.matmul(h, Wm)
                h += b
                np.maximum(h, 0.0, out=h)
            last.append(h.transpose(1, 0, 2).reshape(n, -1))
        h = last[0] if len(last) == 1 else np.concatenate(last, axis=1)
        out = (h @ self.Wo).astype(np.float64)
        out += self.bo
        return out


def _rotations(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues)."""
    th = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    k = rotvec / np.maximum(th[..., 0], 1e-12)
    K = np.zeros((*rotvec.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


def _sensor_augment(col_feature: NDArray[np.intp], s: int, p: dict[str, Any],
                    scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                    ) -> Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.float64]]:
    """Per-batch training augmentation of a network input row.

    Data columns (``col_feature``: each one's sensor feature, 3 × sensor + axis, in x, y, z
    triples) are standardised sensor values. With ``scaler`` (the standardisation's mean and
    sd per feature) and ``aug_mount_deg`` / ``aug_bias_g`` / ``aug_gain_sd``, every sample
    first gets a new *session* per sensor, the same over the whole window: its strap rotated by a
    random rotation (rms angle ``aug_mount_deg``), a bias and per-axis gain error, the error
    model of ``sensors.profiles`` (so a model does not learn one session's straps). Then
    Gaussian noise of ``noise_sd`` (standardised units) per value, and each controller (Wii
    Remote + Nunchuk, sensors ``2c`` and ``2c+1``) is dropped with ``p_drop_controller`` and each
    Nunchuk alone with ``p_drop_nunchuk``: its columns set to 0 (the training mean) and its
    availability bit, one per sensor after the data columns, to 0."""
    nd = len(col_feature)
    col_sensor = col_feature // 3
    ctrl = np.arange(s) // 2
    nunchuk = (np.arange(s) % 2) == 1
    n_ctrl = int(ctrl.max()) + 1
    pc, pn, sd = float(p["p_drop_controller"]), float(p["p_drop_nunchuk"]), float(p["noise_sd"])
    mount = np.deg2rad(float(p.get("aug_mount_deg", 0.0))) / np.sqrt(3.0)
    bias, gain = float(p.get("aug_bias_g", 0.0)), float(p.get("aug_gain_sd", 0.0))
    session = scaler is not None and (mount > 0 or bias > 0 or gain > 0)
    if session:
        mu, sg = (np.asarray(v, dtype=np.float64)[col_feature] for v in scaler)  # type: ignore[union-attr]
        triple_sensor = col_sensor[0::3]
        if nd % 3 or not (col_feature[0::3] % 3 == 0).all():
            raise ValueError("session augmentation needs the data columns in x, y, z triples")

    def augment(xb: NDArray[np.float64], r: np.random.Generator) -> NDArray[np.float64]:
        xb = xb.copy()
        m = len(xb)
        if session:
            raw = (xb[:, :nd] * sg + mu).reshape(m, -1, 3)
            R = _rotations(r.normal(0.0, mount, (m, s, 3)))[:, triple_sensor]
            raw = np.einsum("mtij,mtj->mti", R, raw)
            raw *= (1.0 + r.normal(0.0, gain, (m, s, 3)))[:, triple_sensor]
            raw += r.normal(0.0, bias, (m, s, 3))[:, triple_sensor]
            xb[:, :nd] = (raw.reshape(m, nd) - mu) / sg
        xb[:, :nd] += r.normal(0.0, sd, (m, nd))
        keep = ~((r.random((m, n_ctrl)) < pc)[:, ctrl] | ((r.random((m, s)) < pn) & nunchuk))
        xb[:, :nd] *= keep[:, col_sensor]
        xb[:, nd:nd + s] = keep
        return xb

    return augment


class LimbNet(PoseMethod):
    """The default model: an ensemble of small MLPs on a causal 0.5 s sensor window.

    Input per frame: the standardised sensors (3 per used sensor) over the last 0.5 s (causal),
    one entry per lag of ``lags`` (0 … 30 frames at 60 Hz) plus the per-sensor availability
    bits. With ``lag_pool="mean"`` (the default) an entry is the mean of the frames since the
    previous lag, so every frame of the window counts and sensor noise averages out instead of
    reaching the output: the live stream's jitter is 37 % lower than with one frame per lag
    (``"point"``, the files written before this parameter), at the same accuracy.
    Output: the 72-D hemisphere-aligned pose vector (standardised per column during training).
    ``n_nets`` networks with different seeds are averaged (an ensemble reduces the variance of
    single networks; all of them run as one `_NetBank`).

    **Missing sensors**: training uses sensor dropout — each sample loses each controller
    (Wii Remote + Nunchuk) with probability ``p_drop_controller`` and each Nunchuk alone with
    ``p_drop_nunchuk``, its inputs set to 0 (the training mean) at every lag and its
    availability bit to 0 — so one network serves every subset; at run time the runtime zeroes
    unavailable sensors the same way and flags the frame. Gaussian input noise (``noise_sd``,
    standardised units) regularises against the sensor errors of a new session.

    **No pops**: the network is a continuous function of a window that changes by one frame per
    step, so consecutive outputs differ only as much as the sensors do; the runtime's causal
    low-pass removes what jitter remains. There are no cluster switches.
    """

    name = "limbnet"
    #: fit() takes per-row sampling weights (train_model's ``balance``)
    takes_sample_weight = True

    @classmethod
    def defaults(cls):  # type: ignore[no-untyped-def]
        return {"lags": [0, 3, 6, 10, 15, 20, 30], "hidden": [256, 256], "n_nets": 3,
                "epochs": 30, "lr": 2e-3, "batch": 256, "weight_decay": 1e-5,
                "noise_sd": 0.1, "p_drop_controller": 0.1, "p_drop_nunchuk": 0.03,
                "target_scale": "global", "loss": "joint",
                "aug_mount_deg": 0.0, "aug_bias_g": 0.0, "aug_gain_sd": 0.0,
                "lag_pool": "mean", "steps": 0}

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self.lags = tuple(int(v) for v in self.params["lags"])
        self.lag_pool = str(self.params["lag_pool"])
        try:
            F.lag_weights(self.lags, self.lag_pool)
        except ValueError as e:
            raise ModelError(f"{self.name}: {e}") from None

    def _inputs(self, W: NDArray[np.float64], avail: NDArray[np.bool_]) -> NDArray[np.float64]:
        return np.concatenate([W.reshape(len(W), -1), avail.astype(np.float64)], axis=1)

    def _rounds(self) -> int:
        """How many progress reports a network's training makes: its epochs, or tenths of
        its ``steps``."""
        return 10 if int(self.params["steps"]) > 0 else int(self.params["epochs"])

    def fit(self, W, Y, clip, rng, progress=None, sample_weight=None):  # type: ignore[no-untyped-def]
        p = self.params
        n, L, d = W.shape
        s = d // 3
        self.y_mean_ = Y.mean(axis=0)
        # one scale for every column: the loss stays proportional to the raw squared
        # quaternion error (~ angle error squared), so still joints are not over-weighted
        sc = np.sqrt(np.mean(Y.var(axis=0))) if p["target_scale"] == "global" else None
        self.y_std_ = (np.full(Y.shape[1], max(float(sc), 1e-3)) if sc is not None
                       else np.maximum(Y.std(axis=0), 1e-3))
        Ys = (Y - self.y_mean_) / self.y_std_
        X = self._inputs(W, np.ones((n, s), bool))
        # sensors are in layout order, slot pairs (Wii Remote, Nunchuk): controller = sensor // 2
        augment = _sensor_augment(np.tile(np.arange(d), L), s, p, self.input_scaler)

        self.nets_: list[_MLP] = []
        k = int(p["n_nets"])
        for i in range(k):
            def prog(e: int, E: int, i: int = i) -> None:
                if progress:
                    progress(i * E + e - 1, k * E, f"net {i + 1}/{k} epoch {e}/{E}")
            self.nets_.append(_MLP.train(X, Ys, tuple(p["hidden"]), int(p["epochs"]),
                                         float(p["lr"]), int(p["batch"]),
                                         float(p["weight_decay"]), rng, augment, prog,
                                         loss=str(p["loss"]), steps=int(p["steps"]),
                                         sample_weight=sample_weight))
        # weights are stored as float32: round now so save -> load predicts identically
        for net in self.nets_:
            net.Ws = [w.astype(np.float32).astype(np.float64) for w in net.Ws]
            net.bs = [b.astype(np.float32).astype(np.float64) for b in net.bs]
        self._fold()
        return self

    def _units(self, col_factor: NDArray[np.float64]) -> tuple[NDArray[np.float64], list[_Unit]]:
        """The ensemble as bank units: output de-standardised, averaged over the networks and
        scaled per column by ``col_factor``; returns (constant output, units)."""
        k = len(self.nets_)
        sc = self.y_std_ * col_factor / k
        cols = np.arange(len(self.y_mean_), dtype=np.intp)
        units: list[_Unit] = [
            ([*n.Ws[:-1], n.Ws[-1] * sc], [*n.bs[:-1], n.bs[-1] * sc], cols, None)
            for n in self.nets_
        ]
        return self.y_mean_ * col_factor, units

    def _fold(self) -> None:
        """Build the inference bank (`_NetBank`: 16-bit weights, one scale per row)."""
        const, units = self._units(np.ones(len(self.y_mean_)))
        self._bank = _NetBank(units[0][0][0].shape[0], const, units)

    @staticmethod
    def _input_row(W: NDArray[np.float64], avail: NDArray[np.bool_]) -> NDArray[np.float32]:
        """The network input: the window (lag-major) then the availability bits, float32."""
        n = len(W)
        nw = W.shape[1] * W.shape[2]
        X = np.empty((n, nw + avail.shape[1]), dtype=np.float32)
        X[:, :nw] = W.reshape(n, -1)
        X[:, nw:] = avail
        return X

    def predict(self, W, avail):  # type: ignore[no-untyped-def]
        return self._bank(self._input_row(W, avail)), np.full(len(W), -1)

    def predict_one(self, W, avail):  # type: ignore[no-untyped-def]
        return self._bank.one(self._input_row(W[None], avail[None])[0]), -1

    def to_arrays(self):  # type: ignore[no-untyped-def]
        a: dict[str, NDArray[Any]] = {"y_mean": self.y_mean_, "y_std": self.y_std_}
        for i, net in enumerate(self.nets_):
            for j, (Wm, b) in enumerate(zip(net.Ws, net.bs)):
                a[f"n{i}.W{j}"] = Wm.astype(np.float32)
                a[f"n{i}.b{j}"] = b.astype(np.float32)
        return a

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        ym, ys = _need(arrays, cls.name, "y_mean", "y_std")
        # files from before these parameters: MSE loss, point-sampled window
        est = cls(**{"loss": "mse", "lag_pool": "point", **params})
        est.y_mean_, est.y_std_ = ym.astype(np.float64), ys.astype(np.float64)
        nl = len(est.params["hidden"]) + 1
        est.nets_ = []
        for i in range(int(est.params["n_nets"])):
            Ws, bs = [], []
            for j in range(nl):
                Wm, b = _need(arrays, cls.name, f"n{i}.W{j}", f"n{i}.b{j}")
                Ws.append(Wm.astype(np.float64))
                bs.append(b.astype(np.float64))
            if Ws[0].shape[0] != len(est.lags) * 3 * n_sensors + n_sensors:
                raise ModelError(f"limbnet: network {i} does not fit {n_sensors} sensors")
            for j in range(1, nl):
                if Ws[j].shape[0] != Ws[j - 1].shape[1] or bs[j].shape[0] != Ws[j].shape[1]:
                    raise ModelError(f"limbnet: network {i} layer {j} shapes disagree")
            if Ws[-1].shape[1] != ym.shape[0]:
                raise ModelError(f"limbnet: network {i} output does not fit the pose size")
            est.nets_.append(_MLP(Ws, bs))
        est._fold()
        return est


#: LimbHeads' limb-network weight per joint, from ``tools/cv-model --mirror --speeds 0.8,1.25
#: --tune-alpha`` (left and right tied; the minimum of the error curves averaged over training
#: seeds 0 and 1; joints not named here get ``alpha``)
DEFAULT_ALPHA_PER_JOINT: dict[str, float] = {
    "Shoulder_L": 0.1, "UpperArm_L": 0.4, "LowerArm_L": 1.0, "Hand_L": 0.2,
    "Shoulder_R": 0.1, "UpperArm_R": 0.4, "LowerArm_R": 1.0, "Hand_R": 0.2,
    "UpperLeg_L": 0.7, "LowerLeg_L": 1.0, "Foot_L": 0.8,
    "UpperLeg_R": 0.7, "LowerLeg_R": 1.0, "Foot_R": 0.8,
}
#: limbheads: the training mean pose's weight per joint (``prior_per_joint``), chosen on the
#: cross-validation (``tools/cv-model --tune-prior``, seeds 0 and 1): the joints no sensor sits
#: on, whose networks' estimate is barely better than the mean pose, are pulled towards it
DEFAULT_PRIOR_PER_JOINT: dict[str, float] = {
    "Hips": 0.3, "Spine": 0.1, "Chest": 0.1, "Neck": 0.4, "Hand_L": 0.2, "Hand_R": 0.2,
}


class LimbHeads(LimbNet):
    """LimbNet plus one small network per limb, blended into that limb's joints.

    Each limb network sees its own two sensors over the whole 0.5 s window, every sensor at lag
    0 (the rest of the body as context) and the availability bits, and predicts only its limb's
    joints (shoulder/upper arm/forearm/hand, or thigh/shin/foot). A limb's motion is thereby
    learnt apart from what the other limbs did in the same takes, so new combinations (waving
    while walking) are predicted from the limb's own evidence; the global ensemble keeps the
    torso and the coupling. Output for a limb's joints: ``(1 - alpha) * global + alpha * limb``,
    ``limb`` the mean of the limb's ``limb_nets`` networks (different seeds and noise draws).

    ``alpha_per_joint`` overrides ``alpha`` joint by joint. The defaults were chosen by 3-fold
    cross-validation over the training clips (``tools/cv-model --tune-alpha``): the segments
    that carry a sensor's own evidence (forearm, shin) are best from the limb networks alone,
    the thigh, foot and upper arm mostly from them, while the shoulder and the hand (no sensor
    of their own, mostly posture prior) are best from the global ensemble. Blending is after
    training, so it changes no network.

    Its networks, global and limb, train with a learning rate of 1e-3 instead of
    ``limbnet``'s 2e-3: 0.03° lower on the cross-validation (docs/model.md).
    """

    name = "limbheads"
    #: sensor-name prefixes of each limb (Wii Remote, Nunchuk) and the joints it predicts
    LIMBS: ClassVar[tuple[tuple[tuple[str, str], tuple[str, ...]], ...]] = (
        (("forearm_l", "upperarm_l"), ("Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L")),
        (("forearm_r", "upperarm_r"), ("Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R")),
        (("shin_l", "thigh_l"), ("UpperLeg_L", "LowerLeg_L", "Foot_L")),
        (("shin_r", "thigh_r"), ("UpperLeg_R", "LowerLeg_R", "Foot_R")),
    )

    @classmethod
    def defaults(cls):  # type: ignore[no-untyped-def]
        return {**LimbNet.defaults(), "lr": 1e-3, "limb_hidden": [128, 128], "alpha": 0.5,
                "alpha_per_joint": dict(DEFAULT_ALPHA_PER_JOINT),
                "prior_per_joint": dict(DEFAULT_PRIOR_PER_JOINT),
                "limb_augment": "fixed", "limb_nets": 2,
                "sensor_names": [], "joint_names": []}

    def _limb_plan(self, s: int) -> list[tuple[NDArray[np.intp], NDArray[np.intp]]]:
        """(sensor indices, pose-vector columns) per limb whose sensors the model uses."""
        sensors = list(self.params["sensor_names"])
        joints = list(self.params["joint_names"])
        if len(sensors) != s or not joints:
            raise ModelError("limbheads needs the sensor and joint names (set by train_model)")
        plan = []
        for own, limb_joints in self.LIMBS:
            idx = [sensors.index(n) for n in own if n in sensors]
            if not idx or not all(j in joints for j in limb_joints):
                continue
            cols = [4 * joints.index(j) + k for j in limb_joints for k in range(4)]
            plan.append((np.array(idx, dtype=np.intp), np.array(cols, dtype=np.intp)))
        return plan

    def _limb_slots(self) -> list[tuple[NDArray[np.intp], NDArray[np.intp]]]:
        """The plan entry of each limb network (``limb_nets`` per limb, limb-major)."""
        k = int(self.params["limb_nets"])
        if k < 1:
            raise ModelError(f"limbheads: limb_nets must be >= 1, got {k}")
        return [entry for entry in self.plan_ for _ in range(k)]

    def _limb_src(self, own: NDArray[np.intp], s: int) -> NDArray[np.intp]:
        """The columns of the network input row (``_inputs``) a limb network reads, in its
        input order: its own sensors over the whole window (lag-major), every sensor at lag 0,
        the availability bits. Training gathers them and so does the inference bank."""
        L, d = len(self.lags), 3 * s
        oc = np.sort(np.concatenate([3 * own + k for k in range(3)]))
        return np.concatenate([(np.arange(L)[:, None] * d + oc).reshape(-1), np.arange(d),
                               L * d + np.arange(s)]).astype(np.intp)

    def fit(self, W, Y, clip, rng, progress=None, sample_weight=None):  # type: ignore[no-untyped-def]
        p = self.params
        n, L, d = W.shape
        s = d // 3
        self.plan_ = self._limb_plan(s)
        self._alpha_columns()  # refuse bad blend weights before training, not after
        self._prior_columns()
        E, k_glob, k_limb = self._rounds(), int(p["n_nets"]), len(self._limb_slots())
        total = (k_glob + k_limb) * E

        def glob_progress(i: int, _n: int, msg: str) -> None:
            if progress:
                progress(i, total, msg)

        super().fit(W, Y, clip, rng, glob_progress, sample_weight)
        ctrl = np.arange(s) // 2
        nunchuk = (np.arange(s) % 2) == 1
        n_ctrl = int(ctrl.max()) + 1
        pc, pn, sd = float(p["p_drop_controller"]), float(p["p_drop_nunchuk"]), float(p["noise_sd"])
        self.limb_nets_: list[_MLP] = []
        self.limb_scale_: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        for j, (own, cols) in enumerate(self._limb_slots()):
            def limb_progress(e: int, _E: int, j: int = j) -> None:
                if progress:
                    progress((k_glob + j) * E + e - 1, total,
                             f"limb net {j + 1}/{k_limb} epoch {e}/{E}")
            src = self._limb_src(own, s)
            n_data = len(src) - s  # the columns before the availability bits
            if p["limb_augment"] == "batch":
                Xl = self._inputs(W, np.ones((n, s), bool))[:, src]
                aug = _sensor_augment(src[:n_data] % d, s, p, self.input_scaler)
            else:  # "fixed": one draw of noise and dropout for the whole run (version 1)
                Wn = W + 0.0
                m = len(Wn)
                Wn += rng.normal(0.0, sd, Wn.shape)
                drop = ((rng.random((m, n_ctrl)) < pc)[:, ctrl]
                        | ((rng.random((m, s)) < pn) & nunchuk))
                keep = ~drop
                Wn *= np.repeat(keep, 3, axis=1)[:, None, :]
                # the columns of self._inputs(Wn, keep)[:, src], without building all of it
                Xl = np.concatenate([Wn.reshape(m, -1)[:, src[:n_data]],
                                     keep[:, src[n_data:] - L * d].astype(np.float64)], axis=1)
                del Wn
                aug = None
            Yl = Y[:, cols]
            ym, ys = Yl.mean(axis=0), max(float(np.sqrt(np.mean(Yl.var(axis=0)))), 1e-3)
            net = _MLP.train(Xl, (Yl - ym) / ys, tuple(p["limb_hidden"]), int(p["epochs"]),
                             float(p["lr"]), int(p["batch"]), float(p["weight_decay"]), rng,
                             aug, limb_progress, loss=str(p["loss"]), steps=int(p["steps"]),
                             sample_weight=sample_weight)
            net.Ws = [w.astype(np.float32).astype(np.float64) for w in net.Ws]
            net.bs = [b.astype(np.float32).astype(np.float64) for b in net.bs]
            self.limb_nets_.append(net)
            self.limb_scale_.append((ym, np.full(len(cols), ys)))
        self._fold()
        return self

    def _fold(self) -> None:
        """One bank for the global ensemble and the limb networks: each limb network reads the
        input columns it was trained on (its own-sensor window, every sensor at lag 0, the
        availability bits); on a limb's columns the global output is weighted by
        ``1 - alpha`` and the limb network's by ``alpha``; then every joint is pulled towards
        the training mean pose by its ``prior_per_joint`` weight ``w``:
        ``(1 - w) * networks + w * mean``."""
        prior = self._prior_columns()
        limbs = bool(getattr(self, "limb_nets_", None))  # not while the global nets train/load
        alpha = self._alpha_columns() if limbs else np.zeros(len(self.y_mean_))
        n_in = self.nets_[0].Ws[0].shape[0]
        s = n_in // (3 * len(self.lags) + 1)
        const, units = self._units((1.0 - alpha) * (1.0 - prior))
        const = const + prior * self.y_mean_
        alpha = alpha * (1.0 - prior) / int(self.params["limb_nets"])  # limb nets are averaged
        limb_units = zip(self._limb_slots(), self.limb_nets_, self.limb_scale_) if limbs else []
        for (own, cols), net, (ym, ys) in limb_units:
            a = alpha[cols]
            units.append(([*net.Ws[:-1], net.Ws[-1] * ys * a],
                          [*net.bs[:-1], (net.bs[-1] * ys + ym) * a], cols,
                          self._limb_src(own, s)))
        self._bank = _NetBank(n_in, const, units)

    def _prior_columns(self) -> NDArray[np.float64]:
        """The mean pose's weight per pose-vector column: the joint's ``prior_per_joint`` entry,
        0 for the joints it does not name."""
        names = list(self.params["joint_names"])
        return self._joint_columns("prior_per_joint", 0.0, set(names), "joint",
                                   range(len(names)))

    def _alpha_columns(self) -> NDArray[np.float64]:
        """The limb networks' weight per pose-vector column: ``alpha``, or the joint's entry in
        ``alpha_per_joint``, on every limb joint; 0 elsewhere (the global ensemble alone)."""
        limb_joints = {j for _own, limb in self.LIMBS for j in limb}
        used = sorted({int(c) // 4 for _own, cols in self.plan_ for c in cols})
        return self._joint_columns("alpha_per_joint", float(self.params["alpha"]), limb_joints,
                                   "limb joint", used)

    def _joint_columns(self, key: str, default: float, allowed: set[str], what: str,
                       joints_used: Any) -> NDArray[np.float64]:
        """A per-joint weight mapping (``params[key]``) as one weight per pose-vector column:
        the entry (or ``default``) on the joints ``joints_used`` (indices), 0 elsewhere; names
        outside ``allowed`` and weights outside [0, 1] are refused."""
        joints = list(self.params["joint_names"])
        per_joint = dict(self.params.get(key) or {})
        unknown = set(per_joint) - allowed
        if unknown:
            raise ModelError(f"limbheads: {key} names no {what}: {sorted(unknown)}")
        w = np.zeros(4 * len(joints))
        for j in joints_used:
            v = float(per_joint.get(joints[j], default))
            if not 0.0 <= v <= 1.0:
                raise ModelError(f"limbheads: {key}: the weight of {joints[j]} must be within "
                                 f"[0, 1], got {v}")
            w[4 * j:4 * j + 4] = v
        return w

    def to_arrays(self):  # type: ignore[no-untyped-def]
        a = super().to_arrays()
        for i, (net, (ym, ys)) in enumerate(zip(self.limb_nets_, self.limb_scale_)):
            for j, (Wm, b) in enumerate(zip(net.Ws, net.bs)):
                a[f"l{i}.W{j}"] = Wm.astype(np.float32)
                a[f"l{i}.b{j}"] = b.astype(np.float32)
            a[f"l{i}.ym"], a[f"l{i}.ys"] = ym, ys
        return a

    @classmethod
    def from_arrays(cls, arrays, params, n_sensors):  # type: ignore[no-untyped-def]
        # files written before these parameters existed: one network per limb, MSE, one alpha
        params = {"limb_nets": 1, "loss": "mse", "alpha_per_joint": {}, "prior_per_joint": {},
                  **params}
        est = super().from_arrays(arrays, params, n_sensors)
        est.plan_ = est._limb_plan(n_sensors)
        nl = len(est.params["limb_hidden"]) + 1
        est.limb_nets_, est.limb_scale_ = [], []
        for i, (own, cols) in enumerate(est._limb_slots()):
            Ws, bs = [], []
            for j in range(nl):
                Wm, b = _need(arrays, cls.name, f"l{i}.W{j}", f"l{i}.b{j}")
                Ws.append(Wm.astype(np.float64))
                bs.append(b.astype(np.float64))
            n_in = len(est.lags) * 3 * len(own) + 3 * n_sensors + n_sensors
            if Ws[0].shape[0] != n_in or Ws[-1].shape[1] != len(cols):
                raise ModelError(f"limbheads: limb network {i} does not fit the sensors/joints")
            ym, ys = _need(arrays, cls.name, f"l{i}.ym", f"l{i}.ys")
            est.limb_nets_.append(_MLP(Ws, bs))
            est.limb_scale_.append((ym.astype(np.float64), ys.astype(np.float64)))
        est._fold()
        return est


LimbHeads.default_cutoff_hz = 4.0  # type: ignore[attr-defined]
#: live: the highest cutoff (1 Hz grid) whose causal output stays as smooth as the mocap on the
#: cross-validation (``tools/cv-model --live``: jitter ratio 0.97 at 5 Hz, 1.34 at 6 Hz; 4 Hz
#: lags 13 ms more and is 0.19° less accurate live)
LimbHeads.default_causal_cutoff_hz = 5.0  # type: ignore[attr-defined]
MeanPose.default_cutoff_hz = 0.0  # type: ignore[attr-defined]
RidgePose.default_cutoff_hz = 6.0  # type: ignore[attr-defined]
KNNPose.default_cutoff_hz = 6.0  # type: ignore[attr-defined]
Xie2008.default_cutoff_hz = 3.0  # type: ignore[attr-defined]
LimbNet.default_cutoff_hz = 4.0  # type: ignore[attr-defined]

METHODS: dict[str, type[PoseMethod]] = {
    "limbnet": LimbNet,
    "limbheads": LimbHeads,
    "xie2008": Xie2008,
    "mean": MeanPose,
    "ridge": RidgePose,
    "knn": KNNPose,
}
