"""Mounting rotation of each sensor from the gravity it read in still poses (pure numpy).

For sensor ``i`` with strap rotation ``E`` off its nominal frame, a still reading is
``m = E^T u`` where ``u`` is what the nominal strap reads in that pose
(:func:`~wiimocapd.mounting.poses.expected_gravity`). From one pose per direction, two distinct
poses fix ``E``: the primary pose (standing) is aligned exactly and the rotation about it is
chosen to fit the others (Wahba's problem with an infinite primary weight, scipy's
``align_vectors``). Applying ``E`` to every later reading (``a_nominal = E a``) gives the model
the frame it was trained on.

Refusals name the sensor and why: no data during a hold, not still (the direction of its reading
wandered, or its magnitude was not ~1 g: it was moving), poses not distinct at that sensor (the
second pose did not tilt its bone), or a pose that does not look like the template at all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..errors import WiimocapError
from .poses import CalibrationPose, expected_gravity, segment_of

#: Largest RMS wander (deg) of a sensor's reading direction during a hold that counts as still.
STILL_MAX_DEG = 3.0
#: Largest mean |(|a| - 1 g)| during a hold: more means the sensor was accelerating.
STILL_MAX_NORM_G = 0.08
#: Smallest angle between the gravity a sensor read in the primary and in another pose.
MIN_SEPARATION_DEG = 12.0
#: Largest difference between measured and template angle between the poses: more means the
#: pose held was not the one asked for (or the sensor is on another segment).
MAX_MISMATCH_DEG = 35.0
#: Fewest fresh frames of a sensor in one hold.
MIN_HOLD_FRAMES = 20


class CalibrationRefused(WiimocapError):
    """The poses do not give a trustworthy calibration; ``problems`` says which sensor and why."""

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        super().__init__("calibration refused: " + "; ".join(self.problems))


@dataclass(frozen=True)
class PoseHold:
    """The frames of one held pose: readings (n, n_sensors, 3) in g and which were fresh."""

    pose: CalibrationPose
    accel_g: NDArray[np.float64]
    fresh: NDArray[np.bool_]


@dataclass(frozen=True)
class SensorMounting:
    """One sensor's result: ``rotation`` maps its readings to the nominal strap frame.

    Quality figures: ``still_deg`` the largest RMS wander of its reading in a hold,
    ``separation_deg`` the angle between its gravity in the primary and the second pose (roll
    is found from the part across the bone: the larger, the better), ``mismatch_deg`` how far
    that angle is from the template's (how differently from the instructions the pose was
    held), ``roll_sd_deg`` the noise-limited uncertainty of the roll about the bone, and
    ``angle_deg`` the size of the correction.
    """

    sensor: str
    rotation: NDArray[np.float64]
    still_deg: float
    separation_deg: float
    mismatch_deg: float
    roll_sd_deg: float

    @property
    def angle_deg(self) -> float:
        return float(np.rad2deg(Rotation.from_matrix(self.rotation).magnitude()))

    def quality(self) -> dict[str, float]:
        return {"angle_deg": round(self.angle_deg, 2), "still_deg": round(self.still_deg, 2),
                "separation_deg": round(self.separation_deg, 2),
                "mismatch_deg": round(self.mismatch_deg, 2),
                "roll_sd_deg": round(self.roll_sd_deg, 2)}


@dataclass(frozen=True)
class MountingResult:
    """Every calibrated sensor, by name, plus the sensors left out (and why)."""

    sensors: dict[str, SensorMounting]
    skipped: dict[str, str] = field(default_factory=dict)


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _angle_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(np.rad2deg(np.arccos(np.clip(_unit(a) @ _unit(b), -1.0, 1.0))))


def _hold_mean(sensor: str, hold: PoseHold, i: int
               ) -> tuple[NDArray[np.float64] | None, float, str]:
    """Mean reading direction of sensor ``i`` in a hold, its RMS wander (deg), or a problem."""
    a = hold.accel_g[hold.fresh[:, i], i]
    name = hold.pose.name
    if len(a) < MIN_HOLD_FRAMES:
        return None, 0.0, (f"{sensor}: no data while holding '{name}' ({len(a)} fresh frames, "
                           f"needs {MIN_HOLD_FRAMES}; is it connected?)")
    norms = np.linalg.norm(a, axis=1)
    if not np.all(np.isfinite(norms)) or np.any(norms < 1e-6):
        return None, 0.0, f"{sensor}: invalid readings while holding '{name}'"
    mean = _unit(a.mean(axis=0))
    wander = float(np.sqrt(np.mean(np.rad2deg(np.arccos(np.clip(_unit(a) @ mean, -1, 1))) ** 2)))
    accel = float(np.mean(np.abs(norms - 1.0)))
    if wander > STILL_MAX_DEG:
        return None, wander, (f"{sensor}: not still while holding '{name}' (its reading moved "
                              f"{wander:.1f}° RMS, at most {STILL_MAX_DEG:g}° is still)")
    if accel > STILL_MAX_NORM_G:
        return None, wander, (f"{sensor}: not still while holding '{name}' (it read "
                              f"{accel:.2f} g off 1 g on average: it was moving)")
    return mean, wander, ""


def estimate_mounting(sensor_names: Sequence[str], holds: Sequence[PoseHold],
                      only: Sequence[int] | None = None) -> MountingResult:
    """Mounting rotations of the sensors at positions ``only`` (default: every limb sensor).

    ``holds[0]`` is the primary pose. Raises :class:`CalibrationRefused` listing every sensor
    that failed; nothing is returned for part of the sensors.
    """
    names = list(sensor_names)
    idx = list(range(len(names))) if only is None else list(only)
    problems: list[str] = []
    skipped: dict[str, str] = {}
    if len(holds) < 2:
        got = f"'{holds[0].pose.name}'" if holds else "none"
        raise CalibrationRefused([f"{names[i]}: only one still pose ({got}); the roll about "
                                  "the bone needs a second pose" for i in idx]
                                 if holds else ["no pose was held"])
    out: dict[str, SensorMounting] = {}
    for i in idx:
        sensor = names[i]
        if segment_of(sensor) is None:
            skipped[sensor] = "not a limb segment"
            continue
        means, wanders, bad = [], [], []
        for hold in holds:
            m, w, problem = _hold_mean(sensor, hold, i)
            wanders.append(w)
            if problem:
                bad.append(problem)
            means.append(m)
        if bad:
            problems.extend(bad)
            continue
        measured = np.stack(means)  # type: ignore[arg-type]
        template = np.stack([expected_gravity(sensor, h.pose) for h in holds])
        seps = [_angle_deg(measured[0], measured[k]) for k in range(1, len(holds))]
        k_best = int(np.argmax(seps)) + 1
        sep = seps[k_best - 1]
        if sep < MIN_SEPARATION_DEG:
            other = holds[k_best].pose.name
            hint = ("one pose only: it did not move between them" if sep < 3.0 else
                    "tilt this limb further in the second pose")
            problems.append(f"{sensor}: '{holds[0].pose.name}' and '{other}' differ by only "
                            f"{sep:.1f}° at this sensor (needs {MIN_SEPARATION_DEG:g}°; {hint})")
            continue
        mismatch = abs(sep - _angle_deg(template[0], template[k_best]))
        if mismatch > MAX_MISMATCH_DEG:
            problems.append(f"{sensor}: the poses differ by {sep:.0f}° at this sensor where "
                            f"{_angle_deg(template[0], template[k_best]):.0f}° was expected "
                            f"(pose not as instructed, or the sensor is not on its {sensor})")
            continue
        weights = np.ones(len(holds))
        weights[0] = np.inf
        rot, _ = Rotation.align_vectors(template, measured, weights=weights)
        roll_sd = float(np.rad2deg(np.deg2rad(max(wanders)) / np.sqrt(MIN_HOLD_FRAMES)
                                   / np.sin(np.deg2rad(sep))))
        out[sensor] = SensorMounting(sensor, rot.as_matrix(), max(wanders), sep, mismatch,
                                     roll_sd)
    if problems:
        raise CalibrationRefused(problems)
    return MountingResult(out, skipped)

