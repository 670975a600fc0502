"""The daemon's model: which file, checked against the configured sensors, ready to stream.

``--model`` wins, then ``model.path``, then the bundled model (:func:`resolve_model_path`);
:func:`fit_model` refuses a model that reads other sensors than the slots give or whose skeleton
cannot go on the wire; :func:`ready_stream` builds and warms its causal estimator, so what a
SIGHUP swaps in costs the tick nothing new.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

from ..bundled import BUNDLED_MODEL_NAME, bundled_model_path
from ..config import DEFAULT_MODEL_PATH, Config, SmoothingConfig
from ..errors import ModelError, WiimocapError
from ..layout import slot_layout
from ..publish import wire

if TYPE_CHECKING:
    from ..skeleton.skeleton import Skeleton

log = structlog.get_logger("wiimocapd.daemon")


def resolve_model_path(config: Config, cli_model: str | None) -> Path:
    """``--model`` if given, else ``model.path``, else the bundled one (``fallback_to_bundled``).

    Raises ModelError naming what was tried.
    """
    if cli_model is not None:
        path = Path(cli_model)
        if not path.is_file():
            raise ModelError(f"{path}: model file not found")
        return path
    path = Path(config.model.path)
    if path.is_file():
        return path
    near = _near(path)
    if near:  # a file of almost that name is there: a typo, not a model still to be trained
        raise ModelError(f"model.path = {str(path)!r}: model file not found; did you mean "
                         f"{near!r}?")
    if config.model.fallback_to_bundled:
        bundled = bundled_model_path()
        if bundled is not None:
            if config.model.path == DEFAULT_MODEL_PATH:
                log.info("model_fallback", missing=str(path), bundled=str(bundled),
                         hint="train a model and install it there (README: Train)")
            else:  # a path someone wrote: say so where it is seen
                log.warning("model_fallback", key="model.path", missing=str(path),
                            bundled=str(bundled), hint="the configured model file does not "
                            "exist; serving the bundled model instead")
            return bundled
        raise ModelError(f"{path}: model file not found, and no bundled model "
                         f"({BUNDLED_MODEL_NAME}) to fall back to")
    raise ModelError(f"{path}: model file not found (model.fallback_to_bundled = false)")


def _near(path: Path) -> str:
    """A file beside ``path`` with a name close to its own ("" if none)."""
    import difflib

    try:
        names = [p.name for p in path.parent.iterdir() if p.is_file()][:1000]
    except OSError:
        return ""
    close = difflib.get_close_matches(path.name, names, n=1, cutoff=0.8)
    return str(path.parent / close[0]) if close else ""


@dataclass
class FittedModel:
    """A loaded model checked against the configured sensors, ready to stream (the model may
    list them in another order: the selection stage reorders the frame)."""

    model: Any
    path: Path
    skeleton: Skeleton
    joints_version: int
    estimator: Any = None

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """The sensors the model reads, in its order."""
        return tuple(str(n) for n in self.model.sensor_names)

    def new_stream(self, config: Config | None = None) -> Any:
        """A fresh causal estimator (smoothing state starts empty), smoothed as ``config``
        says (default: the model's own filter)."""
        if config is None:
            return self.model.stream()
        if abs(config.capture.rate_hz - self.model.rate_hz) > 1e-6:
            log.warning("rate_mismatch", capture_rate_hz=config.capture.rate_hz,
                        model_rate_hz=self.model.rate_hz,
                        hint="the model's window and filter assume its own rate")
        return self.model.stream(live_filter(config.smoothing, config.capture.rate_hz,
                                             self.model.filter_order))


def live_filter(smoothing: SmoothingConfig, rate_hz: float,
                order: int = 2) -> Callable[[], Any] | None:
    """The ``[smoothing]`` section as a filter factory for ``PoseModel.stream`` (None: the
    model's own causal filter), designed for the tick rate ``rate_hz``."""
    from ..model.smoothing import CausalLowPass, OneEuroFilter

    if smoothing.filter == "model":
        return None
    if smoothing.filter == "none":
        return lambda: None
    if smoothing.filter == "butterworth":
        return lambda: CausalLowPass(smoothing.cutoff_hz, rate_hz, order)
    if smoothing.filter == "one_euro":
        return lambda: OneEuroFilter(rate_hz=rate_hz, min_cutoff_hz=smoothing.min_cutoff_hz,
                                     beta=smoothing.beta, d_cutoff_hz=smoothing.d_cutoff_hz)
    raise ValueError(f"smoothing.filter: unknown filter {smoothing.filter!r}")


def fit_model(model: Any, path: Path, sensor_names: Sequence[str]) -> FittedModel:
    """Check that ``model`` reads exactly the configured sensors; ModelError otherwise."""
    names = tuple(sensor_names)
    wanted = tuple(str(n) for n in model.sensor_names)
    kinds = dict(zip(names, slot_layout(names).kinds))
    layout = getattr(model, "layout", None)
    model_kinds = {s.name: s.kind for s in layout.sensors} if layout is not None else {}
    wrong_kind = [f"{n} is a {model_kinds[n]} in the model but a {kinds[n]} here"
                  for n in wanted if n in kinds and n in model_kinds and model_kinds[n] != kinds[n]]
    missing = [n for n in wanted if n not in names]
    unused = [n for n in names if n not in wanted]
    parts: list[str] = []
    if missing or unused or len(wanted) != len(names) or len(set(wanted)) != len(wanted):
        if missing:
            parts.append(f"it needs {', '.join(missing)} which the configuration does not have")
        if unused:
            parts.append(f"the configuration has {', '.join(unused)} which it does not read")
        if not parts:
            parts.append(f"it lists {len(wanted)} sensors for {len(names)} configured")
    parts.extend(wrong_kind)
    if parts:
        raise ModelError(f"{path}: model does not fit the configured sensors: {'; '.join(parts)}"
                         f" (model: {', '.join(wanted)}; configured [[controllers.slot]]: "
                         f"{', '.join(names)})")
    skeleton = model.skeleton  # the canonical T-pose body the poses refer to
    try:
        message = wire.skeleton_message_of(skeleton)
    except WiimocapError as err:
        raise ModelError(f"{path}: skeleton unusable on the wire: {err}") from err
    return FittedModel(model, path, skeleton, int(message["joints_version"]))


def load_fitted_model(config: Config, cli_model: str | None,
                      sensor_names: Sequence[str]) -> FittedModel:
    """Resolve, load and check the model in one call (start-up and SIGHUP)."""
    from ..model.runtime import load_pose_model  # numpy-heavy: not for ``--help``

    path = resolve_model_path(config, cli_model)
    model = load_pose_model(path)
    return fit_model(model, path, sensor_names)


def ready_stream(fitted: FittedModel, config: Config) -> Any:
    """Build ``fitted``'s estimator for ``config`` and step it once on a neutral frame (every
    array allocated, compiled code loaded), then reset it: what the tick thread swaps in costs
    it nothing new. ModelError if the model cannot stream."""
    try:
        estimator = fitted.new_stream(config)
        n = len(fitted.sensor_names)
        estimator.step(np.zeros((n, 3)), np.ones(n, dtype=bool))
        estimator.reset()
    except (MemoryError, ValueError, IndexError, TypeError, FloatingPointError) as err:
        raise ModelError(f"{fitted.path}: the model cannot stream ({type(err).__name__}: "
                         f"{err})") from err
    return estimator
