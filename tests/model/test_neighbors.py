"""KNNRegressor on hand-checkable data."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.model.neighbors import KNNRegressor

X = np.array([[0.0], [1.0], [2.0], [10.0]])
Y = np.array([[0.0, 1.0], [10.0, 1.0], [20.0, 1.0], [100.0, 1.0]])


def test_distance_and_uniform_weights_on_known_data():
    knn = KNNRegressor(k=2).fit(X, Y)
    # neighbours 0 (d=.25) and 1 (d=.75): weights 4 and 4/3 -> 10*(4/3)/(16/3) = 2.5
    np.testing.assert_allclose(knn.predict([0.25]), [2.5, 1.0])
    np.testing.assert_allclose(KNNRegressor(k=2, weights="uniform").fit(X, Y).predict([0.25]),
                               [5.0, 1.0])


def test_exact_hits_return_the_stored_target():
    knn = KNNRegressor(k=3).fit(X, Y)
    np.testing.assert_array_equal(knn.predict(X), Y)


def test_predict_with_neighbours_matches_brute_force():
    rng = np.random.default_rng(0)
    Xr, Yr = rng.normal(size=(100, 5)), rng.normal(size=(100, 3))
    Q = rng.normal(size=(7, 5))
    knn = KNNRegressor(k=4).fit(Xr, Yr)
    pred, idx, dist = knn.predict_with_neighbours(Q)
    D = np.linalg.norm(Q[:, None, :] - Xr[None], axis=2)
    np.testing.assert_array_equal(idx, np.argsort(D, axis=1)[:, :4])
    np.testing.assert_allclose(dist, np.sort(D, axis=1)[:, :4])
    w = 1 / dist
    np.testing.assert_allclose(pred, np.einsum("nk,nkt->nt", w / w.sum(1, keepdims=True), Yr[idx]))
    p1, i1, d1 = knn.predict_with_neighbours(Q[0])
    assert p1.shape == (3,) and i1.shape == (4,) and d1.shape == (4,)


def test_k_is_clipped_and_k1_has_2d_shapes():
    knn = KNNRegressor(k=50).fit(X, Y)
    assert knn.n_neighbors_ == 4
    _, idx, _ = KNNRegressor(k=1).fit(X, Y).predict_with_neighbours(X[:2] + 0.1)
    assert idx.shape == (2, 1)


def test_feature_weights_scale_the_distance():
    Xf = np.array([[0.0, 0.0], [1.0, 100.0]])
    Yf = np.array([[0.0], [1.0]])
    q = np.array([0.9, 0.0])
    assert KNNRegressor(k=1).fit(Xf, Yf).predict(q)[0] == 0.0
    knn = KNNRegressor(k=1, feature_weights=[1.0, 0.0]).fit(Xf, Yf)
    assert knn.predict(q)[0] == 1.0
    np.testing.assert_array_equal(knn.feature_scale_, [1.0, 0.0])


def test_errors():
    for bad in [dict(k=0), dict(weights="gaussian"), dict(feature_weights=[1.0, 2.0]),
                dict(feature_weights=[-1.0])]:
        with pytest.raises(ValueError, match="expected"):
            KNNRegressor(**bad).fit(X, Y)
    knn = KNNRegressor().fit(X, Y)
    with pytest.raises(ValueError, match="expected 1 features, got 2"):
        knn.predict(np.zeros((3, 2)))
