"""MDLGaussianMixture: planted-cluster recovery, Bouman's cap, agreement with gmcluster."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gmcluster import GMModel
from scipy.special import comb

from wiimocapd.errors import CapacityWarning, NotFittedError
from wiimocapd.model.gmm import MDLGaussianMixture, max_start_clusters, params_per_cluster


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """Hubert & Arabie's ARI from the contingency table (1 = identical up to relabelling)."""
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1))
    np.add.at(table, (ai, bi), 1)
    sum_ij = comb(table, 2).sum()
    sum_a = comb(table.sum(axis=1), 2).sum()
    sum_b = comb(table.sum(axis=0), 2).sum()
    expected = sum_a * sum_b / comb(len(a), 2)
    return float((sum_ij - expected) / (0.5 * (sum_a + sum_b) - expected))


def planted(n: int = 600, k: int = 6, m: int = 10, seed: int = 0, shuffle: bool = True):
    """k well-separated diagonal Gaussians in m-D."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-10, 10, size=(k, m))
    scales = rng.uniform(0.3, 1.0, size=(k, m))
    labels = np.repeat(np.arange(k), n // k)
    X = centres[labels] + rng.normal(size=(n, m)) * scales[labels]
    if shuffle:
        p = rng.permutation(n)
        X, labels = X[p], labels[p]
    return X, labels


def test_ari_helper():
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([5, 5, 2, 2])) == pytest.approx(1.0)
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])) < 0.0


@pytest.mark.parametrize("shuffle", [True, False], ids=["shuffled", "time-ordered"])
def test_recovers_planted_clusters(shuffle):
    X, truth = planted(shuffle=shuffle)
    gm = MDLGaussianMixture(max_clusters=15).fit(X)
    assert gm.n_clusters_ == 6
    assert adjusted_rand_index(truth, gm.labels_) >= 0.95
    assert gm.start_clusters_ == 15
    assert gm.weights_.shape == (6,) and gm.weights_.sum() == pytest.approx(1.0)
    assert gm.means_.shape == (6, 10) and gm.covariances_.shape == (6, 10, 10)
    # diagonal type: off-diagonal entries are exactly zero without whitening
    off = gm.covariances_ * (1 - np.eye(10))
    assert np.all(off == 0.0)


def test_mdl_path_has_its_minimum_at_the_chosen_order():
    X, _ = planted()
    gm = MDLGaussianMixture(max_clusters=12).fit(X)
    assert gm.mdl_path_.shape == (12, 2)
    np.testing.assert_array_equal(gm.mdl_path_[:, 0], np.arange(1, 13))
    best = int(gm.mdl_path_[np.argmin(gm.mdl_path_[:, 1]), 0])
    assert best == gm.n_clusters_
    assert gm.mdl_ == pytest.approx(gm.mdl_path_[:, 1].min())


def test_posterior_and_density_match_gmcluster():
    X, _ = planted(n=300, k=3, m=4, seed=1)
    gm = MDLGaussianMixture(max_clusters=6, covariance_type="full").fit(X)
    ref = GMModel(gm.weights_, gm.means_, gm.covariances_)
    np.testing.assert_allclose(gm.predict_proba(X), ref.posterior(X), atol=1e-10)
    np.testing.assert_allclose(gm.score_samples(X), ref.log_density(X), rtol=1e-10)
    np.testing.assert_array_equal(gm.predict(X), ref.classify(X))
    np.testing.assert_array_equal(gm.labels_, gm.predict(X))
    np.testing.assert_allclose(gm.predict_proba(X).sum(axis=1), 1.0)
    assert gm.score(X) == pytest.approx(gm.score_samples(X).mean())


def test_single_frame_inputs():
    X, _ = planted(n=300, k=3, m=4, seed=2)
    gm = MDLGaussianMixture(max_clusters=5).fit(X)
    assert gm.predict(X[7]) == gm.predict(X[7:8])[0]
    assert gm.predict_proba(X[7]).shape == (gm.n_clusters_,)
    assert np.ndim(gm.score_samples(X[7])) == 0


def test_fit_is_deterministic():
    X, _ = planted(n=300, k=3, m=4, seed=3)
    a = MDLGaussianMixture(max_clusters=6).fit(X)
    b = MDLGaussianMixture(max_clusters=6).fit(X)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.labels_, b.labels_)


def test_fixed_order():
    X, _ = planted(n=300, k=3, m=4, seed=4)
    gm = MDLGaussianMixture(max_clusters=6, n_clusters=4).fit(X)
    assert gm.n_clusters_ == 4


def test_whiten_maps_back_to_original_coordinates():
    X, truth = planted(n=300, k=3, m=4, seed=5)
    gm = MDLGaussianMixture(max_clusters=6, whiten=True).fit(X)
    assert gm.n_clusters_ == 3
    assert adjusted_rand_index(truth, gm.labels_) >= 0.95


def test_bouman_cap_numbers_from_the_paper_database():
    assert params_per_cluster(72, "full") == 2701
    assert params_per_cluster(72, "diagonal") == 145
    assert max_start_clusters(5082, 72, "full") == 67
    assert max_start_clusters(5082, 72, "diagonal") == 1261


def test_start_order_is_capped_with_a_warning():
    X, _ = planted(n=40, k=2, m=10, seed=6)
    cap = max_start_clusters(40, 10, "full")
    assert cap == 2
    with pytest.warns(CapacityWarning, match="lowered to 2"):
        gm = MDLGaussianMixture(max_clusters=5, covariance_type="full").fit(X)
    assert gm.start_clusters_ == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MDLGaussianMixture(max_clusters=2, covariance_type="full").fit(X)


def test_too_little_data_and_bad_params():
    with pytest.raises(ValueError, match="expected at least"):
        tiny = np.random.default_rng(0).normal(size=(5, 10))
        MDLGaussianMixture(covariance_type="full").fit(tiny)
    X, _ = planted(n=60, k=2, m=3)
    for bad in [dict(max_clusters=0), dict(covariance_type="spherical"), dict(alpha=0.0),
                dict(alpha=1.5), dict(whiten=1), dict(n_clusters=0), dict(n_clusters=1000)]:
        with pytest.raises(ValueError, match="expected"):
            MDLGaussianMixture(**bad).fit(X)
    with pytest.raises(ValueError, match="expected a 2-D"):
        MDLGaussianMixture().fit(X[:, 0])
    gm = MDLGaussianMixture(max_clusters=3).fit(X)
    with pytest.raises(ValueError, match="expected 3 features, got 2"):
        gm.predict(X[:, :2])
    with pytest.raises(NotFittedError):
        MDLGaussianMixture().predict_proba(X)
