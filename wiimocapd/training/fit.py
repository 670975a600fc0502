"""Fit a pose method on a training database: the model file's header and a :class:`PoseModel`.

Training is offline work (the daemon only loads); it lives here, apart from
:mod:`wiimocapd.model.runtime`, which loads, predicts and streams.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ModelError
from ..model import features as F
from ..model.balance import balanced_weights
from ..model.methods import DEFAULT_METHOD, METHODS
from ..model.runtime import MAX_LEAD_FRAMES, MODEL_FORMAT, MODEL_VERSION, PoseModel
from .dataset import Database

__all__ = ["train_model"]

Progress = Callable[[int, int, str], None]


def _hdr_base(db: Database, method: str, used: Sequence[str], lags: tuple[int, ...],
              cutoff_hz: float, causal_cutoff_hz: float, order: int, seed: int
              ) -> dict[str, Any]:
    return {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "method": method,
        "jointset": db.skeleton.to_json(),
        "root_tilt_only": True,
        "up": list(F.UP),
        "quat_order": "wxyz",
        "rate_hz": float(db.rate_hz),
        "layout": db.layout.to_json(),
        "sensor_names": list(db.layout.names),
        "used_sensors": list(used),
        "profile": db.profile,
        "database_seed": int(db.seed),
        "seed": int(seed),
        "training_clips": [{"name": c.get("name"), "sha256": c.get("sha256"),
                            "frames": c.get("frames")} for c in db.clips],
        "lags": list(lags),
        "smoothing": {"kind": "butterworth", "cutoff_hz": cutoff_hz,
                      "causal_cutoff_hz": causal_cutoff_hz, "order": order},
        "trained_at_unix": None,
    }


def train_model(db: Database, method: str = DEFAULT_METHOD, sensors: list[str] | None = None,
                seed: int = 0, progress: Progress | None = None, **params: Any) -> PoseModel:
    """Fit ``method`` on a database (all its frames) and return the model.

    ``sensors`` restricts the model to some of the layout's sensors (default all). ``params``
    go to the method, except ``cutoff_hz`` / ``causal_cutoff_hz`` / ``filter_order`` (smoothing;
    defaults per method; the causal cutoff defaults to the method's own live default, or to
    ``cutoff_hz`` for methods without one), ``lead_frames`` (how far past a window's newest
    frame its target pose is; the method's ``default_lead_frames``), ``frame_stride`` and
    ``balance``.
    """
    if method not in METHODS:
        raise ModelError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    cls = METHODS[method]
    used = list(db.layout.names) if not sensors else [s for s in db.layout.names if s in sensors]
    if sensors:
        unknown = set(sensors) - set(db.layout.names)
        if unknown:
            raise ModelError(f"unknown sensors {sorted(unknown)}; known: "
                             f"{', '.join(db.layout.names)}")
    params = dict(params)
    balance = str(params.pop("balance", "none"))
    stride = params.pop("frame_stride", 1)
    if not isinstance(stride, int) or isinstance(stride, bool) or not 1 <= stride <= 100:
        raise ModelError(f"frame_stride: expected a whole number from 1 to 100, got {stride!r}")
    lead = params.pop("lead_frames", cls.default_lead_frames)
    if not isinstance(lead, int) or isinstance(lead, bool) or not 0 <= lead <= MAX_LEAD_FRAMES:
        raise ModelError(f"lead_frames: expected a whole number from 0 to {MAX_LEAD_FRAMES}, "
                         f"got {lead!r}")
    cutoff = float(params.pop("cutoff_hz", cls.default_cutoff_hz))
    causal = params.pop("causal_cutoff_hz", cls.default_causal_cutoff_hz)
    causal = cutoff if causal is None else float(causal)
    order = int(params.pop("filter_order", 2))
    for name, hz in (("cutoff_hz", cutoff), ("causal_cutoff_hz", causal)):
        if not 0.0 <= hz < db.rate_hz / 2:
            raise ModelError(f"{name}: expected 0 (none) or a cutoff below "
                             f"{db.rate_hz / 2:g} Hz (Nyquist), got {hz:g}")
    if "sensor_names" in cls._param_names():  # methods that need to know what they are given
        params.setdefault("sensor_names", list(used))
        params.setdefault("joint_names", list(db.skeleton.names))
    params.setdefault("random_state", seed)
    est = cls.from_params(params)
    cols = db.layout.feature_columns(tuple(used))
    X = np.asarray(db.sensors_g, dtype=np.float64)[:, cols]
    clip = np.asarray(db.clip, dtype=np.int64)
    # every stride-th frame: at 60 Hz from 30 fps mocap neighbours are near-duplicates, and a
    # large database's windows would not fit in memory otherwise
    rows = np.arange(0, len(clip), stride, dtype=np.int64)
    # each window learns the pose ``lead`` frames after its newest frame (same clip): the
    # live filter's delay is paid for in training, where the sensors show the motion coming
    rows = rows[(rows + lead < len(clip)) & (clip[np.minimum(rows + lead, len(clip) - 1)]
                                            == clip[rows])]
    Q = F.tilt_only(db.quats[rows + lead])
    ref = F.reference_rotations(Q)
    Y = F.encode_poses(Q, ref)
    mu, sd = F.fit_scaler(X[rows])
    Z = F.standardise(X, mu, sd)
    del X
    W = F.windows(Z, est.window_lags, F.sequence_starts(clip), est.window_pool,
                  rows=None if len(rows) == len(clip) else rows)
    del Z
    try:
        weights = balanced_weights(clip[rows], [str(c.get("name", i))
                                                for i, c in enumerate(db.clips)], balance)
    except ValueError as err:
        raise ModelError(str(err)) from None
    if weights is not None and not cls.takes_sample_weight:
        raise ModelError(f"balance: method {method!r} cannot weight its training frames")
    est.fit(W, Y, clip[rows], layout=db.layout.subset(used), input_scaler=(mu, sd),
            progress=progress, sample_weight=weights)
    hdr = _hdr_base(db, method, used, est.window_lags, cutoff, causal, order, seed)
    hdr["trained_at_unix"] = None  # kept None: identical inputs give byte-identical headers
    hdr["lead_frames"] = lead
    hdr["params"] = est.get_params()
    hdr["training"] = {"balance": balance, "frame_stride": stride, "lead_frames": lead,
                       "frames": int(len(rows)), "clips": len(db.clips)}
    return PoseModel(est, hdr, ref, mu, sd)
