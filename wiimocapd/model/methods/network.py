"""The network code: a small ReLU MLP trained with Adam (numpy), the per-batch sensor
augmentation it trains with, and the bank that evaluates many MLPs as one for the live step."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError
from wiimocapd.layout import SensorLayout

__all__ = ["MLP", "NetBank", "Unit", "controller_groups", "fixed16", "on_fixed16_grid",
           "sensor_augment"]


class MLP:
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
              steps: int = 0, sample_weight: NDArray[np.float64] | None = None) -> MLP:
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
                gW = list(Ws)  # every entry is replaced below, last layer first
                gb = list(bs)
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


def fixed16(W: NDArray[np.float64]) -> tuple[NDArray[np.int16], NDArray[np.float32]]:
    """``W`` (a, b) as int16 with one float32 scale per row: ``W ~ q * scale[:, None]``, each
    row's largest weight at ±32767, so a weight is off by at most 1/65534 of its row's largest
    (the outputs by ~1e-5 of their range: 0.002° of joint angle)."""
    top = np.abs(W).max(axis=1) if W.shape[1] else np.zeros(len(W))
    sc = (top / 32767.0).astype(np.float32)
    sc[~(sc >= np.finfo(np.float32).tiny)] = 1.0  # zero (or subnormal-scale) rows: all q = 0
    q = np.clip(np.rint(W / sc[:, None].astype(np.float64)), -32767, 32767)
    return q.astype(np.int16), sc


def on_fixed16_grid(W: NDArray[np.float64]) -> NDArray[np.float64]:
    """``W`` rounded to its :func:`fixed16` grid (the product in float32, as stored)."""
    q, sc = fixed16(W)
    return (q.astype(np.float32) * sc[:, None]).astype(np.float64)


Unit = tuple[list[NDArray[np.float64]], list[NDArray[np.float64]],
              NDArray[np.intp], NDArray[np.intp] | None]
"""One :class:`NetBank` unit: layer weights, layer biases, output columns, input columns."""


class NetBank:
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

    def __init__(self, n_in: int, const: NDArray[np.float64], units: list[Unit]) -> None:
        if len({len(Ws) for Ws, _, _, _ in units}) != 1:
            raise ModelError("networks of one model must have the same number of layers")
        f32 = np.float32
        # the weights on a 16-bit fixed-point grid, one scale per row (one input's weights):
        # the model every published figure was measured with (docs/model.md, Inference)
        units = [([on_fixed16_grid(W) for W in Ws], bs, cols, src)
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
        one-row batch, ~16 numpy calls (~0.1 ms for the default model, docs/model.md)."""
        return self(np.asarray(x, dtype=np.float32)[None])[0]

    def __call__(self, X: NDArray[np.float32]) -> NDArray[np.float64]:
        n = len(X)
        # with one row, (1, U, H) and (U, 1, H) are the same memory: reshape, no transposes
        # (each numpy call costs a microsecond or more on the live path)
        last = []
        for src, U, W0, b0, Wh, bh in self.stacks:
            if src is None:
                h = X @ W0
                h += b0
                np.maximum(h, 0.0, out=h)
                h = h.reshape(U, 1, -1) if n == 1 else h.reshape(n, U, -1).transpose(1, 0, 2)
            else:
                Xs = X.take(src, axis=1)
                Xs = Xs.reshape(U, 1, -1) if n == 1 else Xs.reshape(n, U, -1).transpose(1, 0, 2)
                h = np.matmul(Xs, W0)
                h += b0
                np.maximum(h, 0.0, out=h)
            for Wm, b in zip(Wh, bh):
                h = np.matmul(h, Wm)
                h += b
                np.maximum(h, 0.0, out=h)
            last.append(h.reshape(1, -1) if n == 1 else h.transpose(1, 0, 2).reshape(n, -1))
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


def controller_groups(layout: SensorLayout) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Per sensor of ``layout``: its controller (the slots numbered densely from 0) and whether
    it is a Nunchuk, for dropping a whole controller or its Nunchuk alone."""
    slots = np.array([s.slot for s in layout.sensors], dtype=np.intp)
    _, ctrl = np.unique(slots, return_inverse=True)
    nunchuk = np.array([s.kind == "nunchuk" for s in layout.sensors], dtype=bool)
    return ctrl.reshape(-1).astype(np.intp), nunchuk


def sensor_augment(col_feature: NDArray[np.intp], layout: SensorLayout, p: Mapping[str, Any],
                   scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                   ) -> Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.float64]]:
    """Per-batch training augmentation of a network input row.

    Data columns (``col_feature``: each one's sensor feature, 3 × sensor + axis, in x, y, z
    triples) are standardised sensor values. With ``scaler`` (the standardisation's mean and
    sd per feature) and ``aug_mount_deg`` / ``aug_bias_g`` / ``aug_gain_sd``, every sample
    first gets a new *session* per sensor, the same over the whole window: its strap rotated by a
    random rotation (rms angle ``aug_mount_deg``), a bias and per-axis gain error, the error
    model of ``synthesis.profiles`` (so a model does not learn one session's straps). Then
    Gaussian noise of ``noise_sd`` (standardised units) per value, and each controller (a
    layout slot: Wii Remote + Nunchuk) is dropped with ``p_drop_controller`` and each Nunchuk
    alone with ``p_drop_nunchuk``: its columns set to 0 (the training mean) and its
    availability bit, one per sensor after the data columns, to 0."""
    nd = len(col_feature)
    col_sensor = col_feature // 3
    s = len(layout)
    ctrl, nunchuk = controller_groups(layout)
    n_ctrl = int(ctrl.max()) + 1
    pc, pn, sd = float(p["p_drop_controller"]), float(p["p_drop_nunchuk"]), float(p["noise_sd"])
    mount = np.deg2rad(float(p.get("aug_mount_deg", 0.0))) / np.sqrt(3.0)
    bias, gain = float(p.get("aug_bias_g", 0.0)), float(p.get("aug_gain_sd", 0.0))
    session = scaler is not None and (mount > 0 or bias > 0 or gain > 0)
    mu = sg = np.zeros(nd)
    triple_sensor = col_sensor[0::3]
    if scaler is not None and session:
        mu, sg = (np.asarray(v, dtype=np.float64)[col_feature] for v in scaler)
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
