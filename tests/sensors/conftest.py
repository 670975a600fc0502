"""Shared helpers for the sensor tests: where the shared mocap is."""

from pathlib import Path

import pytest

MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "mocap"


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    if not MOCAP.is_dir():
        pytest.skip(f"shared mocap not found at {MOCAP}")
    return MOCAP
