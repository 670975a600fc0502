"""The mounting estimate from still poses: recovers strap rotations, refuses bad poses by name."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wiimocapd.mounting.estimate import (
    CalibrationRefused,
    PoseHold,
    estimate_mounting,
)
from wiimocapd.mounting.poses import FORWARD_SQUAT, POSES, STAND, device_axes, expected_gravity

NAMES = ("forearm_l", "upperarm_l", "forearm_r", "upperarm_r", "shin_l", "thigh_l", "shin_r",
         "thigh_r")


def _holds(straps: list[Rotation], rng: np.random.Generator, noise_g: float = 0.01,
           n: int = 120, poses=POSES, wobble: dict[str, float] | None = None) -> list[PoseHold]:
    holds = []
    for pose in poses:
        a = np.empty((n, len(NAMES), 3))
        for i, name in enumerate(NAMES):
            u = expected_gravity(name, pose)
            amp = np.deg2rad((wobble or {}).get(name, 0.0))
            for k in range(n):  # a strap rotated by E reads E^T u; wobble: swinging about X
                sway = Rotation.from_rotvec([amp * np.sin(2 * np.pi * k / 40), 0.0, 0.0])
                a[k, i] = (straps[i].inv() * sway).apply(u)
        holds.append(PoseHold(pose, a + rng.normal(0.0, noise_g, a.shape),
                              np.ones((n, len(NAMES)), bool)))
    return holds


def _random_straps(rng: np.random.Generator) -> list[Rotation]:
    return [Rotation.from_rotvec(rng.normal(0.0, 0.08, 3))
            * Rotation.from_rotvec([0.0, rng.uniform(-np.pi / 4, np.pi / 4), 0.0])
            for _ in NAMES]


def test_nominal_frames_are_right_handed_and_read_gravity_along_the_bone_standing():
    for name in NAMES:
        for pose in POSES:
            m = device_axes(name, pose)
            assert np.allclose(m.T @ m, np.eye(3)) and np.isclose(np.linalg.det(m), 1.0)
        assert np.allclose(expected_gravity(name, STAND), [0.0, -1.0, 0.0])
    # arms forward: gravity fully across the arm bones, along the device X axis
    assert np.allclose(np.abs(expected_gravity("forearm_r", FORWARD_SQUAT)), [1.0, 0.0, 0.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_each_strap_rotation_roll_included(seed):
    rng = np.random.default_rng(seed)
    straps = _random_straps(rng)
    result = estimate_mounting(NAMES, _holds(straps, rng))
    for i, name in enumerate(NAMES):
        m = result.sensors[name]
        err = np.rad2deg((Rotation.from_matrix(m.rotation) * straps[i].inv()).magnitude())
        assert err < 1.0, (name, err)
        assert m.separation_deg > 20 and m.mismatch_deg < 2 and m.still_deg < 1.5


def test_applying_the_rotation_gives_the_nominal_reading():
    rng = np.random.default_rng(5)
    straps = _random_straps(rng)
    result = estimate_mounting(NAMES, _holds(straps, rng, noise_g=0.0))
    for i, name in enumerate(NAMES):
        raw = straps[i].inv().apply(expected_gravity(name, FORWARD_SQUAT))
        assert np.allclose(result.sensors[name].rotation @ raw,
                           expected_gravity(name, FORWARD_SQUAT), atol=1e-6)


def test_one_pose_only_is_refused_naming_every_sensor():
    rng = np.random.default_rng(0)
    holds = _holds(_random_straps(rng), rng, poses=(STAND,))
    with pytest.raises(CalibrationRefused) as err:
        estimate_mounting(NAMES, holds)
    assert len(err.value.problems) == len(NAMES)
    assert all(p.startswith(n + ": only one still pose") for p, n in zip(err.value.problems, NAMES))


def test_the_same_pose_twice_is_not_distinct():
    rng = np.random.default_rng(0)
    holds = _holds(_random_straps(rng), rng, poses=(STAND, STAND))
    holds[1] = PoseHold(FORWARD_SQUAT, holds[1].accel_g, holds[1].fresh)
    with pytest.raises(CalibrationRefused, match="forearm_l: 'stand' and 'forward' differ by only"):
        estimate_mounting(NAMES, holds)


def test_a_sensor_that_moved_is_refused_by_name_and_the_others_are_not_blamed():
    rng = np.random.default_rng(3)
    holds = _holds(_random_straps(rng), rng, wobble={"shin_r": 12.0})
    with pytest.raises(CalibrationRefused) as err:
        estimate_mounting(NAMES, holds)
    assert err.value.problems and all(p.startswith("shin_r: not still") for p in err.value.problems)


def test_a_sensor_without_data_is_refused():
    rng = np.random.default_rng(3)
    holds = _holds(_random_straps(rng), rng)
    fresh = holds[1].fresh.copy()
    fresh[:, NAMES.index("thigh_l")] = False  # Nunchuk unplugged during the second pose
    holds[1] = PoseHold(holds[1].pose, holds[1].accel_g, fresh)
    with pytest.raises(CalibrationRefused, match="thigh_l: no data while holding 'forward'"):
        estimate_mounting(NAMES, holds)


def test_a_leg_that_did_not_bend_is_not_distinct():
    rng = np.random.default_rng(4)
    straps = _random_straps(rng)
    holds = _holds(straps, rng)
    a = holds[1].accel_g.copy()
    i = NAMES.index("shin_l")
    a[:, i] = holds[0].accel_g[:, i]  # that knee stayed straight
    holds[1] = PoseHold(holds[1].pose, a, holds[1].fresh)
    with pytest.raises(CalibrationRefused, match=r"shin_l: .* differ by only"):
        estimate_mounting(NAMES, holds)


def test_only_selected_sensors_and_non_limb_names_are_skipped():
    rng = np.random.default_rng(6)
    holds = _holds(_random_straps(rng), rng)
    names = (*NAMES[:-1], "chest")
    result = estimate_mounting(names, holds, only=[0, 1, 7])
    assert set(result.sensors) == {"forearm_l", "upperarm_l"}
    assert result.skipped == {"chest": "not a limb segment"}
