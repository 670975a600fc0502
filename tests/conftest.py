"""Fixtures shared by every test directory (tests/ is on sys.path through this file)."""

from collections.abc import Iterator
from typing import Any

import pytest
import structlog

import wiimocapd.logs
from synthetic_db import synthetic_db


@pytest.fixture(autouse=True)
def _uncached_logging(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """main() configures cached loggers for production; in-process runs under capsys need them
    re-resolved each time, or a module's logger would keep writing to an earlier test's closed
    stderr in every later test (a refusal test followed by any test that logs outside
    capture_logs)."""
    original = wiimocapd.logs.configure_logging

    def configure(*args: Any, **kwargs: Any) -> None:
        kwargs["cache"] = False
        original(*args, **kwargs)

    monkeypatch.setattr(wiimocapd.logs, "configure_logging", configure)
    yield
    structlog.reset_defaults()


@pytest.fixture(scope="session")
def make_synthetic_db():
    """The :func:`synthetic_db.synthetic_db` factory (tiny Database, learnable sensor -> pose)."""
    return synthetic_db


@pytest.fixture(autouse=True)
def _private_state_and_runtime(tmp_path_factory: pytest.TempPathFactory,
                               monkeypatch: pytest.MonkeyPatch) -> None:
    """A daemon built by a test (in-process or a subprocess, which inherits the environment)
    keeps its calibrations and control socket in a temporary folder, as systemd's
    StateDirectory/RuntimeDirectory would give it: never in the user's ~/.local/state or /run."""
    base = tmp_path_factory.mktemp("service")
    monkeypatch.setenv("STATE_DIRECTORY", str(base / "state"))
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(base / "run"))
