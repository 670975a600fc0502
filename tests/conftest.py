"""Fixtures shared by every test directory (tests/ is on sys.path through this file)."""

import pytest

from synthetic_db import synthetic_db


@pytest.fixture(scope="session")
def make_synthetic_db():
    """The :func:`synthetic_db.synthetic_db` factory (tiny Database, learnable sensor -> pose)."""
    return synthetic_db
