"""Align a sensor recording with its mocap take by the fist strikes (paper section 4.2).

The performer strikes fists before and after the action. In the mocap the strike is the frame
where the hands meet; in the sensors it is a simultaneous spike on both forearm accelerometers.
We find each strike in both streams, refine the sensor-minus-mocap lag by cross-correlating the
spike signal of the recording with the one of virtual sensors computed from the mocap itself,
and report the offset at the start, the drift to the end strike, and a confidence.

Convention: ``offset_s`` is the time of an event in the recording minus its time in the mocap
(the ``X`` that ``synth --offset-s X`` applies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import median_filter

from ..errors import SyncError

#: Hands closer than this (wrist joints, metres) can be a strike; fists are ~8 cm thick each.
MEET_DISTANCE_M = 0.30
#: A strike spike must exceed this on both forearms (g, after removing the slow component).
SPIKE_THRESHOLD_G = 0.8
#: Strikes are looked for in the first and last part of a take.
SEARCH_FRACTION = 0.35


@dataclass(frozen=True)
class SyncResult:
    """Where the strikes are and how the two streams line up."""

    offset_s: float
    offset_frames: int
    drift_s: float
    confidence: float
    rate_hz: float
    mocap_strikes_s: tuple[float, ...]
    sensor_strikes_s: tuple[float, ...]

    def to_json(self) -> dict[str, object]:
        return {
            "offset_s": round(self.offset_s, 6),
            "offset_frames": self.offset_frames,
            "drift_s": round(self.drift_s, 6),
            "confidence": round(self.confidence, 4),
            "rate_hz": self.rate_hz,
            "mocap_strikes_s": [round(t, 4) for t in self.mocap_strikes_s],
            "sensor_strikes_s": [round(t, 4) for t in self.sensor_strikes_s],
        }


def spike_signal(accel_g: NDArray[np.float64], rate_hz: float) -> NDArray[np.float64]:
    """Per-frame strike evidence for a pair of forearm sensors, shape (n_frames,).

    The fast part of each sensor's reading (minus a 0.25 s running median) has a large norm at an
    impact; taking the smaller of the two forearms keeps only what both hands felt at once.

    Parameters
    ----------
    accel_g : ndarray of shape (n_frames, 2, 3)
    """
    width = max(3, int(round(0.25 * rate_hz)) | 1)
    slow = median_filter(accel_g, size=(width, 1, 1), mode="nearest")
    fast = np.linalg.norm(accel_g - slow, axis=-1)
    return np.min(fast, axis=1)


def _peak_in(signal: NDArray[np.float64], lo: int, hi: int, threshold: float) -> int | None:
    seg = signal[lo:hi]
    if seg.size == 0:
        return None
    k = int(np.argmax(seg))
    return lo + k if seg[k] >= threshold else None


def find_spikes(signal: NDArray[np.float64], threshold: float = SPIKE_THRESHOLD_G,
                search_fraction: float = SEARCH_FRACTION) -> tuple[int | None, int | None]:
    """Frame of the strongest spike in the first and in the last part of the signal."""
    n = len(signal)
    w = max(1, int(n * search_fraction))
    return _peak_in(signal, 0, w, threshold), _peak_in(signal, n - w, n, threshold)


def hands_meet(hand_l: NDArray[np.float64], hand_r: NDArray[np.float64],
               search_fraction: float = SEARCH_FRACTION,
               meet_m: float = MEET_DISTANCE_M) -> tuple[int | None, int | None]:
    """Frame where the hands are closest in the first and last part, if they come close enough.

    Parameters
    ----------
    hand_l, hand_r : ndarray of shape (n_frames, 3)
        Wrist positions in metres.
    """
    d = np.linalg.norm(hand_l - hand_r, axis=-1)
    n = len(d)
    w = max(1, int(n * search_fraction))
    out: list[int | None] = []
    for lo, hi in ((0, w), (n - w, n)):
        seg = d[lo:hi]
        k = lo + int(np.argmax(seg <= seg.min() + 0.01))  # first frame at the closest approach
        out.append(k if d[k] <= meet_m else None)
    return out[0], out[1]


def _refine_lag(sig_meas: NDArray[np.float64], sig_virt: NDArray[np.float64], k_meas: int,
                k_virt: int, half_window: int, max_shift: int) -> tuple[float, float]:
    """Sub-frame lag (measured minus virtual, frames) around one strike, and its correlation."""
    lo_v, hi_v = max(0, k_virt - half_window), min(len(sig_virt), k_virt + half_window + 1)
    tmpl = sig_virt[lo_v:hi_v]
    tmpl = tmpl - tmpl.mean()
    best, best_c, scores = 0, -np.inf, {}
    coarse = k_meas - k_virt
    for s in range(coarse - max_shift, coarse + max_shift + 1):
        lo_m, hi_m = lo_v + s, hi_v + s
        if lo_m < 0 or hi_m > len(sig_meas):
            continue
        seg = sig_meas[lo_m:hi_m] - sig_meas[lo_m:hi_m].mean()
        denom = np.linalg.norm(seg) * np.linalg.norm(tmpl)
        c = float(seg @ tmpl / denom) if denom > 0 else 0.0
        scores[s] = c
        if c > best_c:
            best, best_c = s, c
    if best_c == -np.inf:
        return float(coarse), 0.0
    lag = float(best)
    if best - 1 in scores and best + 1 in scores:  # parabolic sub-frame refinement
        a, b, c = scores[best - 1], scores[best], scores[best + 1]
        den = a - 2 * b + c
        if den < 0:
            lag += 0.5 * (a - c) / den
    return lag, max(0.0, best_c)


def _coarse_lag(sig_m: NDArray[np.float64], sig_v: NDArray[np.float64], max_lag: int) -> int:
    """Whole-take lag (measured minus virtual, frames) maximising the normalised correlation."""
    best, best_c = 0, -np.inf
    n_m, n_v = len(sig_m), len(sig_v)
    for lag in range(-max_lag, max_lag + 1):
        lo_v, hi_v = max(0, -lag), min(n_v, n_m - lag)
        if hi_v - lo_v < n_v // 4:
            continue
        a = sig_v[lo_v:hi_v]
        b = sig_m[lo_v + lag:hi_v + lag]
        den = np.sqrt((a @ a) * (b @ b))
        c = float(a @ b / den) if den > 0 else 0.0
        if c > best_c:
            best, best_c = lag, c
    return best


def mocap_strikes(sig_v: NDArray[np.float64], hand_l: NDArray[np.float64],
                  hand_r: NDArray[np.float64], search_fraction: float = SEARCH_FRACTION,
                  meet_m: float = MEET_DISTANCE_M, threshold: float = SPIKE_THRESHOLD_G
                  ) -> tuple[int | None, int | None]:
    """The strike frames of a take: the first (last) two-forearm spike while the hands touch.

    The strikes come before and after the action, so the earliest qualifying spike in the first
    part of the take and the latest in the last part are taken (an action can bring the hands
    together too, e.g. a boxing guard), each refined to its local maximum.
    """
    d = np.linalg.norm(hand_l - hand_r, axis=-1)
    near = np.convolve((d <= meet_m).astype(float), np.ones(7), mode="same") > 0
    ok = near & (sig_v >= threshold)
    n = len(sig_v)
    w = max(1, int(n * search_fraction))
    out: list[int | None] = []
    for lo, hi, pick in ((0, w, 0), (n - w, n, -1)):
        idx = np.nonzero(ok[lo:hi])[0]
        if idx.size == 0:
            out.append(None)
            continue
        k = lo + int(idx[pick])
        a, b = max(0, k - 5), min(n, k + 6)
        out.append(a + int(np.argmax(np.where(near[a:b], sig_v[a:b], 0.0))))
    return out[0], out[1]


def estimate_sync(measured_forearms_g: NDArray[np.float64],
                  virtual_forearms_g: NDArray[np.float64], hand_l: NDArray[np.float64],
                  hand_r: NDArray[np.float64], rate_hz: float,
                  max_offset_s: float = 5.0) -> SyncResult:
    """Offset, drift and confidence between a recording and its mocap take.

    The strikes are found in the mocap (hands together and a spike on both virtual forearm
    sensors); a whole-take correlation of the spike signals gives the coarse lag, and a
    template match around each strike refines it to a fraction of a frame.

    Parameters
    ----------
    measured_forearms_g : ndarray of shape (n_rec, 2, 3)
        The recording's left and right forearm sensors at ``rate_hz`` (recording time from 0).
    virtual_forearms_g : ndarray of shape (n_mocap, 2, 3)
        The same sensors synthesised from the mocap at ``rate_hz`` (mocap time from 0).
    hand_l, hand_r : ndarray of shape (n_mocap, 3)
        Wrist positions in metres.
    max_offset_s : float
        Largest offset searched.

    Raises
    ------
    SyncError
        When no strike is found in the mocap or in the recording.
    """
    sig_v = spike_signal(virtual_forearms_g, rate_hz)
    sig_m = spike_signal(measured_forearms_g, rate_hz)
    strikes = mocap_strikes(sig_v, hand_l, hand_r)
    if strikes[0] is None and strikes[1] is None:
        raise SyncError("no fist strike in the mocap: the hands never meet with a spike near "
                        f"the start or end (hands within {MEET_DISTANCE_M:.2f} m, both forearms "
                        f"above {SPIKE_THRESHOLD_G} g)")
    if sig_m.size == 0 or sig_m.max() < SPIKE_THRESHOLD_G:
        raise SyncError("no fist strike in the recording: no spike on both forearm sensors "
                        f"above {SPIKE_THRESHOLD_G} g")
    max_lag = int(round(max_offset_s * rate_hz))
    if strikes[0] is not None and strikes[1] is not None:
        # beyond half the strike spacing the start strike could pair with the end one
        max_lag = min(max_lag, (strikes[1] - strikes[0]) // 2 - 1)
    coarse = _coarse_lag(sig_m, sig_v, max_lag)
    half = int(round(0.4 * rate_hz))
    lags: list[float] = []
    confs: list[float] = []
    strikes_v: list[float] = []
    for k_virt in strikes:
        if k_virt is None:
            continue
        k_meas = k_virt + coarse
        if not 0 <= k_meas < len(sig_m) or sig_m[max(0, k_meas - 3):k_meas + 4].max() < (
                SPIKE_THRESHOLD_G):
            continue  # this strike is outside the recording or not seen there
        lag, conf = _refine_lag(sig_m, sig_v, k_meas, k_virt, half_window=half,
                                max_shift=int(round(0.1 * rate_hz)))
        lags.append(lag)
        confs.append(conf)
        strikes_v.append(k_virt / rate_hz)
    if not lags:
        raise SyncError("no fist strike in the recording where the mocap has one")
    drift = (lags[-1] - lags[0]) / rate_hz if len(lags) == 2 else 0.0
    confidence = float(np.mean(confs)) * (1.0 if len(lags) == 2 else 0.5)
    return SyncResult(offset_s=lags[0] / rate_hz, offset_frames=int(round(lags[0])),
                      drift_s=drift, confidence=confidence, rate_hz=rate_hz,
                      mocap_strikes_s=tuple(strikes_v),
                      sensor_strikes_s=tuple(v + lag / rate_hz for v, lag in zip(strikes_v, lags)))
