"""The paper's method [XIE §5]: MDL Gaussian mixture on poses, PCA and Gaussian RBF per cluster."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError
from wiimocapd.layout import SensorLayout
from wiimocapd.model.gmm import MDLGaussianMixture
from wiimocapd.model.methods.base import (
    PoseMethod,
    Progress,
    availability_groups,
    need_arrays,
    register_method,
)
from wiimocapd.model.pca import PCA
from wiimocapd.model.rbf import GaussianRBF

__all__ = ["Xie2008"]


@register_method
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
    default_cutoff_hz: ClassVar[float] = 3.0

    def __init__(self, max_clusters: int = 100, subsample: int = 4, alpha: float = 0.1,
                 variance: float = 0.99, k_sigma: int = 5, sigma_scale: float = 1.0,
                 ridge: float = 1e-3, max_centres: int = 300, min_frames: int = 10,
                 random_state: int | None = None) -> None:
        self.max_clusters = max_clusters
        self.subsample = subsample
        self.alpha = alpha
        self.variance = variance
        self.k_sigma = k_sigma
        self.sigma_scale = sigma_scale
        self.ridge = ridge
        self.max_centres = max_centres
        self.min_frames = min_frames
        self.random_state = random_state

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> Xie2008:
        import warnings

        rng = self._rng()
        Z = W[:, 0]
        sub = np.arange(0, len(Y), int(self.subsample))
        if progress:
            progress(0, 3, f"gmcluster on {len(sub)} frames from {self.max_clusters} clusters")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gmm = MDLGaussianMixture(max_clusters=int(self.max_clusters),
                                     covariance_type="diagonal", alpha=float(self.alpha)
                                     ).fit(Y[sub])
        self.gmm_k_ = int(gmm.n_clusters_)
        self.gmm_start_ = int(gmm.start_clusters_)
        labels = np.asarray(gmm.predict(Y))
        ks = [k for k in range(gmm.n_clusters_) if np.count_nonzero(labels == k) >= 1]
        means = np.stack([Z[labels == k].mean(axis=0) for k in ks])
        counts = np.array([np.count_nonzero(labels == k) for k in ks])
        small = counts < int(self.min_frames)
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
            pca = PCA(variance=float(self.variance)).fit(Y[rows])
            self.pcas_.append(pca)
            cm.append(Z[rows].mean(axis=0))
            if pca.n_components_ == 0 or rows.sum() < 2:
                self.rbfs_.append(None)
                continue
            rbf = GaussianRBF(k_sigma=int(self.k_sigma), sigma_scale=float(self.sigma_scale),
                              ridge=float(self.ridge), max_centres=int(self.max_centres),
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

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        Z = W[:, 0]
        n = len(Z)
        out = np.empty((n, self.pcas_[0].mean_.shape[0]))
        cl = np.empty(n, dtype=np.int64)
        for key, rows in availability_groups(avail):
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

    def to_arrays(self) -> dict[str, NDArray[Any]]:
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
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> Xie2008:
        sm, g = need_arrays(arrays, cls.name, "sensor_means", "gmm")
        if sm.ndim != 2 or sm.shape[1] != 3 * n_sensors:
            raise ModelError(f"xie2008: sensor means do not fit {n_sensors} sensors")
        est = cls.from_params(params)
        est.sensor_means_ = sm.astype(np.float64)
        est.gmm_k_, est.gmm_start_ = int(g[0]), int(g[1])
        est.pcas_, est.rbfs_ = [], []
        for i in range(len(sm)):
            pa = {k.split(".", 2)[2]: v for k, v in arrays.items() if k.startswith(f"c{i}.pca.")}
            ra = {k.split(".", 2)[2]: v for k, v in arrays.items() if k.startswith(f"c{i}.rbf.")}
            pca = PCA.from_arrays(pa, {"variance": est.variance, "max_components": None})
            est.pcas_.append(pca)
            if ra:
                rbf = GaussianRBF.from_arrays(ra, {
                    "k_sigma": est.k_sigma, "sigma_scale": est.sigma_scale, "ridge": est.ridge,
                    "max_centres": est.max_centres, "random_state": 0, "fit_intercept": True})
                if rbf.n_features_in_ != 3 * n_sensors or rbf.n_targets_ != pca.n_components_:
                    raise ModelError(f"xie2008: cluster {i}: RBF and PCA shapes disagree")
                est.rbfs_.append(rbf)
            else:
                est.rbfs_.append(None)
        return est
