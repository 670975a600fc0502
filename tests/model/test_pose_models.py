"""Pose models on small synthetic data with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from wiimocapd.model import features as F
from wiimocapd.model.metrics import angle_errors_deg
from wiimocapd.training.fit import train_model
from wiimocapd.skeleton import quat


FAST = {
    "limbnet": {"n_nets": 1, "epochs": 8, "hidden": [32, 32]},
    "xie2008": {"max_clusters": 6, "subsample": 2, "max_centres": 40},
    "mean": {}, "ridge": {}, "knn": {},
}


@pytest.fixture(scope="module")
def db(make_synthetic_db):
    return make_synthetic_db()


@pytest.fixture(scope="module")
def models(db):
    train = db.subset([0, 1, 2])
    return {m: train_model(train, m, **p) for m, p in FAST.items()}


def _err(model, db, clip=3, **kw):
    r = db.clip_frames(clip)
    q = model.predict(db.sensors_g[r], smooth="none", **kw)
    return float(angle_errors_deg(q, db.quats[r].astype(float)).mean())


def test_every_method_beats_or_matches_the_mean_pose(db, models):
    err = {m: _err(models[m], db) for m in models}
    for m in ("ridge", "knn", "xie2008", "limbnet"):
        assert err[m] < err["mean"], err


def test_outputs_are_unit_quaternions(db, models):
    for m in models.values():
        q = m.predict(db.sensors_g[:50])
        assert q.shape == (50, 18, 4)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)


def test_mean_pose_is_the_markley_mean(db, models):
    q = models["mean"].predict(db.sensors_g[:3], smooth="none")
    train = F.tilt_only(db.subset([0, 1, 2]).quats)
    ref = quat.mean_quaternion(train, axis=0)
    # the mean of hemisphere-aligned vectors, renormalised, is close to the Markley mean
    assert np.degrees(quat.geodesic_angle(q[0], ref)).max() < 2.0


def test_knn_recovers_training_frames(db, models):
    r = db.clip_frames(0)
    q = models["knn"].predict(db.sensors_g[r], smooth="none")
    assert angle_errors_deg(q, db.quats[r].astype(float)).mean() < 3.0


def test_xie2008_finds_clusters_and_pca_keeps_99_percent(models):
    est = models["xie2008"]._method
    assert 1 <= est.n_clusters <= 6
    for p in est.pcas_:
        if p.n_components_:
            assert p.explained_variance_ratio_.sum() >= 0.99 - 1e-9


def test_hemisphere_near_180_does_not_flip(make_synthetic_db):
    db = make_synthetic_db(near_180=True, seed=3)
    Q = F.tilt_only(db.quats)
    ref = F.reference_rotations(Q)
    V = F.encode_poses(Q, ref).reshape(len(Q), -1, 4)
    assert (np.sum(V * ref[None], axis=-1) >= 0).all()
    # consecutive frames stay in one hemisphere: no sign jumps in the vectors
    same_clip = db.clip[1:] == db.clip[:-1]
    assert np.abs(np.diff(V, axis=0))[same_clip].max() < 0.5
    # w >= 0 would have flipped some of these joints back and forth
    assert (np.abs(V[..., 0]) < 0.2).any()
    m = train_model(db.subset([0, 1, 2]), "ridge")
    r = db.clip_frames(3)
    q = m.predict(db.sensors_g[r], smooth="none")
    assert angle_errors_deg(q, db.quats[r].astype(float)).mean() < 15.0


def test_root_is_tilt_only(db, models):
    q = models["limbnet"].predict(db.sensors_g[:20])
    np.testing.assert_allclose(np.degrees(quat.geodesic_angle(quat.heading(q[:, 0]),
                                                              quat.identity(20))), 0, atol=1e-6)


def test_sensor_subset_training(db):
    m = train_model(db.subset([0, 1, 2]), "knn", sensors=["forearm_l", "forearm_r"])
    assert m.used_sensors == ("forearm_l", "forearm_r")
    assert m.predict(db.sensors_g[:5]).shape == (5, 18, 4)


def test_unknown_method_and_parameter_are_refused(db):
    from wiimocapd.errors import ModelError

    with pytest.raises(ModelError, match="unknown method"):
        train_model(db, "nope")
    with pytest.raises(ValueError, match="unknown parameters"):
        train_model(db, "knn", kk=3)
