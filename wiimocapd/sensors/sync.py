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


def estimate_sync(measured_forearms_g: NDArray[np.float64],
                  virtual_forearms_g: NDArray[np.float64], hand_l: NDArray[np.float64],
                  hand_r: NDArray[np.float64], rate_hz: float) -> SyncResult:
    """Offset, drift and confidence between a recording and its mocap take.

    Parameters
    ----------
    measured_forearms_g : ndarray of shape (n_rec, 2, 3)
        The recording's left and right forearm sensors at ``rate_hz`` (recording time from 0).
    virtual_forearms_g : ndarray of shape (n_mocap, 2, 3)
        The same sensors synthesised from the mocap at ``rate_hz`` (mocap time from 0).
    hand_l, hand_r : ndarray of shape (n_mocap, 3)
        Wrist positions in metres, for the "fists meet" check.

    Raises
    ------
    SyncError
        When no strike is found in the mocap or in the recording.
    """
    meet = hands_meet(hand_l, hand_r)
    sig_v = spike_signal(virtual_forearms_g, rate_hz)
    sig_m = spike_signal(measured_forearms_g, rate_hz)
    peaks_m = find_spikes(sig_m)
    if meet[0] is None and meet[1] is None:
        raise SyncError("no fist strike in the mocap: the hands never meet near the start or end "
                        f"(closest approach must be under {MEET_DISTANCE_M:.2f} m)")
    if peaks_m[0] is None and peaks_m[1] is None:
        raise SyncError("no fist strike in the recording: no spike on both forearm sensors "
                        f"above {SPIKE_THRESHOLD_G} g near the start or end")
    half = int(round(0.4 * rate_hz))
    lags: list[float] = []
    confs: list[float] = []
    strikes_v: list[float] = []
    strikes_m: list[float] = []
    for which in (0, 1):
        k_meet, k_meas = meet[which], peaks_m[which]
        if k_meet is None or k_meas is None:
            continue
        # the virtual spike nearest to where the hands meet is the mocap's strike instant
        lo, hi = max(0, k_meet - half), min(len(sig_v), k_meet + half + 1)
        k_virt = lo + int(np.argmax(sig_v[lo:hi]))
        lag, conf = _refine_lag(sig_m, sig_v, k_meas, k_virt, half_window=half,
                                max_shift=int(round(0.15 * rate_hz)))
        lags.append(lag)
        confs.append(conf)
        strikes_v.append(k_virt / rate_hz)
        strikes_m.append((k_virt + lag) / rate_hz)
    if not lags:
        raise SyncError("the strikes in the mocap and in the recording do not pair up "
                        "(one is at the start, the other at the end)")
    offset_frames_f = lags[0]
    drift = (lags[-1] - lags[0]) / rate_hz if len(lags) == 2 else 0.0
    confidence = float(np.mean(confs)) * (1.0 if len(lags) == 2 else 0.5)
    return SyncResult(offset_s=offset_frames_f / rate_hz,
                      offset_frames=int(round(offset_frames_f)), drift_s=drift,
                      confidence=confidence, rate_hz=rate_hz,
                      mocap_strikes_s=tuple(strikes_v), sensor_strikes_s=tuple(strikes_m))
