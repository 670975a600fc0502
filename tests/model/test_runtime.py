"""The runtime API the daemon uses: save/load, stream == causal predict, missing sensors, errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from wiimocapd.errors import ModelError
from wiimocapd.model.io import HASH_KEY, HEADER_KEY
from wiimocapd.model.runtime import (
    PoseModel,
    StreamStep,
    frame_availability,
    load_pose_model,
)
from wiimocapd.training.fit import train_model

FAST = {
    "limbnet": {"n_nets": 2, "epochs": 3, "hidden": [16]},
    "limbheads": {"n_nets": 1, "epochs": 3, "hidden": [16], "limb_hidden": [8]},
    "limbheads+point": {"n_nets": 1, "epochs": 3, "hidden": [16], "limb_hidden": [8],
                        "lag_pool": "point"},
    "xie2008": {"max_clusters": 4, "subsample": 3, "max_centres": 30},
    "mean": {}, "ridge": {}, "knn": {},
}


@pytest.fixture(scope="module")
def db(make_synthetic_db):
    return make_synthetic_db(n_clips=3, frames=120, seed=5)


@pytest.fixture(scope="module", params=list(FAST))
def model(request, db):
    method = request.param.partition("+")[0]  # "limbheads+point": a variant of limbheads
    return train_model(db.subset([0, 1]), method, **FAST[request.param])


def test_api_attributes(model):
    assert isinstance(model, PoseModel)
    assert model.sensor_names == ("forearm_l", "upperarm_l", "forearm_r", "upperarm_r",
                                  "shin_l", "thigh_l", "shin_r", "thigh_r")
    assert len(model.joint_names) == 18 and model.parents[0] == -1
    assert model.offsets_m.shape == (18, 3)
    assert model.header["root_tilt_only"] is True
    assert model.header["format"] == "wiimocapd.pose_model"
    assert model.header["training_clips"][0]["sha256"]


def test_save_load_identical_predictions(model, db, tmp_path):
    path = tmp_path / "m.npz"
    model.save(path)
    loaded = load_pose_model(path)
    X = db.sensors_g[db.clip_frames(2)]
    for smooth in ("offline", "causal", "none"):
        np.testing.assert_array_equal(model.predict(X, smooth=smooth),
                                      loaded.predict(X, smooth=smooth))
    assert loaded.method == model.method


def test_stream_equals_causal_predict(model, db):
    X = db.sensors_g[db.clip_frames(2)].astype(np.float64)
    av = np.ones((len(X), 8), bool)
    av[40:70, 4:6] = False  # a controller drops out for half a second
    want = model.predict(X, av, smooth="causal")
    st = model.stream()
    got = []
    for i in range(len(X)):
        step = st.step(X[i].reshape(8, 3), av[i])
        assert isinstance(step, StreamStep)
        got.append(step.quat)
        assert ("sensor_missing" in step.flags) == (not av[i].all())
    # limbnet infers in float32 (one-row GEMV vs many-row GEMM round differently): 1e-5;
    # the float64 methods agree to ~1e-15
    tol = 1e-5 if model.method in ("limbnet", "limbheads") else 1e-9
    np.testing.assert_allclose(np.stack(got), want, atol=tol)
    st.reset()
    again = np.stack([st.step(X[i].reshape(8, 3), av[i]).quat for i in range(5)])
    np.testing.assert_allclose(again, want[:5], atol=tol)


def test_predict_window_is_the_unsmoothed_predict(model, db):
    from wiimocapd.model import features as F

    X = db.sensors_g[db.clip_frames(2)].astype(np.float64)
    W = model.windows(X)
    assert W.shape == (len(X), len(model.lags), 3 * len(model.used_sensors))
    want = model.predict(X, smooth="none")
    for i in (0, 7, len(X) - 1):
        got = F.decode_poses(model.predict_window(W[i])[None], model.reference)[0]
        np.testing.assert_allclose(got, want[i], atol=1e-5)


def test_missing_sensors_still_unit_quaternions(model, db):
    X = db.sensors_g[:60]
    for missing in ([0, 1], [0, 1, 2, 3], list(range(8))):
        av = np.ones((60, 8), bool)
        av[:, missing] = False
        X2 = np.array(X, dtype=float)
        X2[:, [3 * m + k for m in missing for k in range(3)]] = 99.0  # held garbage is ignored
        q = model.predict(X2, av)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
        np.testing.assert_allclose(q, model.predict(np.asarray(X, float), av), atol=1e-12)
    step = model.stream().step(np.zeros((8, 3)), np.zeros(8, bool))
    assert step.flags == ("sensor_missing", "no_sensors")
    np.testing.assert_allclose(np.linalg.norm(step.quat, axis=-1), 1.0, atol=1e-9)


def test_frame_availability():
    av = frame_availability(np.array([True, True, False]), np.array([0, 100, 0]))
    assert av.tolist() == [True, False, False]


def test_input_shapes_checked(model):
    with pytest.raises(ValueError, match="expected shape"):
        model.predict(np.zeros((3, 20)))
    with pytest.raises(ValueError, match="accel_g"):
        model.stream().step(np.zeros((7, 3)), np.ones(7, bool))


def _rewrite(src, dst, header_fn=None, drop=None):
    """``src`` with its header edited and/or a member dropped, as a file from before content
    hashes (so the loader's other checks, not the hash, have to catch the edit)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if drop and item.filename == drop:
                continue
            if item.filename == f"{HEADER_KEY}.npy":
                arr = np.lib.format.read_array(__import__("io").BytesIO(data))
                hdr = json.loads(arr.tobytes().decode())
                hdr.pop(HASH_KEY, None)
                hdr = header_fn(hdr) if header_fn else hdr
                buf = __import__("io").BytesIO()
                np.lib.format.write_array(buf, np.frombuffer(json.dumps(hdr).encode(), np.uint8))
                data = buf.getvalue()
            zout.writestr(item, data)


def _as_old_file(model, tmp_path, section, key):
    """``model`` saved as a file from before ``header[section][key]`` existed, loaded back."""
    model.save(tmp_path / "new.npz")

    def drop(h):
        h[section] = {k: v for k, v in h[section].items() if k != key}
        return h

    _rewrite(tmp_path / "new.npz", tmp_path / "old.npz", drop)
    return load_pose_model(tmp_path / "old.npz")


def test_corrupt_and_mismatched_files_refused(db, tmp_path):
    m = train_model(db.subset([0]), "knn")
    good = tmp_path / "good.npz"
    m.save(good)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a model at all")
    cases = [trunc, garbage, tmp_path / "missing.npz"]
    bad_method = tmp_path / "method.npz"
    _rewrite(good, bad_method, lambda h: {**h, "method": "magic"})
    bad_sensors = tmp_path / "sensors.npz"
    _rewrite(good, bad_sensors, lambda h: {**h, "used_sensors": ["elbow"]})
    bad_joints = tmp_path / "joints.npz"
    _rewrite(good, bad_joints, lambda h: {**h, "jointset": {**h["jointset"],
                                                            "parents": [-1, 0]}})
    no_arr = tmp_path / "noarr.npz"
    _rewrite(good, no_arr, drop="m.X.npy")
    other_fmt = tmp_path / "fmt.npz"
    _rewrite(good, other_fmt, lambda h: {**h, "format": "wiimocapd.database"})
    cases += [bad_method, bad_sensors, bad_joints, no_arr, other_fmt]
    for i, sm in enumerate([{"causal_cutoff_hz": 45.0}, {"cutoff_hz": 30.0},
                            {"causal_cutoff_hz": "fast"}, {"cutoff_hz": float("nan")}]):
        cases.append(tmp_path / f"smoothing{i}.npz")
        _rewrite(good, cases[-1], lambda h, sm=sm: {**h, "smoothing": {**h["smoothing"], **sm}})
    for path in cases:
        with pytest.raises(ModelError) as err:
            load_pose_model(path)
        assert str(path) in str(err.value)


def test_limbheads_with_two_networks_per_limb_round_trips(db, tmp_path):
    m = train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=2, hidden=[16],
                    limb_hidden=[8], limb_nets=2)
    assert len(m._method.limb_nets_) == 8
    m.save(tmp_path / "m.npz")
    X = db.sensors_g[db.clip_frames(2)]
    np.testing.assert_array_equal(load_pose_model(tmp_path / "m.npz").predict(X), m.predict(X))
    with pytest.raises(ModelError, match="limb_nets"):
        train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=1, hidden=[16],
                    limb_hidden=[8], limb_nets=0)


def test_limbheads_alpha_per_joint_blends_each_joint_on_its_own(db, tmp_path):
    """A joint's entry in alpha_per_joint sets its limb-network weight alone: 1 gives the limb
    networks, 0 the global ensemble; other limb joints keep ``alpha``; old files (no entry in
    their parameters) keep one alpha for every limb joint."""
    per_joint = {"LowerArm_L": 1.0, "Hand_R": 0.0}
    m = train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=2, hidden=[16],
                    limb_hidden=[8], alpha=0.5, alpha_per_joint=per_joint)
    X = db.sensors_g[db.clip_frames(2)]
    names = list(m._method.get_params()["joint_names"])

    def refold(**p):
        m._method.set_params(**p)
        m._method._fold()
        return m.predict(X, smooth="none")

    mixed = refold()
    limb = refold(alpha=1.0, alpha_per_joint={})
    glob = refold(alpha=0.0, alpha_per_joint={})
    half = refold(alpha=0.5, alpha_per_joint={})
    lo, hand = names.index("LowerArm_L"), names.index("Hand_R")
    # the bank quantises the blend-weighted output layers per row (_fixed16), so two blends
    # agree to its rounding, ~1e-6 here, not to float32's
    tol = 1e-5
    np.testing.assert_allclose(mixed[:, lo], limb[:, lo], atol=tol)
    np.testing.assert_allclose(mixed[:, hand], glob[:, hand], atol=tol)
    others = [j for j in range(len(names)) if j not in (lo, hand)]
    np.testing.assert_allclose(mixed[:, others], half[:, others], atol=tol)
    assert np.abs(limb[:, lo] - glob[:, lo]).max() > 1e-3  # the two really differ
    # an old file: its parameters have no alpha_per_joint, so every limb joint gets alpha
    m._method.set_params(alpha=0.5, alpha_per_joint=per_joint)
    m._method._fold()
    m.save(tmp_path / "new.npz")
    np.testing.assert_array_equal(load_pose_model(tmp_path / "new.npz").predict(X),
                                  m.predict(X))
    old = _as_old_file(m, tmp_path, "params", "alpha_per_joint")
    assert old._method.get_params()["alpha_per_joint"] == {}
    np.testing.assert_allclose(old.predict(X, smooth="none"), half, atol=tol)
    for bad, msg in [({"Hips": 1.0}, "no limb joint"), ({"Hand_L": 1.5}, "within")]:
        with pytest.raises(ModelError, match=msg):
            train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=1, hidden=[16],
                        limb_hidden=[8], alpha_per_joint=bad)


def test_limbheads_prior_per_joint_pulls_each_joint_towards_the_mean_pose(db, tmp_path):
    """A joint's prior_per_joint weight w gives (1 - w) * networks + w * training mean in the
    pose vector (before the low-pass): 1 is the mean pose, 0 the networks; the other joints
    are untouched; old files (no entry) have no pull; bad entries are refused."""
    m = train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=2, hidden=[16],
                    limb_hidden=[8], prior_per_joint={})
    X = db.sensors_g[db.clip_frames(2)]
    names = list(m._method.get_params()["joint_names"])
    mean = m._method.y_mean_

    def raw(per_joint):
        m._method.set_params(prior_per_joint=per_joint)
        m._method._fold()
        return m._raw(*m._check_inputs(X, None))[0]

    base = raw({})
    pulled = raw({"Hips": 1.0, "Neck": 0.5, "Hand_L": 0.0})
    hips, neck = [np.arange(4 * names.index(n), 4 * names.index(n) + 4) for n in ("Hips", "Neck")]
    tol = 1e-5  # the bank's 16-bit weights are quantised per row after the weighting
    np.testing.assert_allclose(pulled[:, hips], np.broadcast_to(mean[hips], (len(X), 4)),
                               atol=tol)
    np.testing.assert_allclose(pulled[:, neck], 0.5 * base[:, neck] + 0.5 * mean[neck],
                               atol=tol)
    rest = np.setdiff1d(np.arange(base.shape[1]), np.r_[hips, neck])
    np.testing.assert_allclose(pulled[:, rest], base[:, rest], atol=tol)
    assert np.abs(base[:, neck] - mean[neck]).max() > 1e-3  # the pull really moves it
    m.save(tmp_path / "new.npz")
    np.testing.assert_array_equal(load_pose_model(tmp_path / "new.npz").predict(X),
                                  m.predict(X))
    old = _as_old_file(m, tmp_path, "params", "prior_per_joint")
    assert old._method.get_params()["prior_per_joint"] == {}
    np.testing.assert_allclose(old._raw(*old._check_inputs(X, None))[0], base, atol=tol)
    for bad, msg in [({"Elbow": 0.5}, "no joint"), ({"Hips": -0.1}, "within")]:
        with pytest.raises(ModelError, match=msg):
            train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=1, hidden=[16],
                        limb_hidden=[8], prior_per_joint=bad)


def test_files_without_lag_pool_load_as_point_sampled(db, tmp_path):
    """Model files from before pooled windows: their networks were trained on point samples."""
    m = train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=1, hidden=[16],
                    limb_hidden=[8], lag_pool="point")
    old = _as_old_file(m, tmp_path, "params", "lag_pool")
    assert old._method.lag_pool == "point"
    X = db.sensors_g[db.clip_frames(2)]
    np.testing.assert_array_equal(old.predict(X), m.predict(X))
    pooled = train_model(db.subset([0, 1]), "limbheads", n_nets=1, epochs=1, hidden=[16],
                         limb_hidden=[8])
    assert pooled._method.lag_pool == "mean"  # the default


def test_live_filter_has_its_own_cutoff(db, tmp_path):
    """causal_cutoff_hz sets the causal filter alone (stream and smooth="causal" alike); files
    without it smooth live with the offline cutoff; a cutoff at or above Nyquist is refused."""
    X = db.sensors_g[db.clip_frames(2)].astype(np.float64)
    kw = dict(n_nets=1, epochs=1, hidden=[16], limb_hidden=[8])
    m4 = train_model(db.subset([0, 1]), "limbheads", causal_cutoff_hz=4.0, **kw)
    m8 = train_model(db.subset([0, 1]), "limbheads", causal_cutoff_hz=8.0, **kw)
    assert m4.header["smoothing"]["cutoff_hz"] == m8.header["smoothing"]["cutoff_hz"] == 4.0
    default = train_model(db.subset([0, 1]), "limbheads", **kw)
    assert (default.causal_cutoff_hz, default.lead_frames) == (3.0, 6)  # the method's own
    assert train_model(db.subset([0, 1]), "ridge", cutoff_hz=3.0).causal_cutoff_hz == 3.0
    np.testing.assert_array_equal(m4.predict(X), m8.predict(X))  # offline: the same filter
    assert np.abs(m4.predict(X, smooth="causal") - m8.predict(X, smooth="causal")).max() > 1e-4
    st = m8.stream()
    got = np.stack([st.step(x.reshape(8, 3), np.ones(8, bool)).quat for x in X])
    np.testing.assert_allclose(got, m8.predict(X, smooth="causal"), atol=1e-5)
    old = _as_old_file(m8, tmp_path, "smoothing", "causal_cutoff_hz")
    assert old.causal_cutoff_hz == 4.0
    np.testing.assert_allclose(old.predict(X, smooth="causal"), m4.predict(X, smooth="causal"),
                               atol=1e-12)
    with pytest.raises(ModelError, match="Nyquist"):
        train_model(db.subset([0, 1]), "ridge", causal_cutoff_hz=30.0)


def test_negative_cutoffs_in_old_files_still_mean_no_smoothing(db, tmp_path):
    m = train_model(db.subset([0]), "ridge")
    m.save(tmp_path / "m.npz")
    _rewrite(tmp_path / "m.npz", tmp_path / "neg.npz",
             lambda h: {**h, "smoothing": {"kind": "butterworth", "cutoff_hz": -1.0, "order": 2}})
    old = load_pose_model(tmp_path / "neg.npz")
    X = db.sensors_g[db.clip_frames(0)]
    for smooth in ("offline", "causal"):
        np.testing.assert_array_equal(old.predict(X, smooth=smooth), m.predict(X, smooth="none"))
