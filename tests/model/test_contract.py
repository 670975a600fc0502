"""The sklearn-style estimator contract (STYLE §5), checked for every estimator."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.errors import ModelError, NotFittedError
from wiimocapd.model import PCA, GaussianRBF, KNNRegressor, MDLGaussianMixture

RNG = np.random.default_rng(0)
X = np.vstack([RNG.normal(size=(60, 3)), RNG.normal(size=(60, 3)) + 6.0])
Y = np.c_[X[:, 0] ** 2, np.sin(X[:, 1])]

# (class, non-default params, methods needing a fit, fitted attributes, a bad hyperparameter)
CASES = [
    (MDLGaussianMixture,
     dict(max_clusters=5, covariance_type="full", alpha=0.2, whiten=False, verbose=False,
          n_clusters="auto"),
     ("predict", "predict_proba", "score_samples"),
     ("n_clusters_", "weights_", "means_", "covariances_", "mdl_path_", "mdl_", "labels_",
      "start_clusters_", "n_features_in_"),
     dict(alpha=2.0)),
    (PCA, dict(variance=0.9, max_components=2), ("transform", "inverse_transform"),
     ("mean_", "components_", "explained_variance_", "explained_variance_ratio_",
      "n_components_", "n_features_in_"),
     dict(variance=0.0)),
    (GaussianRBF,
     dict(k_sigma=3, sigma_scale=1.5, ridge=1e-2, max_centres=50, random_state=7,
          fit_intercept=True),
     ("predict",),
     ("centres_", "centre_indices_", "sigmas_", "weights_", "intercept_", "ridge_penalty_",
      "n_features_in_", "n_targets_"),
     dict(ridge=-1.0)),
    (KNNRegressor, dict(k=4, weights="uniform", feature_weights=np.array([1.0, 0.5, 2.0])),
     ("predict", "predict_with_neighbours"),
     ("X_fit_", "Y_fit_", "feature_scale_", "n_neighbors_", "n_features_in_", "n_targets_"),
     dict(k=0)),
]
IDS = [c[0].__name__ for c in CASES]


@pytest.fixture(params=CASES, ids=IDS)
def case(request):
    return request.param


def test_init_stores_params_unchanged(case):
    cls, params, *_ = case
    est = cls(**params)
    for key, value in params.items():
        assert getattr(est, key) is value
    got = est.get_params()
    assert set(got) == set(params) and all(got[k] is params[k] for k in params)
    assert set(vars(est)) == set(params)  # nothing else, in particular nothing learned
    assert repr(est).startswith(cls.__name__ + "(")


def test_defaults_construct_without_validation(case):
    cls, *_ , bad = case
    cls()
    cls(**bad)  # validation happens in fit, never in __init__


def test_fit_returns_self_and_sets_fitted_attrs_only_then(case):
    cls, params, _, fitted, _ = case
    est = cls(**params)
    assert not [a for a in vars(est) if a.endswith("_")]
    assert est.fit(X, Y) is est
    for attr in fitted:
        assert attr in vars(est), attr
    assert all(getattr(est, k) is v for k, v in params.items())  # fit never rewrites params


def test_methods_before_fit_raise_not_fitted(case):
    cls, params, methods, _, _ = case
    est = cls(**params)
    for name in methods:
        with pytest.raises(NotFittedError, match="not fitted"):
            getattr(est, name)(X[:2, :2] if name == "inverse_transform" else X)
    with pytest.raises(NotFittedError, match="not fitted"):
        est.to_arrays()
    assert issubclass(NotFittedError, ModelError) and issubclass(NotFittedError, AttributeError)


def test_bad_hyperparameter_raises_value_error_at_fit(case):
    cls, params, _, _, bad = case
    with pytest.raises(ValueError, match="expected"):
        cls(**{**params, **bad}).fit(X, Y)


def test_bad_shapes_raise_value_error(case):
    cls, params, methods, _, _ = case
    with pytest.raises(ValueError, match="expected"):
        cls(**params).fit(X[:, 0], Y)
    est = cls(**params).fit(X, Y)
    name = methods[0]
    with pytest.raises(ValueError, match="expected 3 features, got 4"):
        getattr(est, name)(np.zeros((2, 4)))


def test_refit_is_deterministic_and_state_round_trips(case):
    cls, params, methods, _, _ = case
    a, b = cls(**params).fit(X, Y), cls(**params).fit(X, Y)
    sa, sb = a.to_arrays(), b.to_arrays()
    assert set(sa) == set(sb)
    for key in sa:
        assert isinstance(sa[key], np.ndarray) and sa[key].dtype.kind in "biuf", key
        np.testing.assert_array_equal(sa[key], sb[key])
    c = cls.from_arrays(sa, a.get_params())
    out_a, out_c = getattr(a, methods[0])(X[:5]), getattr(c, methods[0])(X[:5])
    np.testing.assert_array_equal(out_a, out_c)


def test_regressors_require_2d_targets():
    for cls in (GaussianRBF, KNNRegressor):
        with pytest.raises(ValueError, match="reshape"):
            cls().fit(X, Y[:, 0])
