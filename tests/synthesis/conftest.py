"""Helpers for the sensor tests: the real mocap clips committed in fixtures/mocap."""

from pathlib import Path

import pytest

from fixture_files import MOCAP


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    return MOCAP
