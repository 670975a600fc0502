"""PCA: minimal component count for the variance target, exact reconstruction, degenerate data."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.model.pca import PCA


def spectrum_data(n: int = 300, d: int = 20, seed: int = 0) -> np.ndarray:
    """Correlated data with a decaying spectrum."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    return (rng.normal(size=(n, d)) * 0.6 ** np.arange(d)) @ Q.T + rng.normal(size=d)


@pytest.mark.parametrize("variance", [0.5, 0.9, 0.99, 0.999])
def test_keeps_target_variance_with_the_fewest_components(variance):
    X = spectrum_data()
    pca = PCA(variance=variance).fit(X)
    eig = np.sort(np.linalg.eigvalsh(np.cov(X, rowvar=False)))[::-1]
    cum = np.cumsum(eig) / eig.sum()
    k = pca.n_components_
    assert cum[k - 1] >= variance - 1e-12
    assert k == 1 or cum[k - 2] < variance
    assert pca.explained_variance_ratio_.sum() >= variance - 1e-12
    np.testing.assert_allclose(pca.explained_variance_, eig[:k], rtol=1e-8)
    np.testing.assert_allclose(pca.components_ @ pca.components_.T, np.eye(k), atol=1e-12)
    assert pca.components_.shape == (k, 20) and pca.mean_.shape == (20,)


def test_exact_reconstruction_of_rank_deficient_data():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(50, 4)) @ rng.normal(size=(4, 30)) + 3.0
    pca = PCA(variance=1.0).fit(X)
    assert pca.n_components_ == 4
    np.testing.assert_allclose(pca.inverse_transform(pca.transform(X)), X, atol=1e-10)
    assert PCA().fit(X).n_components_ <= 4


def test_fewer_samples_than_features():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(5, 72))
    pca = PCA(variance=1.0).fit(X)
    assert pca.n_components_ == 4  # n - 1 directions after centring
    np.testing.assert_allclose(pca.inverse_transform(pca.transform(X)), X, atol=1e-10)


@pytest.mark.parametrize("n", [1, 7])
def test_degenerate_cluster_gives_zero_components(n):
    X = np.tile(np.arange(6.0), (n, 1))
    pca = PCA().fit(X)
    assert pca.n_components_ == 0
    assert pca.components_.shape == (0, 6)
    Z = pca.transform(X)
    assert Z.shape == (n, 0)
    np.testing.assert_array_equal(pca.inverse_transform(Z), X)
    np.testing.assert_array_equal(pca.inverse_transform(np.zeros(0)), np.arange(6.0))


def test_max_components_caps_and_single_frames():
    X = spectrum_data()
    pca = PCA(variance=0.999, max_components=2).fit(X)
    assert pca.n_components_ == 2
    z = pca.transform(X[3])
    assert z.shape == (2,)
    np.testing.assert_allclose(z, pca.transform(X[3:4])[0])
    assert pca.inverse_transform(z).shape == (20,)


def test_sign_is_deterministic():
    X = spectrum_data()
    a, b = PCA().fit(X), PCA().fit(X.copy())
    np.testing.assert_array_equal(a.components_, b.components_)
    idx = np.argmax(np.abs(a.components_), axis=1)
    assert np.all(a.components_[np.arange(a.n_components_), idx] > 0)


def test_errors():
    X = spectrum_data()
    for bad in [dict(variance=0.0), dict(variance=1.5), dict(max_components=-1)]:
        with pytest.raises(ValueError, match="expected"):
            PCA(**bad).fit(X)
    pca = PCA().fit(X)
    with pytest.raises(ValueError, match="expected 20 features, got 3"):
        pca.transform(X[:, :3])
    with pytest.raises(ValueError, match="expected"):
        pca.inverse_transform(np.zeros((2, pca.n_components_ + 1)))
    with pytest.raises(ValueError, match="finite"):
        PCA().fit(np.full((3, 3), np.nan))
