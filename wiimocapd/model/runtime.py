"""The pose model the daemon and the commands use: load/save, batch predict, stream.

A :class:`PoseModel` bundles the sensor standardisation, one method of
:mod:`wiimocapd.model.methods`, the per-joint reference rotations and the smoothing. Files
are one ``.npz`` of numeric arrays plus a JSON header (format ``wiimocapd.pose_model``), read with
``allow_pickle=False``; anything wrong raises :class:`~wiimocapd.errors.ModelError` naming the file.

Input is always the full 60 Hz frame of the model's layout (``sensor_names``, x/y/z in g per
sensor, i.e. ``3 * len(sensor_names)`` columns) and a per-sensor availability mask; a model
trained on fewer sensors (``used_sensors``) ignores the others. Output: unit quaternions
``[w, x, y, z]`` (n, J, 4), canonical local rotations (relative to the T-pose of
``wiimocapd.skeleton.canonical``) in ``joint_names`` order, the root (joint 0) as a tilt-only
global rotation (no heading: ``header["root_tilt_only"] is True``). The header's ``jointset``
is the :class:`~wiimocapd.skeleton.skeleton.Skeleton` the method's raw outputs are relative to
(``source_skeleton``): canonical for models trained now, the shipped mocap's bind pose for
older files such as the bundled model; its rest offsets map them into the canonical space at
this boundary, exactly (``canonical=False`` gives the raw outputs).

Smoothing (applied to the hemisphere-aligned pose vector, then renormalised):
``"offline"`` zero-phase Butterworth (``sosfiltfilt``, no lag, whole sequences only),
``"causal"`` the same Butterworth run forwards with carried state (what :meth:`stream` does, frame
by frame), ``"none"``. The causal filter has its own cutoff (``causal_cutoff_hz`` in the header,
the offline one for files without it): a causal filter lags, and where the raw output is smooth
enough a higher cutoff buys back lag and accuracy. ``stream().step()`` over the frames of a
recording equals ``predict(..., smooth="causal")`` over the same frames, up to float rounding
(with the model's own filter; ``stream(live_filter=...)`` replaces it, as the daemon's
``[smoothing]`` does).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import ModelError
from wiimocapd.model import features as F
from wiimocapd.model.io import load_model, save_model
from wiimocapd.model.methods import METHODS, PoseMethod
from wiimocapd.model.smoothing import CausalLowPass, ZeroPhaseLowPass
from wiimocapd.layout import SensorLayout
from wiimocapd.skeleton.canonical import (
    canonical_skeleton,
    conversion_matrices,
    ensure_rest_offsets,
)
from wiimocapd.skeleton.skeleton import Skeleton

__all__ = ["MAX_LEAD_FRAMES", "MODEL_FORMAT", "MODEL_VERSION", "PoseModel", "StreamStep",
           "StreamingEstimator", "frame_availability", "load_pose_model"]

MODEL_FORMAT = "wiimocapd.pose_model"
MODEL_VERSION = 1
#: A sensor whose value has been held (repeated, no fresh sample) for more than this many 60 Hz
#: ticks (0.25 s) counts as unavailable to the model.
MAX_HELD_TICKS = 15
#: The longest sensor history a model may ask for (10 s at 60 Hz; the default model uses 30
#: frames). The live estimator's buffers grow with its square (pooled lags), so a file must
#: not choose it freely.
MAX_LAG_FRAMES = 600
MAX_LAGS = 64
#: The furthest ahead a model may be trained to predict (``lead_frames``), 0.5 s at 60 Hz.
MAX_LEAD_FRAMES = 30


def frame_availability(connected: NDArray[np.bool_], ticks_since_fresh: NDArray[np.integer],
                       max_held_ticks: int = MAX_HELD_TICKS) -> NDArray[np.bool_]:
    """Availability of each sensor from a ``SensorFrame``'s ``connected`` and
    ``ticks_since_fresh`` (arrays of any matching shape): connected and held for at most
    ``max_held_ticks`` ticks. Short holds (a lost report or two) keep the sensor available."""
    return np.asarray(connected, dtype=bool) & (np.asarray(ticks_since_fresh) <= max_held_ticks)


@dataclass(frozen=True)
class StreamStep:
    """One live estimate: unit quaternions (J, 4), the cluster used (-1 if the method has none),
    blend weights ``[(cluster, weight), ...]`` when several contribute (None otherwise), and
    flags such as ``"sensor_missing"`` (some sensor the model uses is unavailable) or
    ``"no_sensors"`` (none is: the pose is the prior)."""

    quat: NDArray[np.float64]
    cluster: int
    blend: list[tuple[int, float]] | None
    flags: tuple[str, ...]


def _canonical_layout(layout: SensorLayout, skeleton: Skeleton) -> SensorLayout:
    """The layout with its button faces in the canonical segment frames (a model file stores
    them in the frames of its own skeleton, like its rotations)."""
    if skeleton.is_canonical or skeleton.rest_offsets is None:
        return layout
    from dataclasses import replace

    from wiimocapd.skeleton import quat
    from wiimocapd.skeleton.canonical import BONE_DIRECTIONS

    out = []
    for spec in layout.sensors:
        if spec.joint not in skeleton.names or spec.joint not in BONE_DIRECTIONS:
            out.append(spec)
            continue
        a = skeleton.rest_offsets[skeleton.names.index(spec.joint)]
        face = quat.rotate(quat.conjugate(a), np.asarray(spec.face, dtype=np.float64))
        bone = np.asarray(BONE_DIRECTIONS[spec.joint])
        face = face - face.dot(bone) * bone
        n = float(np.linalg.norm(face))
        if n < 1e-6:
            out.append(spec)
            continue
        x, y, z = (round(float(v), 6) + 0.0 for v in face / n)
        out.append(replace(spec, face=(x, y, z)))
    return SensorLayout(layout.name, tuple(out))


class PoseModel:
    """A trained pose model (see the module docstring for the input/output contract)."""

    def __init__(self, method: PoseMethod, header: dict[str, Any], reference: NDArray[np.float64],
                 x_mean: NDArray[np.float64], x_std: NDArray[np.float64]) -> None:
        self._method = method
        self.header = header
        self.method = str(header["method"])
        #: the skeleton the method's raw outputs are relative to (from the header)
        self.source_skeleton: Skeleton = ensure_rest_offsets(Skeleton.from_json(header["jointset"]))
        #: the skeleton of what predict/stream return: the same body in the canonical T-pose
        self.skeleton: Skeleton = canonical_skeleton(self.source_skeleton)
        self._to_canonical = (None if self.source_skeleton.is_canonical
                              else conversion_matrices(self.source_skeleton))
        self.layout = _canonical_layout(SensorLayout.from_json(header["layout"]),
                                        self.source_skeleton)
        self.sensor_names: tuple[str, ...] = self.layout.names
        self.used_sensors: tuple[str, ...] = tuple(header["used_sensors"])
        self._used_idx = np.array([self.sensor_names.index(s) for s in self.used_sensors])
        self._cols = self.layout.feature_columns(self.used_sensors)
        self.reference = reference
        #: mean training pose vector, used while no sensor the model uses is available
        self.prior = F.encode_poses(reference[None], reference)[0]
        self.x_mean, self.x_std = x_mean, x_std
        sm = header["smoothing"]
        self.cutoff_hz = float(sm["cutoff_hz"])
        self.causal_cutoff_hz = float(sm.get("causal_cutoff_hz", self.cutoff_hz))
        self.filter_order = int(sm["order"])
        self.rate_hz = float(header.get("rate_hz", 60.0))
        self.lags = tuple(int(v) for v in header["lags"])
        #: frames ahead of its newest input the method predicts (``lead_frames``; 0 in files
        #: written before it existed): live, that pays for the causal filter's delay; the
        #: offline path delays the estimate by as much, so it stays aligned with the motion
        self.lead_frames = int(header.get("lead_frames", 0))

    # -- properties -----------------------------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names in output order (``skeleton.names``)."""
        return self.skeleton.names

    @property
    def parents(self) -> tuple[int, ...]:
        return self.skeleton.parents

    @property
    def offsets_m(self) -> NDArray[np.float64]:
        """The canonical body's offsets (metres): ``skeleton.offsets``."""
        return self.skeleton.offsets

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_names)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def to_canonical(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw method outputs (n, J, 4) → canonical rotations, root kept tilt-only."""
        if self._to_canonical is None:
            return q
        if len(q) == 1:  # the live path: one matmul of 18 4x4 blocks
            out = np.matmul(self._to_canonical, q[0][:, :, None])[None, :, :, 0]
        else:
            out = np.einsum("jab,njb->nja", self._to_canonical, q)
        out[:, 0] = F.strip_heading_y(out[:, 0])
        return out

    # -- batch ----------------------------------------------------------------------------------

    def _check_inputs(
        self, X: Any, available: Any
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        Xa = np.asarray(X, dtype=np.float64)
        if Xa.ndim != 2 or Xa.shape[1] != 3 * self.n_sensors:
            raise ValueError(f"X: expected shape (n, {3 * self.n_sensors}) for sensors "
                             f"{','.join(self.sensor_names)}, got {Xa.shape}")
        if available is None:
            av = np.ones((Xa.shape[0], self.n_sensors), dtype=bool)
        else:
            av = np.asarray(available, dtype=bool)
            if av.shape != (Xa.shape[0], self.n_sensors):
                raise ValueError(f"available: expected shape ({Xa.shape[0]}, {self.n_sensors}), "
                                 f"got {av.shape}")
        av = av & np.isfinite(Xa).reshape(len(Xa), self.n_sensors, 3).all(axis=2)
        return Xa, av

    def _windows(self, Xa: NDArray[np.float64], au: NDArray[np.bool_]) -> NDArray[np.float64]:
        """Standardised windows (n, n_lags, 3 * n_used); unavailable sensors at 0."""
        Z = F.standardise(np.nan_to_num(Xa[:, self._cols]), self.x_mean, self.x_std,
                          np.repeat(au, 3, axis=1))
        return F.windows(Z, self.lags, None, self._method.window_pool)

    def _raw(self, Xa: NDArray[np.float64], av: NDArray[np.bool_]
             ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
        """Unsmoothed pose vectors for a sequence; also cluster ids and used-sensor masks."""
        au = av[:, self._used_idx]
        W = self._windows(Xa, au)
        some = au.any(axis=1)
        if some.all():
            V, cl = self._method.predict(W, au)
            return V, cl, au
        # frames without any used sensor (before the controllers report): the prior pose
        V = np.tile(self.prior, (len(W), 1))
        cl = np.full(len(W), -1, dtype=np.int64)
        if some.any():
            V[some], cl[some] = self._method.predict(W[some], au[some])
        return V, cl, au

    def predict(self, X: Any, available: Any = None, smooth: str = "offline",
                canonical: bool = True) -> NDArray[np.float64]:
        """Poses (n, J, 4) for a sequence of frames X (n, 3 * n_sensors) in g.

        Parameters
        ----------
        X : array (n, 3 * n_sensors)
            Frames in ``sensor_names`` order (x, y, z per sensor). Non-finite values count as
            unavailable.
        available : bool array (n, n_sensors), optional
            False where a sensor is missing (its values are ignored); default all True.
        smooth : {"offline", "causal", "none"}
        canonical : bool
            False: the method's raw outputs, relative to ``source_skeleton``.
        """
        if smooth not in ("offline", "causal", "none"):
            raise ValueError(f'smooth: expected "offline", "causal" or "none", got {smooth!r}')
        Xa, av = self._check_inputs(X, available)
        if len(Xa) == 0:
            return np.zeros((0, self.n_joints, 4))
        V, _, _ = self._raw(Xa, av)
        V = self._smooth(V, smooth)
        q = F.decode_poses(V, self.reference)
        return self.to_canonical(q) if canonical else q

    def _smooth(self, V: NDArray[np.float64], smooth: str) -> NDArray[np.float64]:
        if smooth == "offline":
            k = min(self.lead_frames, len(V) - 1)
            if k > 0:  # the estimate of frame t is the prediction made k frames before it
                V = np.concatenate([np.repeat(V[:1], k, axis=0), V[:-k]])
            if self.cutoff_hz <= 0:
                return V
            return ZeroPhaseLowPass(self.cutoff_hz, self.rate_hz, self.filter_order).filter(V)
        live = self.causal_filter() if smooth == "causal" else None
        return V if live is None else live.filter(V)

    def causal_filter(self) -> CausalLowPass | None:
        """The model's own live filter, fresh (None: no smoothing): what ``smooth="causal"``
        and :meth:`stream` apply unless given another."""
        if self.causal_cutoff_hz <= 0:
            return None
        return CausalLowPass(self.causal_cutoff_hz, self.rate_hz, self.filter_order)

    def predict_clusters(self, X: Any, available: Any = None) -> NDArray[np.int64]:
        """The cluster (or -1) each frame is mapped with, for diagnostics."""
        Xa, av = self._check_inputs(X, available)
        return self._raw(Xa, av)[1]

    # -- streaming ------------------------------------------------------------------------------

    def windows(self, X: Any) -> NDArray[np.float64]:
        """The standardised input windows (n, n_lags, 3 * n_used) the method sees for a
        sequence of frames X (n, 3 * n_sensors) in g, all sensors available."""
        Xa, av = self._check_inputs(X, None)
        return self._windows(Xa, av[:, self._used_idx])

    def predict_window(self, W: Any) -> NDArray[np.float64]:
        """The method alone on one window (n_lags, 3 * n_used), all sensors available: the
        unsmoothed pose vector. What `tools/bench-model` times as the per-frame predict."""
        return self._method.predict_one(np.asarray(W, dtype=np.float64),
                                        np.ones(len(self.used_sensors), bool))[0]

    def stream(self, live_filter: Callable[[], Any] | None = None) -> StreamingEstimator:
        """A causal frame-by-frame estimator (own state; one per live stream).

        ``live_filter`` replaces the model's :meth:`causal_filter`: a factory called at every
        reset, returning a filter (``f(vector) -> vector``, e.g. a ``CausalLowPass`` or
        ``OneEuroFilter``) or None for no smoothing."""
        return StreamingEstimator(self, live_filter)

    # -- persistence ----------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model (atomically) as ``.npz`` + JSON header."""
        arrays = {f"m.{k}": v for k, v in self._method.to_arrays().items()}
        arrays.update(reference=self.reference, x_mean=self.x_mean, x_std=self.x_std)
        hdr = dict(self.header)
        hdr["params"] = self._method.get_params()
        save_model(path, arrays, hdr)


class StreamingEstimator:
    """Causal, O(1) per frame: a ring buffer of the last standardised frames for the window,
    the method on one row, and the live filter's state (the model's causal Butterworth unless
    ``live_filter`` gives another)."""

    def __init__(self, model: PoseModel, live_filter: Callable[[], Any] | None = None) -> None:
        self.model = model
        self._live_filter = live_filter or model.causal_filter
        self._lag_max = max(model.lags)
        self._lags = np.asarray(model.lags)
        self._rep3 = np.repeat(np.arange(len(model.used_sensors)), 3)
        L = self._lag_max + 1
        # ring rows of the window for each write position (oldest lag last); with pooled lags
        # every past frame (lag 0 … max) and the weights that combine them
        self._pool = F.lag_weights(model.lags, model._method.window_pool)
        rows = self._lags if self._pool is None else np.arange(L)
        self._window_rows = (np.arange(L)[:, None] - rows[None, :]) % L
        self.reset()

    def reset(self) -> None:
        """Forget the history (window and filter): the next frame starts a new sequence."""
        self._ring: NDArray[np.float64] | None = None
        self._pos = 0
        self._filter = self._live_filter()

    def step(self, accel_g: Any, available: Any) -> StreamStep:
        """Estimate the pose for one frame.

        Parameters
        ----------
        accel_g : array (n_sensors, 3)
            The frame in ``sensor_names`` order, g.
        available : bool array (n_sensors,)
        """
        m = self.model
        a = np.asarray(accel_g, dtype=np.float64)
        if a.shape != (m.n_sensors, 3):
            raise ValueError(f"accel_g: expected shape ({m.n_sensors}, 3), got {a.shape}")
        av = np.asarray(available, dtype=bool)
        if av.shape != (m.n_sensors,):
            raise ValueError(f"available: expected shape ({m.n_sensors},), got {av.shape}")
        # ufunc reductions, not ndarray.all()/any(): those add a Python layer (~2 µs each)
        fin = np.isfinite(a)
        if not np.logical_and.reduce(fin, axis=None):
            av = av & fin.all(axis=1)
            a = np.nan_to_num(a)
        au = av[m._used_idx]
        z = a.reshape(-1)[m._cols]
        z -= m.x_mean
        z /= m.x_std
        all_av = bool(np.logical_and.reduce(au))
        if not all_av:
            z[~au[self._rep3]] = 0.0
        L = self._lag_max + 1
        if self._ring is None:
            self._ring = np.repeat(z[None], L, axis=0)
            self._pos = 0
        else:
            self._pos = (self._pos + 1) % L
            self._ring[self._pos] = z
        W = self._ring[self._window_rows[self._pos]]
        if self._pool is not None:
            W = self._pool @ W
        if np.logical_or.reduce(au):
            v, c = m._method.predict_one(W, au)
        else:
            v, c = m.prior.copy(), -1
        if self._filter is not None:
            v = self._filter(v)
        q = m.to_canonical(F.decode_poses(v[None], m.reference))[0]
        flags: tuple[str, ...] = ()
        if not all_av:
            flags = ("sensor_missing",) if au.any() else ("sensor_missing", "no_sensors")
        blend = getattr(m._method, "last_blend", None)
        return StreamStep(q, c, blend, flags)


# -- load ------------------------------------------------------------------------------------------


def load_pose_model(path: str | os.PathLike[str]) -> PoseModel:
    """Read a model written by :meth:`PoseModel.save`; any problem raises ModelError naming
    the file (missing, not an archive, corrupt, wrong format/version, inconsistent arrays)."""
    name = os.fspath(path)
    header, arrays = load_model(path, MODEL_FORMAT, (MODEL_VERSION,))

    def bad(msg: str) -> ModelError:
        return ModelError(f"{name}: {msg}")

    try:
        lags = header["lags"]
        if not isinstance(lags, list) or not 1 <= len(lags) <= MAX_LAGS or not all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_LAG_FRAMES
                for v in lags):
            raise bad(f"lags: expected 1..{MAX_LAGS} frame offsets in 0..{MAX_LAG_FRAMES}, "
                      f"got {str(lags)[:80]}")
        lead = header.get("lead_frames", 0)
        if not isinstance(lead, int) or isinstance(lead, bool) or not (
                0 <= lead <= MAX_LEAD_FRAMES):
            raise bad(f"lead_frames: expected a whole number of frames in 0..{MAX_LEAD_FRAMES}, "
                      f"got {str(lead)[:40]}")
        method = header["method"]
        if method not in METHODS:
            raise bad(f"unknown method {method!r}; this wiimocapd knows {', '.join(METHODS)}")
        js = header["jointset"]
        nj = len(js["joints"])
        if len(js["parents"]) != nj or np.asarray(js["offsets_m"]).shape != (nj, 3):
            raise bad("joint set: names, parents and offsets disagree")
        Skeleton.from_json(js)
        layout = SensorLayout.from_json(header["layout"])
        used = list(header["used_sensors"])
        if not used or any(u not in layout.names for u in used):
            raise bad(f"used_sensors {used} not in the layout {list(layout.names)}")
        if list(header.get("sensor_names", layout.names)) != list(layout.names):
            raise bad("sensor_names disagree with the layout")
        if header.get("root_tilt_only") is not True:
            raise bad("expected root_tilt_only: true")
        for k in ("reference", "x_mean", "x_std"):
            if k not in arrays:
                raise bad(f"missing array {k!r}")
        ref = arrays["reference"].astype(np.float64)
        if ref.shape != (nj, 4):
            raise bad(f"reference: expected shape ({nj}, 4), got {ref.shape}")
        d = 3 * len(used)
        mu, sd = arrays["x_mean"].astype(np.float64), arrays["x_std"].astype(np.float64)
        if mu.shape != (d,) or sd.shape != (d,) or not np.all(sd > 0):
            raise bad(f"sensor scaler: expected {d} positive columns")
        for a in arrays.values():
            if a.dtype.kind == "f" and not np.isfinite(a).all():
                raise bad("non-finite values in the model arrays")
        params = header.get("params")
        if not isinstance(params, dict):
            raise bad("header: expected a 'params' object")
        marr = {k[2:]: v for k, v in arrays.items() if k.startswith("m.")}
        est = METHODS[method].from_arrays(marr, params, len(used))
        if tuple(header["lags"]) != est.window_lags:
            raise bad("lags in the header disagree with the method")
        model = PoseModel(est, header, ref, mu, sd)
        for key in ("cutoff_hz", "causal_cutoff_hz"):
            hz = getattr(model, key)
            if not hz < model.rate_hz / 2:  # also refuses NaN; <= 0 is "none", as always
                raise bad(f"smoothing {key}: expected a cutoff below Nyquist "
                          f"({model.rate_hz / 2:g} Hz) or 0 (none), got {hz:g}")
        # a dry run: shapes inside the method must agree with the joint set, and the live
        # estimator (its window buffers, the compiled step) must build and step
        q = model.predict(np.tile(mu.mean(), (2, 3 * len(layout))), smooth="none")
        if q.shape != (2, nj, 4) or not np.isfinite(q).all():
            raise bad("the method's output does not match the joint set")
        live = model.stream()
        for _ in range(2):
            step = live.step(np.zeros((model.n_sensors, 3)), np.ones(model.n_sensors, bool))
        if step.quat.shape != (nj, 4) or not np.isfinite(step.quat).all():
            raise bad("the live estimator's output does not match the joint set")
    except ModelError as err:
        if str(err).startswith(name):
            raise
        raise bad(str(err)) from err
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, ArithmeticError,
            MemoryError, RecursionError, np.linalg.LinAlgError) as err:
        raise bad(f"inconsistent model file ({type(err).__name__}: {err})") from err
    return model
