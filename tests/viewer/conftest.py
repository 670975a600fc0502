"""The viewer tests use the app tests' skeleton fixtures."""

from tests.apps.conftest import bundled_model, model_skeleton_msg  # noqa: F401
