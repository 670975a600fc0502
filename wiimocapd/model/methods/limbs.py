"""The limb networks: the default method (``limbheads``) and its global ensemble (``limbnet``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError
from wiimocapd.layout import DEFAULT_LIMBS, SensorLayout
from wiimocapd.model import features as F
from wiimocapd.model.methods.base import PoseMethod, Progress, need_arrays, register_method
from wiimocapd.model.methods.network import (
    MLP,
    NetBank,
    Unit,
    controller_groups,
    sensor_augment,
)

__all__ = ["DEFAULT_ALPHA_PER_JOINT", "DEFAULT_PRIOR_PER_JOINT", "LimbHeads", "LimbNet"]

Augment = Callable[[NDArray[np.float64], np.random.Generator], NDArray[np.float64]]


@register_method
class LimbNet(PoseMethod):
    """The default model: an ensemble of small MLPs on a causal 0.5 s sensor window.

    Input per frame: the standardised sensors (3 per used sensor) over the last 0.5 s (causal),
    one entry per lag of ``lags`` (0 … 30 frames at 60 Hz) plus the per-sensor availability
    bits. With ``lag_pool="mean"`` (the default) an entry is the mean of the frames since the
    previous lag, so every frame of the window counts and sensor noise averages out instead of
    reaching the output (``"point"``: one frame per lag; docs/model.md has the measured
    jitter of both).
    Output: the 72-D hemisphere-aligned pose vector (standardised per column during training).
    ``n_nets`` networks with different seeds are averaged (an ensemble reduces the variance of
    single networks; all of them run as one `NetBank`).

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
    default_cutoff_hz: ClassVar[float] = 4.0
    takes_sample_weight: ClassVar[bool] = True

    def __init__(self, lags: Sequence[int] = (0, 3, 6, 10, 15, 20, 30),
                 hidden: Sequence[int] = (256, 256), n_nets: int = 3, epochs: int = 30,
                 lr: float = 2e-3, batch: int = 256, weight_decay: float = 1e-5,
                 noise_sd: float = 0.1, p_drop_controller: float = 0.1,
                 p_drop_nunchuk: float = 0.03, target_scale: str = "global", loss: str = "joint",
                 aug_mount_deg: float = 0.0, aug_bias_g: float = 0.0, aug_gain_sd: float = 0.0,
                 lag_pool: str = "mean", steps: int = 0, random_state: int | None = None) -> None:
        self.lags = lags
        self.hidden = hidden
        self.n_nets = n_nets
        self.epochs = epochs
        self.lr = lr
        self.batch = batch
        self.weight_decay = weight_decay
        self.noise_sd = noise_sd
        self.p_drop_controller = p_drop_controller
        self.p_drop_nunchuk = p_drop_nunchuk
        self.target_scale = target_scale
        self.loss = loss
        self.aug_mount_deg = aug_mount_deg
        self.aug_bias_g = aug_bias_g
        self.aug_gain_sd = aug_gain_sd
        self.lag_pool = lag_pool
        self.steps = steps
        self.random_state = random_state
        # the window is the model file's shape: refuse a bad one at once, not after training
        try:
            F.lag_weights(self.window_lags, self.window_pool)
        except ValueError as e:
            raise ModelError(f"{self.name}: {e}") from None

    @property
    def window_lags(self) -> tuple[int, ...]:
        return tuple(int(v) for v in self.lags)

    @property
    def window_pool(self) -> str:
        return str(self.lag_pool)

    def _inputs(self, W: NDArray[np.float64], avail: NDArray[np.bool_]) -> NDArray[np.float64]:
        return np.concatenate([W.reshape(len(W), -1), avail.astype(np.float64)], axis=1)

    def _rounds(self) -> int:
        """How many progress reports a network's training makes: its epochs, or tenths of
        its ``steps``."""
        return 10 if int(self.steps) > 0 else int(self.epochs)

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> LimbNet:
        self._fit_global(W, Y, self._rng(), layout, input_scaler, progress, sample_weight)
        self._fold()
        return self

    def _fit_global(self, W: NDArray[np.float64], Y: NDArray[np.float64],
                    rng: np.random.Generator, layout: SensorLayout,
                    input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
                    progress: Progress | None,
                    sample_weight: NDArray[np.float64] | None) -> None:
        """Train the global ensemble (``nets_``), weights rounded to their stored float32."""
        p = self.get_params()
        n, L, d = W.shape
        s = d // 3
        if len(layout) != s:
            raise ModelError(f"{self.name}: {s} sensors in the windows, {len(layout)} in the "
                             "layout")
        self.y_mean_ = Y.mean(axis=0)
        # one scale for every column: the loss stays proportional to the raw squared
        # quaternion error (~ angle error squared), so still joints are not over-weighted
        sc = np.sqrt(np.mean(Y.var(axis=0))) if p["target_scale"] == "global" else None
        self.y_std_ = (np.full(Y.shape[1], max(float(sc), 1e-3)) if sc is not None
                       else np.maximum(Y.std(axis=0), 1e-3))
        Ys = (Y - self.y_mean_) / self.y_std_
        X = self._inputs(W, np.ones((n, s), bool))
        augment = sensor_augment(np.tile(np.arange(d), L), layout, p, input_scaler)

        self.nets_: list[MLP] = []
        k = int(p["n_nets"])
        for i in range(k):
            def prog(e: int, E: int, i: int = i) -> None:
                if progress:
                    progress(i * E + e - 1, k * E, f"net {i + 1}/{k} epoch {e}/{E}")
            self.nets_.append(MLP.train(X, Ys, tuple(p["hidden"]), int(p["epochs"]),
                                        float(p["lr"]), int(p["batch"]),
                                        float(p["weight_decay"]), rng, augment, prog,
                                        loss=str(p["loss"]), steps=int(p["steps"]),
                                        sample_weight=sample_weight))
        # weights are stored as float32: round now so save -> load predicts identically
        for net in self.nets_:
            net.Ws = [w.astype(np.float32).astype(np.float64) for w in net.Ws]
            net.bs = [b.astype(np.float32).astype(np.float64) for b in net.bs]

    def _units(self, col_factor: NDArray[np.float64]) -> tuple[NDArray[np.float64], list[Unit]]:
        """The ensemble as bank units: output de-standardised, averaged over the networks and
        scaled per column by ``col_factor``; returns (constant output, units)."""
        k = len(self.nets_)
        sc = self.y_std_ * col_factor / k
        cols = np.arange(len(self.y_mean_), dtype=np.intp)
        units: list[Unit] = [
            ([*n.Ws[:-1], n.Ws[-1] * sc], [*n.bs[:-1], n.bs[-1] * sc], cols, None)
            for n in self.nets_
        ]
        return self.y_mean_ * col_factor, units

    def _fold(self) -> None:
        """Build the inference bank (`NetBank`: 16-bit weights, one scale per row)."""
        const, units = self._units(np.ones(len(self.y_mean_)))
        self._bank = NetBank(units[0][0][0].shape[0], const, units)

    @staticmethod
    def _input_row(W: NDArray[np.float64], avail: NDArray[np.bool_]) -> NDArray[np.float32]:
        """The network input: the window (lag-major) then the availability bits, float32; of
        windows (n, L, F) with (n, S) bits, or of one window (L, F) with (S,) bits."""
        lead = W.shape[:-2]
        nw = W.shape[-2] * W.shape[-1]
        X = np.empty((*lead, nw + avail.shape[-1]), dtype=np.float32)
        X[..., :nw] = W.reshape(*lead, nw)
        X[..., nw:] = avail
        return X

    def predict(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return self._bank(self._input_row(W, avail)), np.full(len(W), -1)

    def predict_one(self, W: NDArray[np.float64], avail: NDArray[np.bool_]
                    ) -> tuple[NDArray[np.float64], int]:
        return self._bank.one(self._input_row(W, avail)), -1

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        a: dict[str, NDArray[Any]] = {"y_mean": self.y_mean_, "y_std": self.y_std_}
        for i, net in enumerate(self.nets_):
            for j, (Wm, b) in enumerate(zip(net.Ws, net.bs)):
                a[f"n{i}.W{j}"] = Wm.astype(np.float32)
                a[f"n{i}.b{j}"] = b.astype(np.float32)
        return a

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> LimbNet:
        est = cls.from_params({**OLD_FILE_PARAMS, **params})
        est._load_global(arrays, n_sensors)
        est._fold()
        return est

    def _load_global(self, arrays: Mapping[str, NDArray[Any]], n_sensors: int) -> None:
        """The global ensemble of a model file, every shape checked."""
        ym, ys = need_arrays(arrays, self.name, "y_mean", "y_std")
        self.y_mean_, self.y_std_ = ym.astype(np.float64), ys.astype(np.float64)
        nl = len(self.hidden) + 1
        self.nets_ = []
        for i in range(int(self.n_nets)):
            Ws, bs = [], []
            for j in range(nl):
                Wm, b = need_arrays(arrays, self.name, f"n{i}.W{j}", f"n{i}.b{j}")
                Ws.append(Wm.astype(np.float64))
                bs.append(b.astype(np.float64))
            if Ws[0].shape[0] != len(self.window_lags) * 3 * n_sensors + n_sensors:
                raise ModelError(f"limbnet: network {i} does not fit {n_sensors} sensors")
            for j in range(1, nl):
                if Ws[j].shape[0] != Ws[j - 1].shape[1] or bs[j].shape[0] != Ws[j].shape[1]:
                    raise ModelError(f"limbnet: network {i} layer {j} shapes disagree")
            if Ws[-1].shape[1] != ym.shape[0]:
                raise ModelError(f"limbnet: network {i} output does not fit the pose size")
            self.nets_.append(MLP(Ws, bs))


#: What files written before a parameter existed were trained with: the mean squared error, a
#: point-sampled window (the loader fills these in when a file's parameters lack them).
OLD_FILE_PARAMS: dict[str, Any] = {"loss": "mse", "lag_pool": "point"}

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


@register_method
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

    Its networks, global and limb, train with a learning rate of 1e-3 (``limbnet``: 2e-3), the
    better of the two on the cross-validation (docs/model.md).
    """

    name = "limbheads"
    default_cutoff_hz: ClassVar[float] = 4.0
    #: live: each window learns the pose 6 frames (100 ms) after its newest frame, and the
    #: causal low-pass at 3 Hz; of the leads and cutoffs tried on the held-out split, the least
    #: live error with room under both targets (lag <= 25 ms, jitter <= 0.9; docs/model.md,
    #: "Live lag")
    default_causal_cutoff_hz: ClassVar[float | None] = 3.0
    default_lead_frames: ClassVar[int] = 6
    #: each limb's sensors (Wii Remote, Nunchuk) and the joints its networks predict
    LIMBS: ClassVar[tuple[tuple[tuple[str, str], tuple[str, ...]], ...]] = tuple(
        (limb.sensors, limb.joints) for limb in DEFAULT_LIMBS)
    #: what files written before a parameter existed had: one network per limb, one alpha
    OLD_FILE_PARAMS: ClassVar[dict[str, Any]] = {
        **OLD_FILE_PARAMS, "limb_nets": 1, "alpha_per_joint": {}, "prior_per_joint": {}}

    def __init__(self, lags: Sequence[int] = (0, 3, 6, 10, 15, 20, 30),
                 hidden: Sequence[int] = (256, 256), n_nets: int = 3, epochs: int = 30,
                 lr: float = 1e-3, batch: int = 256, weight_decay: float = 1e-5,
                 noise_sd: float = 0.1, p_drop_controller: float = 0.1,
                 p_drop_nunchuk: float = 0.03, target_scale: str = "global", loss: str = "joint",
                 aug_mount_deg: float = 0.0, aug_bias_g: float = 0.0, aug_gain_sd: float = 0.0,
                 lag_pool: str = "mean", steps: int = 0, limb_hidden: Sequence[int] = (128, 128),
                 alpha: float = 0.5, alpha_per_joint: Mapping[str, float] | None = None,
                 prior_per_joint: Mapping[str, float] | None = None, limb_augment: str = "fixed",
                 limb_nets: int = 2, sensor_names: Sequence[str] = (),
                 joint_names: Sequence[str] = (), random_state: int | None = None) -> None:
        super().__init__(lags=lags, hidden=hidden, n_nets=n_nets, epochs=epochs, lr=lr,
                         batch=batch, weight_decay=weight_decay, noise_sd=noise_sd,
                         p_drop_controller=p_drop_controller, p_drop_nunchuk=p_drop_nunchuk,
                         target_scale=target_scale, loss=loss, aug_mount_deg=aug_mount_deg,
                         aug_bias_g=aug_bias_g, aug_gain_sd=aug_gain_sd, lag_pool=lag_pool,
                         steps=steps, random_state=random_state)
        self.limb_hidden = limb_hidden
        self.alpha = alpha
        #: None: :data:`DEFAULT_ALPHA_PER_JOINT`; {}: ``alpha`` on every limb joint
        self.alpha_per_joint = alpha_per_joint
        #: None: :data:`DEFAULT_PRIOR_PER_JOINT`; {}: no pull towards the mean pose
        self.prior_per_joint = prior_per_joint
        self.limb_augment = limb_augment
        self.limb_nets = limb_nets
        self.sensor_names = sensor_names
        self.joint_names = joint_names

    def _limb_plan(self, s: int) -> list[tuple[NDArray[np.intp], NDArray[np.intp]]]:
        """(sensor indices, pose-vector columns) per limb whose sensors the model uses."""
        sensors = list(self.sensor_names)
        joints = list(self.joint_names)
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
        k = int(self.limb_nets)
        if k < 1:
            raise ModelError(f"limbheads: limb_nets must be >= 1, got {k}")
        return [entry for entry in self.plan_ for _ in range(k)]

    def _limb_src(self, own: NDArray[np.intp], s: int) -> NDArray[np.intp]:
        """The columns of the network input row (``_inputs``) a limb network reads, in its
        input order: its own sensors over the whole window (lag-major), every sensor at lag 0,
        the availability bits. Training gathers them and so does the inference bank."""
        L, d = len(self.window_lags), 3 * s
        oc = np.sort(np.concatenate([3 * own + k for k in range(3)]))
        return np.concatenate([(np.arange(L)[:, None] * d + oc).reshape(-1), np.arange(d),
                               L * d + np.arange(s)]).astype(np.intp)

    def fit(self, W: NDArray[np.float64], Y: NDArray[np.float64], clip: NDArray[np.int64],
            *, layout: SensorLayout,
            input_scaler: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            progress: Progress | None = None,
            sample_weight: NDArray[np.float64] | None = None) -> LimbHeads:
        p = self.get_params()
        rng = self._rng()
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

        self._fit_global(W, Y, rng, layout, input_scaler, glob_progress, sample_weight)
        ctrl, nunchuk = controller_groups(layout)
        n_ctrl = int(ctrl.max()) + 1
        pc, pn, sd = float(p["p_drop_controller"]), float(p["p_drop_nunchuk"]), float(p["noise_sd"])
        self.limb_nets_: list[MLP] = []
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
                aug: Augment | None = sensor_augment(src[:n_data] % d, layout, p, input_scaler)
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
            net = MLP.train(Xl, (Yl - ym) / ys, tuple(p["limb_hidden"]), int(p["epochs"]),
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
        s = n_in // (3 * len(self.window_lags) + 1)
        const, units = self._units((1.0 - alpha) * (1.0 - prior))
        const = const + prior * self.y_mean_
        alpha = alpha * (1.0 - prior) / int(self.limb_nets)  # limb nets are averaged
        limb_units = zip(self._limb_slots(), self.limb_nets_, self.limb_scale_) if limbs else ()
        for (own, cols), net, (ym, ys) in limb_units:
            a = alpha[cols]
            units.append(([*net.Ws[:-1], net.Ws[-1] * ys * a],
                          [*net.bs[:-1], (net.bs[-1] * ys + ym) * a], cols,
                          self._limb_src(own, s)))
        self._bank = NetBank(n_in, const, units)

    def _prior_columns(self) -> NDArray[np.float64]:
        """The mean pose's weight per pose-vector column: the joint's ``prior_per_joint`` entry,
        0 for the joints it does not name."""
        names = list(self.joint_names)
        per_joint = (DEFAULT_PRIOR_PER_JOINT if self.prior_per_joint is None
                     else self.prior_per_joint)
        return self._joint_columns("prior_per_joint", per_joint, 0.0, set(names), "joint",
                                   range(len(names)))

    def _alpha_columns(self) -> NDArray[np.float64]:
        """The limb networks' weight per pose-vector column: ``alpha``, or the joint's entry in
        ``alpha_per_joint``, on every limb joint; 0 elsewhere (the global ensemble alone)."""
        limb_joints = {j for _own, limb in self.LIMBS for j in limb}
        used = sorted({int(c) // 4 for _own, cols in self.plan_ for c in cols})
        per_joint = (DEFAULT_ALPHA_PER_JOINT if self.alpha_per_joint is None
                     else self.alpha_per_joint)
        return self._joint_columns("alpha_per_joint", per_joint, float(self.alpha), limb_joints,
                                   "limb joint", used)

    def _joint_columns(self, key: str, weights: Mapping[str, float], default: float,
                       allowed: set[str], what: str, joints_used: Iterable[int]
                       ) -> NDArray[np.float64]:
        """A per-joint weight mapping (parameter ``key``) as one weight per pose-vector column:
        the entry (or ``default``) on the joints ``joints_used`` (indices), 0 elsewhere; names
        outside ``allowed`` and weights outside [0, 1] are refused."""
        joints = list(self.joint_names)
        per_joint = dict(weights)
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

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        a = super().to_arrays()
        for i, (net, (ym, ys)) in enumerate(zip(self.limb_nets_, self.limb_scale_)):
            for j, (Wm, b) in enumerate(zip(net.Ws, net.bs)):
                a[f"l{i}.W{j}"] = Wm.astype(np.float32)
                a[f"l{i}.b{j}"] = b.astype(np.float32)
            a[f"l{i}.ym"], a[f"l{i}.ys"] = ym, ys
        return a

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[Any]], params: Mapping[str, Any],
                    n_sensors: int) -> LimbHeads:
        est = cls.from_params({**cls.OLD_FILE_PARAMS, **params})
        est._load_global(arrays, n_sensors)
        est.plan_ = est._limb_plan(n_sensors)
        nl = len(est.limb_hidden) + 1
        est.limb_nets_, est.limb_scale_ = [], []
        for i, (own, cols) in enumerate(est._limb_slots()):
            Ws, bs = [], []
            for j in range(nl):
                Wm, b = need_arrays(arrays, cls.name, f"l{i}.W{j}", f"l{i}.b{j}")
                Ws.append(Wm.astype(np.float64))
                bs.append(b.astype(np.float64))
            n_in = len(est.window_lags) * 3 * len(own) + 3 * n_sensors + n_sensors
            if Ws[0].shape[0] != n_in or Ws[-1].shape[1] != len(cols):
                raise ModelError(f"limbheads: limb network {i} does not fit the sensors/joints")
            ym, ys = need_arrays(arrays, cls.name, f"l{i}.ym", f"l{i}.ys")
            est.limb_nets_.append(MLP(Ws, bs))
            est.limb_scale_.append((ym.astype(np.float64), ys.astype(np.float64)))
        est._fold()
        return est
