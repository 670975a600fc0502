"""Left-right mirroring of takes (training augmentation)."""

import numpy as np

from wiimocapd.sensors.mirror import mirror_partner, mirror_positions_check, mirror_take
from wiimocapd.sensors.takes import load_take


def test_mirrored_take_reproduces_the_reflected_positions(mocap_dir):
    take = load_take(mocap_dir / "dataset-2_wave-right-hand_normal_001.bvh")
    mirrored = mirror_take(take)
    # the mirrored rotations on the unchanged skeleton put every joint where the reflection is
    assert mirror_positions_check(take, mirrored) < 1e-3
    names = list(take.skeleton.names)
    gp, _ = take.global_pose()
    gm, _ = mirrored.global_pose()
    # the right-hand wave became a left-hand wave
    assert gp[:, names.index("Hand_R"), 1].max() > 1.5 > gm[:, names.index("Hand_R"), 1].max()
    assert gm[:, names.index("Hand_L"), 1].max() > 1.5
    np.testing.assert_allclose(np.linalg.norm(mirrored.pose.local_rotations, axis=-1), 1.0,
                               atol=1e-9)
    # mirroring twice gives the take back
    twice = mirror_take(mirrored)
    np.testing.assert_allclose(twice.global_pose()[0], gp, atol=1e-6)


def test_partners():
    assert mirror_partner("UpperArm_L") == "UpperArm_R"
    assert mirror_partner("Foot_R") == "Foot_L"
    assert mirror_partner("Spine") == "Spine"
