"""The inference bank, the joint loss and the one-frame paths: each agrees with the plain
computation it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.errors import ModelError
from wiimocapd.model import features as F
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.model.methods.network import MLP, NetBank, fixed16, sensor_augment


def _net(rng, sizes):
    Ws = [rng.normal(0, 1 / np.sqrt(a), (a, b)) for a, b in zip(sizes[:-1], sizes[1:])]
    bs = [rng.normal(0, 0.1, b) for b in sizes[1:]]
    return Ws, bs


def _forward(Ws, bs, X):
    """The network in float64, with the bank's 16-bit fixed-point weights."""
    Ws = [q * sc[:, None].astype(np.float64) for q, sc in map(fixed16, Ws)]
    h = X
    for W, b in zip(Ws[:-1], bs[:-1]):
        h = np.maximum(h @ W + b, 0.0)
    return h @ Ws[-1] + bs[-1]


def _general_layout(bank, X):
    """``NetBank.__call__`` as it runs for a batch of several rows, transposes and all."""
    n, last = len(X), []
    for src, U, W0, b0, Wh, bh in bank.stacks:
        if src is None:
            h = np.maximum(X @ W0 + b0, 0.0).reshape(n, U, -1).transpose(1, 0, 2)
        else:
            h = np.maximum(np.matmul(X.take(src, axis=1).reshape(n, U, -1).transpose(1, 0, 2),
                                     W0) + b0, 0.0)
        for Wm, b in zip(Wh, bh):
            h = np.maximum(np.matmul(h, Wm) + b, 0.0)
        last.append(h.transpose(1, 0, 2).reshape(n, -1))
    out = (np.concatenate(last, axis=1) @ bank.Wo).astype(np.float64)
    return out + bank.bo


def test_bank_equals_the_sum_of_its_networks_in_stacks():
    rng = np.random.default_rng(0)
    n_in, n_out = 20, 12
    units, want = [], np.zeros((50, n_out)) + 0.5
    X = rng.normal(0, 1, (50, n_in)).astype(np.float32)
    # two wide nets on the whole row; three narrow ones each on its own 6 input columns (one
    # repeated, as a limb network reads its own lag-0 sensor twice) and output subsets
    for sizes, cols, src in (([n_in, 16, 16, n_out], np.arange(n_out), None),
                             ([n_in, 16, 16, n_out], np.arange(n_out), None),
                             ([6, 8, 8, 3], np.array([0, 5, 7]), np.array([0, 1, 2, 3, 4, 0])),
                             ([6, 8, 8, 4], np.array([1, 2, 3, 11]), np.arange(14, 20)),
                             ([6, 8, 8, 2], np.array([5, 6]), np.array([19, 3, 7, 7, 1, 2]))):
        Ws, bs = _net(rng, sizes)
        units.append((Ws, bs, cols, src))
        Xu = X if src is None else X[:, src]
        want[:, cols] += _forward(Ws, bs, Xu.astype(np.float64))
    bank = NetBank(n_in, np.full(n_out, 0.5), units)
    assert len(bank.stacks) == 2  # the wide ones, the narrow ones
    # only real weights: no zero blocks in the hidden layers
    assert sum(w.size for st in bank.stacks for w in st[4]) == 2 * 16 * 16 + 3 * 8 * 8
    got = bank(X)
    np.testing.assert_allclose(got, want, atol=2e-5)
    one = np.concatenate([bank(X[i:i + 1]) for i in range(5)])
    np.testing.assert_allclose(one, got[:5], atol=1e-6)
    # the live step: the same, also with zero inputs, missing sensors zeroed and a row of zeros
    Xz = X[:8].copy()
    Xz[1, ::2] = 0.0
    Xz[2, 14:20] = 0.0
    Xz[3] = 0.0
    want_z = bank(Xz)
    for i in range(len(Xz)):
        np.testing.assert_allclose(bank.one(Xz[i]), want_z[i], atol=1e-5)
        # one row skips the transposes (same memory): the same floats as the general layout
        np.testing.assert_array_equal(bank.one(Xz[i]), _general_layout(bank, Xz[i:i + 1])[0])
    # one hidden layer: the whole-row stack has no batched layer at all
    Ws, bs = _net(rng, [n_in, 8, n_out])
    Wl, bl = _net(rng, [4, 8, 2])
    bank = NetBank(n_in, np.zeros(n_out), [(Ws, bs, np.arange(n_out), None),
                                           (Wl, bl, np.array([3, 4]), np.arange(4))])
    want = _forward(Ws, bs, X.astype(np.float64))
    want[:, 3:5] += _forward(Wl, bl, X[:, :4].astype(np.float64))
    np.testing.assert_allclose(bank(X), want, atol=2e-5)
    np.testing.assert_allclose(bank(X[:1]), want[:1], atol=2e-5)
    np.testing.assert_allclose(bank.one(X[0]), want[0], atol=2e-5)


def test_fixed16_weights_are_within_half_a_step_of_each_row():
    rng = np.random.default_rng(3)
    W = rng.normal(0, 1, (40, 30)) * rng.lognormal(0, 2, (40, 1))  # rows of very different size
    W[5] = 0.0  # a row of zeros stays zeros
    q, sc = fixed16(W)
    assert q.dtype == np.int16 and sc.dtype == np.float32 and sc.shape == (40,)
    assert (np.abs(q).max(axis=1)[np.arange(40) != 5] == 32767).all()
    err = np.abs(q * sc[:, None].astype(np.float64) - W)
    row_max = np.abs(W).max(axis=1, keepdims=True)
    assert (err <= row_max / 65534 * (1 + 1e-6)).all()
    assert (q[5] == 0).all()
    # rows so small that their float32 scale would be subnormal count as zeros, never wrap
    q, sc = fixed16(np.array([[1e-40, -2e-40, 3e-41], [1.0, -1.0, 0.5]]))
    assert (q[0] == 0).all() and q[1].tolist() == [32767, -32767, 16384]


def test_bank_refuses_networks_of_different_depth():
    rng = np.random.default_rng(1)
    a, b = _net(rng, [4, 8, 8, 2]), _net(rng, [4, 8, 2])
    with pytest.raises(ModelError, match="same number of layers"):
        NetBank(4, np.zeros(2), [(*a, np.arange(2), None), (*b, np.arange(2), None)])
    with pytest.raises(ModelError, match="input columns"):
        NetBank(4, np.zeros(2), [(*a, np.arange(2), np.arange(3))])
    with pytest.raises(ModelError, match="outside the row"):
        NetBank(4, np.zeros(2), [(*a, np.arange(2), np.array([0, 1, 2, 4]))])
    with pytest.raises(ModelError, match="outside the row"):
        NetBank(4, np.zeros(2), [(*a, np.arange(2), np.array([0, 1, 2, -1]))])


def test_joint_loss_fits_the_conditional_median_not_the_mean():
    # one input, targets: 70 % at one 4-D point, 30 % far away. MSE -> the mean; the per-joint
    # distance loss -> (near) the majority point, which minimises the mean distance.
    rng = np.random.default_rng(2)
    n = 2000
    X = rng.normal(0, 1, (n, 3)) * 0.0 + 1.0
    far = rng.random(n) < 0.3
    Y = np.where(far[:, None], [[2.0, 0, 0, 0]], [[0.0, 0, 0, 0]])
    kw = dict(hidden=(8,), epochs=40, lr=1e-2, batch=100, weight_decay=0.0)
    mse = MLP.train(X, Y, rng=np.random.default_rng(3), **kw)(X[:1])[0]
    med = MLP.train(X, Y, rng=np.random.default_rng(3), loss="joint", **kw)(X[:1])[0]
    assert abs(mse[0] - 0.6) < 0.1
    assert abs(med[0]) < 0.15
    with pytest.raises(ValueError, match="loss"):
        MLP.train(X, Y, rng=rng, loss="l3", **kw)


def test_sensor_augment_drops_whole_controllers_with_their_bits():
    s = 4  # two controllers
    col_feature = np.tile(np.arange(3 * s), 2)  # two lags
    col_sensor = col_feature // 3
    two = DEFAULT_LAYOUT.subset(DEFAULT_LAYOUT.names[:s])
    aug = sensor_augment(col_feature, two, {"p_drop_controller": 0.5, "p_drop_nunchuk": 0.0,
                                            "noise_sd": 0.0})
    xb = np.ones((400, len(col_sensor) + s))
    out = aug(xb, np.random.default_rng(4))
    bits = out[:, -s:]
    assert 0.3 < 1 - bits.mean() < 0.7
    np.testing.assert_array_equal(bits[:, 0], bits[:, 1])  # remote and nunchuk together
    np.testing.assert_array_equal(out[:, :-s], bits[:, col_sensor])
    assert (xb == 1).all()  # input untouched


def test_one_frame_decode_equals_the_batch_decode():
    rng = np.random.default_rng(5)
    ref = F.decode_poses(rng.normal(0, 1, (2, 72)), np.tile([1.0, 0, 0, 0], (18, 1)))[0]
    V = rng.normal(0, 1, (40, 72))
    V[3, 8:12] = 0.0  # a zero joint falls back to the reference
    batch = F.decode_poses(V, ref)
    for i in range(len(V)):
        np.testing.assert_allclose(F.decode_poses(V[i:i + 1], ref), batch[i:i + 1],
                                   atol=1e-15)
    np.testing.assert_array_equal(batch[3, 2], ref[2])


def test_session_augmentation_rotates_each_strap_once_per_window():
    s, lags = 4, 6
    rng = np.random.default_rng(6)
    mu, sd = rng.normal(0, 0.3, 3 * s), rng.uniform(0.2, 0.5, 3 * s)
    raw = rng.normal(0, 1, (lags, 3 * s))
    z = ((raw - mu) / sd).reshape(-1)
    xb = np.tile(np.concatenate([z, np.ones(s)]), (64, 1))
    aug = sensor_augment(np.tile(np.arange(3 * s), lags), DEFAULT_LAYOUT.subset(
                             DEFAULT_LAYOUT.names[:s]),
                          {"p_drop_controller": 0.0, "p_drop_nunchuk": 0.0, "noise_sd": 0.0,
                           "aug_mount_deg": 10.0}, (mu, sd))
    out = aug(xb, np.random.default_rng(7))
    back = (out[:, :-s].reshape(64, lags, 3 * s) * sd + mu).reshape(64, lags, s, 3)
    orig = raw.reshape(lags, s, 3)
    # rotation only: lengths kept; one rotation per sample and sensor, whatever the lag
    np.testing.assert_allclose(np.linalg.norm(back, axis=-1),
                               np.broadcast_to(np.linalg.norm(orig, axis=-1), (64, lags, s)),
                               atol=1e-9)
    for i in range(3):
        # 6 lags, 3 unknown columns: one linear map fits every lag only if it is one rotation
        R, *_ = np.linalg.lstsq(orig[:, i], back[i, :, i], rcond=None)
        np.testing.assert_allclose(orig[:, i] @ R, back[i, :, i], atol=1e-9)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    cos = np.einsum("nlsk,lsk->nls", back, orig) / np.linalg.norm(orig, axis=-1) ** 2
    ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert 2.0 < ang.mean() < 12.0  # ~10° rms rotation, seen as the angle of each vector
