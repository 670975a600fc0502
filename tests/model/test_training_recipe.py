"""Training on the whole motion set: balanced sampling, step-based training, the clip cache,
the recipes and the style-and-take-disjoint split."""

from pathlib import Path

import numpy as np
import pytest

import wiimocapd.training.dataset as database
from wiimocapd.training.dataset import ClipCache, build_from_bvh, clip_seed
from wiimocapd.errors import ModelError
from wiimocapd.model import features as F
from wiimocapd.model.balance import balanced_weights, clip_group
from wiimocapd.model.methods.network import MLP
from wiimocapd.skeleton import quat
from wiimocapd.training.fit import train_model
from wiimocapd.model.splits import TEST, TEST_STYLES, large_split_names
from wiimocapd.training.recipes import FULL, Recipe, training_database

from synthetic_db import synthetic_db

MOCAP = Path(__file__).resolve().parents[2] / "fixtures" / "mocap"
A, B = MOCAP / "dataset-1_bow_normal_001.bvh", MOCAP / "dataset-1_walk_normal_001.bvh"


def test_clip_group_reads_the_dataset_naming_and_its_variants():
    assert clip_group("dataset-2_wave-left-hand_feminine_017") == ("dataset-2_wave-left-hand",
                                                                    "feminine")
    assert clip_group("dataset-1_walk_happy_001+mirror@0.8x") == ("dataset-1_walk", "happy")
    assert clip_group("my_take") == ("my_take", "")


def test_balanced_weights_give_each_content_then_each_style_an_equal_share():
    names = ["dataset-2_walk_normal_001", "dataset-2_walk_normal_002", "dataset-2_walk_active_001",
             "dataset-1_punch_normal_001"]
    # clip 0 has 300 rows, clip 1 100, clip 2 50, clip 3 10
    clip = np.repeat([0, 1, 2, 3], [300, 100, 50, 10])
    w = balanced_weights(clip, names)
    assert w is not None and w.sum() == pytest.approx(1.0)
    share = np.bincount(clip, weights=w)
    assert share[3] == pytest.approx(0.5)  # punch: one of two contents
    assert share[2] == pytest.approx(0.25)  # walk/active: one of two styles of walk
    assert share[0] + share[1] == pytest.approx(0.25)
    assert share[0] == pytest.approx(3 * share[1])  # within a style, rows alike
    assert balanced_weights(clip, names, "none") is None
    with pytest.raises(ValueError, match="balance"):
        balanced_weights(clip, names, "bogus")


def test_step_training_draws_rows_by_their_weight():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 3))
    Y = np.where(np.arange(400)[:, None] < 200, 1.0, -1.0) * np.ones((1, 2))
    calls = []
    w = np.r_[np.ones(200), np.zeros(200)]  # only the +1 rows are ever drawn
    net = MLP.train(X, Y, (16,), epochs=99, lr=1e-2, batch=32, weight_decay=0.0,
                     rng=rng, steps=300, sample_weight=w,
                     progress=lambda i, n: calls.append((i, n)))
    assert calls[-1] == (10, 10) and len(calls) == 10
    assert np.all(net(X) > 0.5)  # the -1 rows were never seen
    uniform = MLP.train(X, Y, (16,), 1, 1e-2, 32, 0.0, np.random.default_rng(0), steps=300)
    assert np.mean(np.abs(uniform(X[:200]) - 1)) < np.mean(np.abs(net(X[200:]) + 1))
    with pytest.raises(ValueError, match="sample_weight"):
        MLP.train(X, Y, (4,), 1, 1e-2, 32, 0.0, rng, steps=5, sample_weight=-w)


@pytest.mark.parametrize("pool", ["point", "mean"])
def test_windows_of_some_rows_equal_those_rows_of_all_windows(pool):
    Z = np.random.default_rng(1).normal(size=(300, 6))
    starts = F.sequence_starts(np.repeat([0, 1, 2], [100, 120, 80]))
    lags = (0, 3, 6, 10)
    rows = np.arange(0, 300, 3)
    np.testing.assert_array_equal(F.windows(Z, lags, starts, pool, rows=rows),
                                  F.windows(Z, lags, starts, pool)[rows])


def test_train_model_strides_frames_and_refuses_bad_training_options():
    db = synthetic_db(n_clips=3, frames=120)
    m = train_model(db, "limbnet", seed=0, frame_stride=2, balance="content-style",
                    n_nets=1, hidden=[8], steps=20)
    assert m.header["training"] == {"balance": "content-style", "frame_stride": 2,
                                    "lead_frames": 0, "frames": 180, "clips": 3}
    assert m.lead_frames == 0
    with pytest.raises(ModelError, match="frame_stride"):
        train_model(db, "limbnet", frame_stride=0)
    for bad in (-1, 31, 2.5, True):
        with pytest.raises(ModelError, match="lead_frames"):
            train_model(db, "ridge", lead_frames=bad)
    with pytest.raises(ModelError, match="cannot weight"):
        train_model(db, "ridge", balance="content-style")


def test_a_lead_trains_each_window_on_the_pose_that_many_frames_later():
    """``lead_frames=k``: every window's target is its clip's pose k frames on; a 1-nearest-
    neighbour model given its own training sensors then returns exactly those later poses,
    and the offline path delays them back onto the motion."""
    db = synthetic_db(n_clips=2, frames=120)
    k = 5
    m = train_model(db, "knn", k=1, lead_frames=k, cutoff_hz=0.0, causal_cutoff_hz=0.0)
    assert m.lead_frames == k and m.header["lead_frames"] == k
    assert m.header["training"]["frames"] == 2 * (120 - k)  # no target past a clip's end

    def err(a, b):
        return float(np.degrees(quat.geodesic_angle(a, b)).mean())

    for c in (0, 1):
        one = db.clip == c
        gt = F.tilt_only(db.quats[one])
        est = m.predict(db.sensors_g[one], smooth="none")
        assert err(est[:-k], gt[k:]) < 1e-3  # the pose k frames later, exactly
        assert err(est[:-k], gt[:-k]) > 0.5  # not the pose of the window's own frame
        offline = m.predict(db.sensors_g[one], smooth="offline")
        np.testing.assert_allclose(offline[k:], est[:-k], atol=1e-6)
        assert err(offline[k:], gt[k:]) < 1e-3



def test_a_model_file_with_a_bad_lead_is_refused_naming_the_key(tmp_path):
    from wiimocapd.model.runtime import load_pose_model

    m = train_model(synthetic_db(n_clips=2, frames=60), "ridge", lead_frames=2)
    m.save(tmp_path / "ok.npz")
    assert load_pose_model(tmp_path / "ok.npz").lead_frames == 2
    for bad in (-1, 31, "6", True, 2.0, 10**9):
        m.header["lead_frames"] = bad
        m.save(tmp_path / "bad.npz")
        with pytest.raises(ModelError, match="lead_frames"):
            load_pose_model(tmp_path / "bad.npz")


def test_a_clip_gets_the_same_sensors_in_any_set_and_order():
    both = build_from_bvh([A, B], profile="realistic", seed=3)
    alone = build_from_bvh([B], profile="realistic", seed=3)
    np.testing.assert_array_equal(both.sensors_g[both.clip == 1], alone.sensors_g)
    assert both.clips[1]["seed"] == clip_seed(3, alone.clips[0]["sha256"], False, 1.0)
    assert clip_seed(3, alone.clips[0]["sha256"], True, 1.0) != both.clips[1]["seed"]


def test_the_clip_cache_is_read_back_and_matches_a_fresh_build(tmp_path, monkeypatch):
    fresh = build_from_bvh([A, B], profile="realistic", seed=0, mirror=True)
    first = build_from_bvh([A, B], profile="realistic", seed=0, mirror=True,
                           cache=tmp_path, jobs=2)
    np.testing.assert_array_equal(first.sensors_g, fresh.sensors_g)
    np.testing.assert_array_equal(first.quats, fresh.quats)
    assert first.clips == fresh.clips
    files = sorted(tmp_path.rglob("*.npz"))
    assert len(files) == 2

    def no_synthesis(*_a, **_k):
        raise AssertionError("synthesised although cached")

    monkeypatch.setattr(database, "_clip_pairs", no_synthesis)
    again = build_from_bvh([B, A], profile="realistic", seed=0, mirror=True, cache=tmp_path)
    np.testing.assert_array_equal(
        again.sensors_g[again.clip == 1], fresh.sensors_g[fresh.clip == 0]
    )
    assert len(again.skeleton.end_sites) == len(fresh.skeleton.end_sites)
    # another seed or variant is another entry; a damaged entry is synthesised again
    keys = {ClipCache(tmp_path).key("ab" * 32, "realistic", s, fresh.layout, m, 1.0)
            for s in (0, 1) for m in (False, True)}
    assert len(keys) == 4
    monkeypatch.undo()
    files[0].write_bytes(b"not a zip")
    repaired = build_from_bvh([A, B], profile="realistic", seed=0, mirror=True, cache=tmp_path)
    np.testing.assert_array_equal(repaired.sensors_g, fresh.sensors_g)


def test_the_full_recipe_augments_scarce_motions_only(tmp_path):
    walk = MOCAP / "dataset-2_walk-turn-left_normal_001.bvh"
    # the walk as three takes of one content and style, the bow as one
    clips = [A] + [tmp_path / f"dataset-2_walk-turn-left_normal_00{k}.bvh" for k in (1, 2, 3)]
    for p in clips[1:]:
        p.write_bytes(walk.read_bytes())
    db = training_database(clips, Recipe("t", augment_max_takes=2), cache=tmp_path / "c")
    names = [c["name"] for c in db.clips]
    variants = [n for n in names if "@" in n or "+mirror" in n]
    assert len(variants) == 3  # bow mirrored, at 0.8x and at 1.25x; no walk variant
    assert all(n.startswith("dataset-1_bow") for n in variants)
    every = training_database(clips[:2], Recipe("q"), cache=tmp_path / "c")
    assert len(every.clips) == 2 * 4
    assert FULL.params["balance"] == "content-style" and FULL.params["steps"] > 0


def test_the_large_split_holds_out_whole_styles_and_takes():
    names = [f"dataset-2_walk_{s}_{t:03d}" for s in ("normal", "feminine", "elderly")
             for t in range(1, 25)]
    names += list(TEST) + ["dataset-1_walk_tired_001", "dataset-1_walk_normal_001", "mine"]
    sp = large_split_names(names)
    train, test = set(sp["train"]), set(sp["test"])
    assert not train & test and train | test == set(names)
    for n in train - {"mine"}:
        dataset, _c, style, take = n.split("_")
        assert style not in TEST_STYLES[dataset]
        assert not (dataset == "dataset-2" and int(take) % 10 == 0)
    assert set(TEST) <= test and "mine" in train
    assert set(sp["test_eval"]) <= test and set(TEST) <= set(sp["test_eval"])
    # one scored take per held-out content and style (plus the TEST clips)
    assert "dataset-2_walk_feminine_001" in sp["test_eval"]
    assert "dataset-2_walk_feminine_002" not in sp["test_eval"]
    assert set(sp["validation"]) <= train and not set(sp["validation"]) & set(sp["fit"])


def test_step_training_with_balance_is_deterministic():
    db = synthetic_db(n_clips=3, frames=120)
    kw = dict(seed=5, frame_stride=2, balance="content-style", n_nets=1, hidden=[8],
              limb_hidden=[8], limb_nets=1, steps=30)
    a, b = (train_model(db, "limbheads", **kw) for _ in range(2))
    X = np.asarray(db.sensors_g[:50], dtype=np.float64)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    assert a.header == b.header
