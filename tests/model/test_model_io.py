"""Model persistence: round trips for every estimator and ModelError for every kind of damage."""

from __future__ import annotations

import io
import json
import os
import re
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiimocapd.errors import ModelError
from wiimocapd.model import PCA, GaussianRBF, KNNRegressor, MDLGaussianMixture
from wiimocapd.model.io import (
    FORMAT_VERSION,
    HASH_KEY,
    HEADER_KEY,
    load_estimator,
    load_model,
    save_estimator,
    save_model,
)

FMT = "wiimocapd.test"


def data(seed: int = 0):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-5, 5, size=(3, 4))
    X = centres[rng.integers(0, 3, size=150)] + rng.normal(size=(150, 4)) * 0.5
    Y = np.c_[np.sin(X[:, 0]), X[:, 1] * X[:, 2]]
    return X, Y


def raw_npz(path: Path, **members) -> None:
    """Write an archive exactly as given (np.savez allows pickles on write)."""
    with open(path, "wb") as fh:
        np.savez(fh, **members)


def header_bytes(obj) -> np.ndarray:
    return np.frombuffer(json.dumps(obj).encode(), dtype=np.uint8)


# -- round trips ---------------------------------------------------------------------------------

def fitted_cases():
    X, Y = data()
    return [
        (MDLGaussianMixture(max_clusters=6), ("predict", "predict_proba", "score_samples")),
        (PCA(variance=0.95), ("transform",)),
        (GaussianRBF(k_sigma=4, ridge=1e-4, max_centres=60, random_state=1), ("predict",)),
        (KNNRegressor(k=5, feature_weights=np.array([1.0, 2.0, 0.5, 1.0])),
         ("predict", "predict_with_neighbours")),
    ], X, Y


@pytest.mark.parametrize("index", range(4))
def test_save_load_gives_identical_predictions(tmp_path, index):
    cases, X, Y = fitted_cases()
    est, methods = cases[index]
    est.fit(X, Y)
    path = tmp_path / "m.npz"
    save_estimator(path, est, extra_header={"features": ["ax", "ay", "az", "bx"]})
    back = load_estimator(path, type(est))
    assert type(back) is type(est)
    Q = X[::7] + 0.01
    for name in methods:
        a, b = getattr(est, name)(Q), getattr(back, name)(Q)
        for u, v in zip(a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,),
                        strict=True):
            np.testing.assert_array_equal(u, v)
    for key, arr in est.to_arrays().items():
        np.testing.assert_array_equal(back.to_arrays()[key], arr)
    header, _ = load_model(path, f"wiimocapd.{type(est).__name__}")
    assert header["features"] == ["ax", "ay", "az", "bx"] and header["version"] == FORMAT_VERSION
    if isinstance(est, PCA):
        Z = est.transform(Q)
        np.testing.assert_array_equal(est.inverse_transform(Z), back.inverse_transform(Z))
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]  # atomic write left no temp file


def test_save_load_model_raw(tmp_path):
    arrays = {"a": np.arange(6, dtype=np.int16).reshape(2, 3), "b": np.array(2.5),
              "c": np.array([True, False])}
    path = tmp_path / "model.bin"  # no .npz suffix is added
    save_model(path, arrays, {"format": FMT, "note": "héllo"})
    header, back = load_model(path, FMT)
    assert re.fullmatch(r"[0-9a-f]{64}", header.pop(HASH_KEY))
    assert header == {"format": FMT, "version": FORMAT_VERSION, "note": "héllo"}
    assert set(back) == set(arrays)
    for k in arrays:
        assert back[k].dtype == arrays[k].dtype
        np.testing.assert_array_equal(back[k], arrays[k])


def test_save_model_rejects_bad_input(tmp_path):
    p = tmp_path / "x.npz"
    with pytest.raises(ValueError, match="numeric"):
        save_model(p, {"o": np.array([{}], dtype=object)}, {"format": FMT})
    with pytest.raises(ValueError, match="keys"):
        save_model(p, {HEADER_KEY: np.zeros(1)}, {"format": FMT})
    with pytest.raises(ValueError, match="format"):
        save_model(p, {}, {})
    with pytest.raises(ValueError, match="JSON"):
        save_model(p, {}, {"format": FMT, "x": object()})
    assert not p.exists()


# -- damaged files -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def good_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("good") / "m.npz"
    X, Y = data()
    save_estimator(path, GaussianRBF(max_centres=40).fit(X, Y))
    return path.read_bytes()


def expect_model_error(path, match: str, fmt: str = FMT, **kw):
    with pytest.raises(ModelError, match=match) as info:
        load_model(path, fmt, **kw)
    assert os.fspath(path) in str(info.value)


def test_missing_file_and_directory(tmp_path):
    expect_model_error(tmp_path / "nope.npz", "not found")
    expect_model_error(tmp_path, "not a readable")


def test_random_bytes_and_npy(tmp_path):
    p = tmp_path / "r.npz"
    p.write_bytes(np.random.default_rng(0).bytes(500))
    expect_model_error(p, "not a readable")
    q = tmp_path / "a.npz"
    with open(q, "wb") as fh:
        np.save(fh, np.zeros(3))
    expect_model_error(q, "expected an .npz archive")


@pytest.mark.parametrize("frac", [0.0, 0.1, 0.5, 0.9, 0.99])
def test_truncated_files(tmp_path, good_bytes, frac):
    p = tmp_path / "t.npz"
    p.write_bytes(good_bytes[: int(len(good_bytes) * frac)])
    expect_model_error(p, r"archive|corrupt|truncated")


def test_missing_header(tmp_path):
    p = tmp_path / "h.npz"
    raw_npz(p, a=np.zeros(2))
    expect_model_error(p, "missing '__header__'")


def test_bad_json_and_non_object_header(tmp_path):
    p = tmp_path / "j.npz"
    raw_npz(p, __header__=np.frombuffer(b"{not json", dtype=np.uint8))
    expect_model_error(p, "not valid UTF-8 JSON")
    raw_npz(p, __header__=np.frombuffer(b"\xff\xfe", dtype=np.uint8))
    expect_model_error(p, "not valid UTF-8 JSON")
    raw_npz(p, __header__=header_bytes([1, 2]))
    expect_model_error(p, "JSON object")
    raw_npz(p, __header__=np.zeros((2, 2), dtype=np.uint8))
    expect_model_error(p, "uint8")


def test_header_edited_to_another_version_or_format(tmp_path, good_bytes):
    src = tmp_path / "good.npz"
    src.write_bytes(good_bytes)
    with np.load(src) as z:
        members = {k: z[k] for k in z.files}
    hdr = json.loads(members[HEADER_KEY].tobytes())
    del hdr[HASH_KEY]  # an edited header without its hash reads as a file from before hashes
    p = tmp_path / "v.npz"
    raw_npz(p, **{**members, HEADER_KEY: header_bytes({**hdr, "version": 2})})
    with pytest.raises(ModelError, match="unsupported version 2"):
        load_estimator(p, GaussianRBF)
    raw_npz(p, **{**members, HEADER_KEY: header_bytes({**hdr, "version": True})})
    with pytest.raises(ModelError, match="unsupported version"):
        load_estimator(p, GaussianRBF)
    with pytest.raises(ModelError, match="expected format 'wiimocapd.PCA'"):
        load_estimator(src, PCA)
    # a supported_versions list that includes 2 accepts it
    raw_npz(p, **{**members, HEADER_KEY: header_bytes({**hdr, "version": 2})})
    header, _ = load_model(p, "wiimocapd.GaussianRBF", supported_versions=(1, 2))
    assert header["version"] == 2


def test_object_array_smuggled_in(tmp_path):
    p = tmp_path / "o.npz"
    raw_npz(p, __header__=header_bytes({"format": FMT, "version": 1}),
            evil=np.array([{"x": 1}], dtype=object))
    expect_model_error(p, "object")
    raw_npz(p, __header__=header_bytes({"format": FMT, "version": 1}), s=np.array(["txt"]))
    expect_model_error(p, "numeric dtype")


def test_inconsistent_state_is_a_model_error(tmp_path):
    X, Y = data()
    rbf = GaussianRBF().fit(X, Y)
    arrays = rbf.to_arrays()
    arrays["sigmas"] = arrays["sigmas"][:-1]
    p = tmp_path / "i.npz"
    save_model(p, arrays, {"format": "wiimocapd.GaussianRBF", "params": rbf.get_params()})
    with pytest.raises(ModelError, match="inconsistent n_centres"):
        load_estimator(p, GaussianRBF)
    del arrays["sigmas"]
    save_model(p, arrays, {"format": "wiimocapd.GaussianRBF", "params": rbf.get_params()})
    with pytest.raises(ModelError, match="missing array 'sigmas'"):
        load_estimator(p, GaussianRBF)
    save_model(p, rbf.to_arrays(), {"format": "wiimocapd.GaussianRBF", "params": {"bogus": 1}})
    with pytest.raises(ModelError, match="hyperparameters"):
        load_estimator(p, GaussianRBF)
    save_model(p, rbf.to_arrays(), {"format": "wiimocapd.GaussianRBF"})
    with pytest.raises(ModelError, match="params"):
        load_estimator(p, GaussianRBF)


_FUZZ = settings(max_examples=80, deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])


@_FUZZ
@given(st.data())
def test_fuzz_truncation_always_gives_model_error(tmp_path, good_bytes, data):
    cut = data.draw(st.integers(0, len(good_bytes) - 1))
    p = tmp_path / "fuzz_trunc.npz"
    p.write_bytes(good_bytes[:cut])
    with pytest.raises(ModelError):
        load_estimator(p, GaussianRBF)


@_FUZZ
@given(st.data())
def test_fuzz_byte_corruption_never_escapes(tmp_path, good_bytes, data):
    pos = data.draw(st.integers(0, len(good_bytes) - 1))
    val = data.draw(st.integers(0, 255))
    blob = bytearray(good_bytes)
    blob[pos] = val
    p = tmp_path / "fuzz_flip.npz"
    p.write_bytes(bytes(blob))
    try:
        load_estimator(p, GaussianRBF)  # a flip in an unchecked zip field may still load
    except ModelError:
        pass


def test_member_flagged_encrypted_is_a_model_error(tmp_path, good_bytes):
    # a single flipped flag bit in the central directory: zipfile raises RuntimeError
    blob = bytearray(good_bytes)
    at = blob.rfind(b"PK\x01\x02")
    blob[at + 8] |= 0x01
    p = tmp_path / "encrypted.npz"
    p.write_bytes(bytes(blob))
    with pytest.raises(ModelError):
        load_estimator(p, GaussianRBF)


def test_zip_with_garbage_member_name(tmp_path):
    p = tmp_path / "z.npz"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("__header__.npy", b"\x93NUMPY garbage")
    p.write_bytes(buf.getvalue())
    expect_model_error(p, "corrupt")


# -- hostile archives: sizes, members, integrity -------------------------------------------------

def _zip(path: Path, members: dict[str, bytes], method: int = zipfile.ZIP_DEFLATED) -> None:
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


HDR = _npy(np.frombuffer(json.dumps({"format": FMT, "version": 1}).encode(), dtype=np.uint8))


def test_a_member_that_is_not_an_npy_array_is_refused(tmp_path):
    p = tmp_path / "m.npz"
    _zip(p, {"__header__.npy": HDR, "notes.txt": b"hello"})
    expect_model_error(p, r"member 'notes.txt': expected a plain '<name>.npy' array")
    _zip(p, {"__header__.npy": HDR, "../evil.npy": _npy(np.zeros(2))})
    expect_model_error(p, "expected a plain")


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path):
    """A 1 GiB array of zeros deflates to ~1 MB: its .npy header gives it away first."""
    p = tmp_path / "bomb.npz"
    zero = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    zero["shape"] = (1 << 27,)  # 1 GiB of float64
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, zero)
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("__header__.npy", HDR)
        with zf.open("w.npy", "w", force_zip64=True) as fh:
            fh.write(b"\x93NUMPY\x01\x00" + head.getvalue()[8:])
            block = bytes(1 << 20)
            for _ in range(1 << 10):
                fh.write(block)
    assert p.stat().st_size < 2 << 20
    tracemalloc.start()
    expect_model_error(p, r"arrays inflate to more than \d+ MiB .*refused before reading")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 16 << 20, f"{peak >> 20} MiB allocated to refuse it"


def test_a_member_longer_or_shorter_than_its_header_is_refused(tmp_path):
    p = tmp_path / "m.npz"
    body = _npy(np.arange(10.0))
    _zip(p, {"__header__.npy": HDR, "a.npy": body + b"\0" * 64})
    expect_model_error(p, "more data than its header says")
    _zip(p, {"__header__.npy": HDR, "a.npy": body[:-16]})
    expect_model_error(p, "truncated")


def test_a_member_twice_or_with_a_structured_dtype_is_refused(tmp_path):
    p = tmp_path / "m.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("__header__.npy", HDR)
        zf.writestr("a.npy", _npy(np.zeros(2)))
        with pytest.warns(UserWarning, match="Duplicate name"):
            zf.writestr("a.npy", _npy(np.ones(2)))
    expect_model_error(p, "appears twice")
    _zip(p, {"__header__.npy": HDR, "s.npy": _npy(np.zeros(2, dtype=[("a", "f8"), ("b", "i4")]))})
    expect_model_error(p, "numeric dtype")


def test_a_changed_array_or_header_fails_the_content_hash(tmp_path):
    p = tmp_path / "m.npz"
    save_model(p, {"w": np.arange(6.0).reshape(2, 3)}, {"format": FMT, "scale": 1.0})
    header, arrays = load_model(p, FMT)
    assert re.fullmatch(r"[0-9a-f]{64}", header[HASH_KEY])
    with np.load(p) as z:
        members = {k: z[k] for k in z.files}
    q = tmp_path / "q.npz"
    raw_npz(q, **{**members, "w": (members["w"] * 100).astype(np.int8)})  # weights edited
    expect_model_error(q, "content hash mismatch")
    hdr = json.loads(members[HEADER_KEY].tobytes())
    raw_npz(q, **{**members, HEADER_KEY: header_bytes({**hdr, "scale": 1e9})})
    expect_model_error(q, "content hash mismatch")
    # a file written before hashes existed still loads
    del hdr[HASH_KEY]
    raw_npz(q, **{**members, HEADER_KEY: header_bytes(hdr)})
    header, _ = load_model(q, FMT)
    assert HASH_KEY not in header
