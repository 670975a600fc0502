"""Sensor windows: point-sampled and lag-pooled, clamped at sequence starts."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.errors import ModelError
from wiimocapd.model import features as F
from wiimocapd.model.methods.limbs import LimbNet

LAGS = (0, 3, 6, 10)


def _brute(Z, lags, starts, pool):
    """Each entry from its definition, one frame at a time."""
    out = np.zeros((len(Z), len(lags), Z.shape[1]))
    for t in range(len(Z)):
        for i, lag in enumerate(lags):
            span = [lag] if pool == "point" else range(lags[i - 1] + 1 if i else 0, lag + 1)
            out[t, i] = np.mean([Z[max(t - k, starts[t])] for k in span], axis=0)
    return out


@pytest.mark.parametrize("pool", ["point", "mean"])
@pytest.mark.parametrize("chunk", [1, 7, 4096])
def test_windows_match_their_definition_across_sequences_and_chunks(pool, chunk):
    Z = np.random.default_rng(0).normal(size=(50, 2))
    starts = np.r_[np.zeros(20, int), np.full(30, 20)]  # two sequences
    np.testing.assert_allclose(F.windows(Z, LAGS, starts, pool, chunk=chunk),
                               _brute(Z, LAGS, starts, pool), atol=1e-12)


def test_mean_pool_weights_partition_the_span():
    A = F.lag_weights(LAGS, "mean")
    assert A.shape == (4, 11)
    np.testing.assert_allclose(A.sum(axis=1), 1.0)
    np.testing.assert_array_equal((A > 0).sum(axis=0), 1)  # every frame in exactly one entry
    assert F.lag_weights(LAGS, "point") is None


@pytest.mark.parametrize("lags,pool", [((0, 3), "median"), ((1, 3), "mean"), ((0, 6, 3), "mean")])
def test_bad_pooling_is_refused(lags, pool):
    with pytest.raises(ValueError):
        F.lag_weights(lags, pool)
    with pytest.raises(ModelError):
        LimbNet(lags=list(lags), lag_pool=pool)
