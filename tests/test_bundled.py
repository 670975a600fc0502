"""The bundled default model is found inside the package, and its absence is one clear error."""

from __future__ import annotations

from pathlib import Path

import pytest

import wiimocapd
from wiimocapd.bundled import bundled_model_path, model_or_bundled
from wiimocapd.config import parse_config
from wiimocapd.daemon import resolve_model_path
from wiimocapd.errors import ModelError


def test_the_bundled_model_is_package_data(monkeypatch) -> None:
    monkeypatch.delenv("WIIMOCAPD_BUNDLED_MODEL", raising=False)
    path = bundled_model_path()
    assert path == Path(wiimocapd.__file__).parent / "data" / "default-model.npz"
    assert path.stat().st_size > 100_000
    assert model_or_bundled(None) == path


def test_the_daemon_falls_back_to_it_only_when_allowed(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("WIIMOCAPD_BUNDLED_MODEL", raising=False)
    absent = tmp_path / "model.npz"
    config = parse_config({"model": {"path": str(absent)}})
    assert resolve_model_path(config, None) == bundled_model_path()
    strict = parse_config({"model": {"path": str(absent), "fallback_to_bundled": False}})
    with pytest.raises(ModelError, match="fallback_to_bundled = false"):
        resolve_model_path(strict, None)


def test_override_and_missing_bundled_model(tmp_path, monkeypatch) -> None:
    other = tmp_path / "other.npz"
    other.write_bytes(b"x")
    monkeypatch.setenv("WIIMOCAPD_BUNDLED_MODEL", str(other))
    assert bundled_model_path() == other
    monkeypatch.setenv("WIIMOCAPD_BUNDLED_MODEL", str(tmp_path / "gone.npz"))
    assert bundled_model_path() is None
    with pytest.raises(ModelError, match="no --model given and no bundled model.*gone.npz"):
        model_or_bundled(None)
    config = parse_config({"model": {"path": str(tmp_path / "model.npz")}})
    with pytest.raises(ModelError, match="model.npz: model file not found, and no bundled"):
        resolve_model_path(config, None)
    with pytest.raises(ModelError, match="nope.npz: model file not found"):
        model_or_bundled(str(tmp_path / "nope.npz"))
