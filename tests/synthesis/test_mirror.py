"""Left-right mirroring of takes (training augmentation)."""

import numpy as np

from wiimocapd.synthesis.mirror import mirror_partner, mirror_positions_check, mirror_take
from wiimocapd.synthesis.takes import load_take


def test_mirrored_take_reproduces_the_reflected_positions(mocap_dir):
    take = load_take(mocap_dir / "dataset-1_guide_normal_001.bvh")
    mirrored = mirror_take(take)
    # the mirrored rotations on the unchanged skeleton put every joint where the reflection is
    assert mirror_positions_check(take, mirrored) < 1e-3
    names = list(take.skeleton.names)
    gp, _ = take.global_pose()
    gm, _ = mirrored.global_pose()
    # the right hand that guides (raised to ~1.24 m, the left stays below ~0.92 m) became the left
    top = {side: (gp[:, names.index(f"Hand_{side}"), 1].max(),
                  gm[:, names.index(f"Hand_{side}"), 1].max()) for side in "LR"}
    assert top["R"][0] > 1.1 > top["L"][0] and top["L"][1] > 1.1 > top["R"][1], top
    np.testing.assert_allclose(top["L"][1], top["R"][0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(mirrored.pose.local_rotations, axis=-1), 1.0,
                               atol=1e-9)
    # mirroring twice gives the take back
    twice = mirror_take(mirrored)
    np.testing.assert_allclose(twice.global_pose()[0], gp, atol=1e-6)


def test_partners():
    assert mirror_partner("UpperArm_L") == "UpperArm_R"
    assert mirror_partner("Foot_R") == "Foot_L"
    assert mirror_partner("Spine") == "Spine"
