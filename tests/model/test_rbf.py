"""GaussianRBF: interpolation, smoothness, dynamic widths, ridge rule, mean fallback, shapes."""

from __future__ import annotations

import time

import numpy as np
import pytest

from wiimocapd.model.rbf import GaussianRBF, dynamic_sigmas, farthest_point_indices


def scattered(n: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 2))
    Y = np.c_[np.sin(3 * X[:, 0]), X[:, 1] ** 2, X.sum(axis=1)]
    return X, Y


def test_interpolates_distinct_centres_as_ridge_goes_to_zero():
    X, Y = scattered()
    rbf = GaussianRBF(ridge=0.0).fit(X, Y)
    assert np.abs(rbf.predict(X) - Y).max() < 1e-6
    tiny = GaussianRBF(ridge=1e-14).fit(X, Y)
    assert np.abs(tiny.predict(X) - Y).max() < 1e-6


def test_smooth_between_centres():
    x = np.linspace(0, 2 * np.pi, 30)[:, None]
    rbf = GaussianRBF(ridge=1e-8).fit(x, np.sin(x))
    mid = (x[:-1] + x[1:]) / 2
    pred = rbf.predict(mid)
    assert np.abs(pred - np.sin(mid)).max() < 0.02
    dense = np.linspace(0, 2 * np.pi, 600)[:, None]
    assert np.abs(rbf.predict(dense)).max() < 1.05  # no overshoot between nodes


def test_sigma_is_larger_in_sparse_regions():
    rng = np.random.default_rng(1)
    dense = rng.uniform(0, 1, size=(40, 1))
    sparse = rng.uniform(10, 40, size=(10, 1))
    X = np.vstack([dense, sparse])
    rbf = GaussianRBF(k_sigma=3).fit(X, X)
    assert rbf.sigmas_[40:].min() > 5 * rbf.sigmas_[:40].max()
    np.testing.assert_allclose(GaussianRBF(k_sigma=3, sigma_scale=2.0).fit(X, X).sigmas_,
                               2 * rbf.sigmas_)


def test_sigma_rule_on_a_grid_and_duplicates():
    grid = np.arange(5.0)[:, None]
    # k=1: nearest other point is 1 away everywhere
    np.testing.assert_allclose(dynamic_sigmas(grid, 1, 1.0), 1.0)
    # k=2: the end points average 1 and 2
    np.testing.assert_allclose(dynamic_sigmas(grid, 2, 1.0), [1.5, 1, 1, 1, 1.5])
    dup = np.vstack([np.zeros((8, 2)), np.eye(2)])
    s = dynamic_sigmas(dup, 3, 1.0)
    assert np.all(s > 0)
    assert np.all(dynamic_sigmas(np.zeros((4, 3)), 2, 1.5) == 1.5)
    assert np.all(dynamic_sigmas(np.ones((1, 3)), 5, 1.0) == 1.0)
    Y = np.r_[np.zeros(8), 1.0, 2.0][:, None]
    pred = GaussianRBF().fit(dup, Y).predict(dup)
    assert np.isfinite(pred).all()


def test_weights_follow_the_scale_invariant_ridge_formula():
    X, Y = scattered(30, seed=2)
    lam = 1e-2
    rbf = GaussianRBF(ridge=lam).fit(X, Y)
    phi = rbf._design(X)
    g = phi.T @ phi
    mu = lam * np.trace(g) / phi.shape[1]
    W = np.linalg.solve(g + mu * np.eye(len(g)), phi.T @ (Y - Y.mean(axis=0)))
    np.testing.assert_allclose(rbf.weights_, W, rtol=1e-8, atol=1e-10)
    assert rbf.ridge_penalty_ == pytest.approx(mu)
    # same relative ridge on a target scaled by 1000 gives the scaled prediction
    big = GaussianRBF(ridge=lam).fit(X, 1000 * Y)
    np.testing.assert_allclose(big.predict(X), 1000 * rbf.predict(X), rtol=1e-9)


def test_far_from_centres_falls_back_to_the_mean():
    X, Y = scattered()
    far = np.full((1, 2), 1e3)
    np.testing.assert_allclose(GaussianRBF().fit(X, Y).predict(far)[0], Y.mean(axis=0))
    np.testing.assert_allclose(GaussianRBF(fit_intercept=False).fit(X, Y).predict(far)[0], 0.0)


def test_max_centres_uses_farthest_points():
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal(size=(200, 2)) * 0.1, [[50.0, 50.0]]])
    Y = X[:, :1] * 2
    rbf = GaussianRBF(max_centres=10, random_state=4).fit(X, Y)
    assert rbf.centres_.shape == (10, 2)
    assert len(set(rbf.centre_indices_.tolist())) == 10
    assert 200 in rbf.centre_indices_  # the isolated point is always picked
    np.testing.assert_array_equal(rbf.centres_, X[rbf.centre_indices_])
    again = GaussianRBF(max_centres=10, random_state=4).fit(X, Y)
    np.testing.assert_array_equal(again.centre_indices_, rbf.centre_indices_)
    line = np.arange(10.0)[:, None]
    idx = farthest_point_indices(line, 3, np.random.default_rng(0))
    first = int(idx[0])
    assert idx[1] == (0 if first >= 5 else 9)  # the end farthest from the random start


def test_single_frame_matches_batch_and_is_fast():
    rng = np.random.default_rng(5)
    X, Y = rng.normal(size=(63, 24)), rng.normal(size=(63, 7))
    rbf = GaussianRBF().fit(X, Y)
    Q = X[:10] + 0.05
    np.testing.assert_allclose(np.array([rbf.predict(q) for q in Q]), rbf.predict(Q), atol=1e-12)
    assert rbf.predict(Q[0]).shape == (7,)
    t0 = time.perf_counter()
    for _ in range(500):
        rbf.predict(Q[0])
    assert (time.perf_counter() - t0) / 500 < 1e-3  # generous bound: ~10 µs expected


def test_shapes_and_errors():
    X, Y = scattered()
    with pytest.raises(ValueError, match=r"expected a 2-D .* got shape \(40,\)"):
        GaussianRBF().fit(X, Y[:, 0])
    with pytest.raises(ValueError, match="expected 40 rows"):
        GaussianRBF().fit(X, Y[:-1])
    with pytest.raises(ValueError, match="finite"):
        GaussianRBF().fit(np.where(X > 0.9, np.nan, X), Y)
    for bad in [dict(k_sigma=0), dict(sigma_scale=0.0), dict(ridge=-1.0), dict(max_centres=0),
                dict(fit_intercept="yes")]:
        with pytest.raises(ValueError, match="expected"):
            GaussianRBF(**bad).fit(X, Y)
    rbf = GaussianRBF().fit(X, Y)
    with pytest.raises(ValueError, match="expected 2 features, got 3"):
        rbf.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="expected a frame of 2 features"):
        rbf.predict(np.zeros(3))
    with pytest.raises(ValueError, match="expected shape"):
        rbf.predict(np.zeros((1, 1, 2)))
    assert rbf.predict(np.zeros((0, 2))).shape == (0, 3)
