"""Data files shipped inside the package, found through importlib.resources (never the checkout).

The default model lives in ``wiimocapd/data/`` (licence CC BY-NC 4.0, see the README there), so
a wheel install, a service venv and an editable checkout all load the same file.
"""

from __future__ import annotations

import atexit
import contextlib
import os
from importlib import resources
from pathlib import Path

from .errors import ModelError

BUNDLED_MODEL_NAME = "default-model.npz"

# as_file() is a no-op for an installed (file-system) package; for a zipped one it extracts a
# temporary copy, which must outlive every load (SIGHUP reloads), so it is closed at exit.
_extracted = contextlib.ExitStack()
atexit.register(_extracted.close)


def bundled_model_path() -> Path | None:
    """The bundled default model, or None if this install has none.

    ``$WIIMOCAPD_BUNDLED_MODEL`` names another file to use instead (tests, custom builds).
    """
    env = os.environ.get("WIIMOCAPD_BUNDLED_MODEL")
    if env:
        return Path(env) if Path(env).is_file() else None
    res = resources.files(__package__).joinpath("data", BUNDLED_MODEL_NAME)
    if not res.is_file():
        return None
    return _extracted.enter_context(resources.as_file(res))


def model_or_bundled(cli_model: str | None) -> Path:
    """``--model`` if given, else the bundled default model; ModelError naming what is missing."""
    if cli_model is not None:
        path = Path(cli_model)
        if not path.is_file():
            raise ModelError(f"{path}: model file not found")
        return path
    bundled = bundled_model_path()
    if bundled is None:
        where = os.environ.get("WIIMOCAPD_BUNDLED_MODEL") or f"wiimocapd/data/{BUNDLED_MODEL_NAME}"
        raise ModelError(f"no --model given and no bundled model ({where}) in this install")
    return bundled
