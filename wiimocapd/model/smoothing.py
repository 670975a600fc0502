"""Low-pass smoothing of pose/feature sequences: the paper's post-processing step [XIE §5] in an
offline zero-phase form (evaluation) and two causal forms for the live 60-100 Hz stream.

All filters work on frames of shape (n_features,) or sequences of shape (n_frames, n_features)
(filtering along axis 0). Constructing a filter stores its hyperparameters only; state appears
at the first call and ``reset()`` removes it. Quaternion outputs must be hemisphere-aligned before
filtering and renormalised after it.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from wiimocapd.model._base import BaseEstimator

__all__ = ["CausalLowPass", "OneEuroFilter", "ZeroPhaseLowPass"]


def _positive(name: str, value: object) -> float:
    """Return ``value`` as a float or raise ValueError unless it is a finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name}: expected a number > 0, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}: expected a number > 0, got {value!r}")
    return v


def _butter_sos(cutoff_hz: object, rate_hz: object, order: object) -> NDArray[np.float64]:
    """Design a Butterworth low-pass after checking the cutoff is below Nyquist."""
    fc, fs = _positive("cutoff_hz", cutoff_hz), _positive("rate_hz", rate_hz)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order: expected a positive int, got {order!r}")
    if fc >= fs / 2:
        raise ValueError(f"cutoff_hz: expected < rate_hz/2 = {fs / 2:g} (Nyquist), got {fc:g}")
    return np.asarray(signal.butter(int(order), fc, btype="low", fs=fs, output="sos"))


def _as_sequence(X: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """Return X as (n_frames, n_features) float64 and whether it was 1-D (one feature)."""
    arr = np.asarray(X, dtype=np.float64)
    if arr.ndim == 1:
        return arr[:, None], True
    if arr.ndim != 2:
        raise ValueError(
            f"X: expected shape (n_frames,) or (n_frames, n_features), got {arr.shape}"
        )
    return arr, False


class ZeroPhaseLowPass(BaseEstimator):
    """Butterworth low-pass run forwards and backwards (``sosfiltfilt``): no lag, offline only.

    The effective magnitude response is |H|² (twice the order's roll-off, -6 dB at the
    cutoff). Sequences shorter than scipy's default padding use ``padlen = n_frames - 1``; a
    single frame is returned unchanged.

    Parameters
    ----------
    cutoff_hz : float, default=6.0
    rate_hz : float, default=60.0
    order : int, default=2
    """

    def __init__(self, cutoff_hz: float = 6.0, rate_hz: float = 60.0, order: int = 2) -> None:
        self.cutoff_hz = cutoff_hz
        self.rate_hz = rate_hz
        self.order = order

    def filter(self, X: ArrayLike) -> NDArray[np.float64]:
        """Smooth a whole sequence along time.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_frames,)

        Returns
        -------
        Xf : ndarray of the same shape
        """
        sos = _butter_sos(self.cutoff_hz, self.rate_hz, self.order)
        Xa, one_d = _as_sequence(X)
        n = Xa.shape[0]
        if n < 2:
            out = Xa.copy()
        else:
            # scipy's default padlen for sosfiltfilt (signal/_signaltools.py)
            zeros = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
            ntaps = 2 * sos.shape[0] + 1 - zeros
            out = signal.sosfiltfilt(sos, Xa, axis=0, padlen=min(3 * ntaps, n - 1))
        return out[:, 0] if one_d else out

    __call__ = filter


class CausalLowPass(BaseEstimator):
    """Butterworth low-pass applied causally with carried state (``sosfilt`` semantics).

    ``order=1`` is the one-pole (plus a zero at Nyquist) bilinear design. The state is started in
    steady state at the first frame (``sosfilt_zi`` × x₀), so a constant input passes unchanged
    and there is no start-up transient. Output at frame t depends only on frames ≤ t; the price is
    group delay (≈ 1/(2π·cutoff)·√2 s for order 2 at low frequency).

    Parameters
    ----------
    cutoff_hz : float, default=6.0
    rate_hz : float, default=60.0
    order : int, default=2
    """

    def __init__(self, cutoff_hz: float = 6.0, rate_hz: float = 60.0, order: int = 2) -> None:
        self.cutoff_hz = cutoff_hz
        self.rate_hz = rate_hz
        self.order = order

    def reset(self) -> None:
        """Forget the state; the next frame restarts the filter."""
        for k in ("_zi", "_sos", "_S", "_M"):
            self.__dict__.pop(k, None)

    def _start(self, x0: NDArray[np.float64]) -> None:
        """Create the state from the first frame."""
        self._sos = _butter_sos(self.cutoff_hz, self.rate_hz, self.order)
        ns = len(self._sos)
        # per-frame state-space form of the cascade: [y, z'] = M @ [x, z], with z the sosfilt
        # state (n_sections, 2) flattened; one matmul per frame instead of ~8 ops per section.
        # M is read off the direct-form II transposed recursion applied to unit vectors.
        M = np.zeros((1 + 2 * ns, 1 + 2 * ns))
        for k in range(1 + 2 * ns):
            u = np.zeros(1 + 2 * ns)
            u[k] = 1.0
            y, z = u[0], u[1:].reshape(ns, 2).copy()
            for sec, (b0, b1, b2, _, a1, a2) in enumerate(self._sos):
                out = b0 * y + z[sec, 0]
                z[sec] = b1 * y - a1 * out + z[sec, 1], b2 * y - a2 * out
                y = out
            M[0, k] = y
            M[1:, k] = z.reshape(-1)
        self._M = M
        # S = [x; z]; zi (n_sections, 2, n_features) is a view of it, started in steady state
        self._S = np.empty((1 + 2 * ns, len(x0)))
        self._zi = self._S[1:].reshape(ns, 2, len(x0))
        self._zi[...] = signal.sosfilt_zi(self._sos)[:, :, None] * x0[None, None, :]

    def __call__(self, x: ArrayLike, t: float | None = None) -> NDArray[np.float64]:
        """Filter one frame (``t`` is accepted for interface symmetry and ignored: fixed rate).

        Parameters
        ----------
        x : array-like of shape (n_features,)

        Returns
        -------
        y : ndarray of shape (n_features,)
        """
        xa = np.asarray(x, dtype=np.float64)
        if xa.ndim != 1:
            raise ValueError(f"x: expected one frame of shape (n_features,), got {xa.shape}")
        if self.__dict__.get("_zi") is None:
            self._start(xa)
        elif self._S.shape[1] != xa.shape[0]:
            raise ValueError(f"x: expected {self._S.shape[1]} features, got {xa.shape[0]}")
        S = self._S
        S[0] = xa
        T = self._M @ S
        S[1:] = T[1:]
        return T[0]

    def filter(self, X: ArrayLike) -> NDArray[np.float64]:
        """Filter a sequence, continuing from (and updating) the current state.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_frames,)

        Returns
        -------
        Y : ndarray of the same shape
        """
        Xa, one_d = _as_sequence(X)
        if Xa.shape[0] == 0:
            return Xa[:, 0] if one_d else Xa
        if self.__dict__.get("_zi") is None:
            self._start(Xa[0])
        elif self._zi.shape[2] != Xa.shape[1]:
            raise ValueError(f"X: expected {self._zi.shape[2]} features, got {Xa.shape[1]}")
        Y, self._zi[...] = signal.sosfilt(self._sos, Xa, axis=0, zi=self._zi)
        return Y[:, 0] if one_d else Y


def _alpha(te: float, cutoff_hz: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    """Smoothing factor of a one-pole low-pass: α = 1/(1 + τ/Tₑ), τ = 1/(2π f_c) [Casiez 2012]."""
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / te)


class OneEuroFilter(BaseEstimator):
    """The 1€ filter (Casiez, Roussel & Vogel, CHI 2012): a one-pole low-pass whose cutoff rises
    with speed, so a still pose is de-jittered hard and a fast one lags little. Causal.

    Per frame (Tₑ from timestamps when given, else 1/rate_hz)::

        dx  = (x - x̂_prev)/Tₑ                       # x̂_prev: previous *filtered* value
        dx̂  = α(Tₑ, d_cutoff_hz)·dx + (1-α)·dx̂_prev
        f_c = min_cutoff_hz + beta·speed(dx̂)
        x̂   = α(Tₑ, f_c)·x + (1-α)·x̂_prev

    as in the authors' Python reference (casiez/OneEuroFilter, 2019 version). The first frame
    passes through unchanged. With ``speed="vector"`` (default) one cutoff is shared by the
    whole frame, driven by the Euclidean norm of dx̂, so all coordinates of a pose (or of one
    quaternion) are smoothed alike; ``speed="feature"`` filters each coordinate independently,
    which is the scalar filter applied per column.

    Parameters
    ----------
    rate_hz : float, default=60.0
        Nominal rate, used when ``t`` is not given or does not increase.
    min_cutoff_hz : float, default=1.0
        Cutoff at zero speed (lower → less jitter, more lag at rest).
    beta : float, default=0.0
        Speed coefficient (higher → less lag when moving), in Hz per (unit/s).
    d_cutoff_hz : float, default=1.0
        Cutoff of the derivative's low-pass.
    speed : {"vector", "feature"}, default="vector"
    """

    def __init__(
        self,
        rate_hz: float = 60.0,
        min_cutoff_hz: float = 1.0,
        beta: float = 0.0,
        d_cutoff_hz: float = 1.0,
        speed: Literal["vector", "feature"] = "vector",
    ) -> None:
        self.rate_hz = rate_hz
        self.min_cutoff_hz = min_cutoff_hz
        self.beta = beta
        self.d_cutoff_hz = d_cutoff_hz
        self.speed = speed

    def reset(self) -> None:
        """Forget the state; the next frame passes through and restarts the filter."""
        for key in ("_x_hat", "_dx_hat", "_t_prev"):
            self.__dict__.pop(key, None)

    def _check_params(self) -> None:
        """Validate hyperparameters at the first frame."""
        _positive("rate_hz", self.rate_hz)
        _positive("min_cutoff_hz", self.min_cutoff_hz)
        _positive("d_cutoff_hz", self.d_cutoff_hz)
        b = self.beta
        if isinstance(b, bool) or not isinstance(b, (int, float, np.number)) or not b >= 0:
            raise ValueError(f"beta: expected a number >= 0, got {b!r}")
        if self.speed not in ("vector", "feature"):
            raise ValueError(f'speed: expected "vector" or "feature", got {self.speed!r}')

    def __call__(self, x: ArrayLike, t: float | None = None) -> NDArray[np.float64]:
        """Filter one frame.

        Parameters
        ----------
        x : array-like of shape (n_features,)
        t : float, optional
            Timestamp in seconds; Tₑ = t - t_prev (re-estimated every frame, for jittery
            Bluetooth arrival times). Without it, or if it does not increase, Tₑ = 1/rate_hz.

        Returns
        -------
        y : ndarray of shape (n_features,)
        """
        xa = np.asarray(x, dtype=np.float64)
        if xa.ndim != 1:
            raise ValueError(f"x: expected one frame of shape (n_features,), got {xa.shape}")
        x_hat = self.__dict__.get("_x_hat")
        if x_hat is None:
            self._check_params()
            self._x_hat = xa.copy()
            self._dx_hat = np.zeros_like(xa)
            self._t_prev = t
            return xa.copy()
        if x_hat.shape != xa.shape:
            raise ValueError(f"x: expected {x_hat.shape[0]} features, got {xa.shape[0]}")
        te = 1.0 / float(self.rate_hz)
        if t is not None and self._t_prev is not None and t > self._t_prev:
            te = float(t) - float(self._t_prev)
        if t is not None:
            self._t_prev = t
        dx = (xa - x_hat) / te
        a_d = _alpha(te, float(self.d_cutoff_hz))
        dx_hat = a_d * dx + (1.0 - a_d) * self._dx_hat
        spd = float(np.linalg.norm(dx_hat)) if self.speed == "vector" else np.abs(dx_hat)
        a = _alpha(te, float(self.min_cutoff_hz) + float(self.beta) * spd)
        self._x_hat = a * xa + (1.0 - a) * x_hat
        self._dx_hat = dx_hat
        return self._x_hat.copy()

    def filter(self, X: ArrayLike, t: ArrayLike | None = None) -> NDArray[np.float64]:
        """Filter a sequence frame by frame, continuing from (and updating) the current state.

        Parameters
        ----------
        X : array-like of shape (n_frames, n_features) or (n_frames,)
        t : array-like of shape (n_frames,), optional
            Timestamps in seconds.

        Returns
        -------
        Y : ndarray of the same shape
        """
        Xa, one_d = _as_sequence(X)
        ts = None if t is None else np.asarray(t, dtype=np.float64)
        if ts is not None and ts.shape != (Xa.shape[0],):
            raise ValueError(f"t: expected shape ({Xa.shape[0]},), got {ts.shape}")
        Y = np.empty_like(Xa)
        for i in range(Xa.shape[0]):
            Y[i] = self(Xa[i], None if ts is None else float(ts[i]))
        return Y[:, 0] if one_d else Y
