"""The daemon: controllers (or a recording) -> 60 Hz frames -> stages -> pose model -> outputs.

One pipeline for every source (STYLE.md §2, SlimeVR's single tick thread)::

    reader threads / replay timeline ──> SnapshotBuffer ──> tick thread (core.Daemon):
        frame  = buffer.take(t)                     60 Hz, capture clock (recording time in replay)
        staged = stages.process(frame)              model's sensor order, availability, (calib.)
        step   = StreamingEstimator.step(staged.accel_g, staged.available)   causal
        every output.send_pose(PoseFrame)           ZeroMQ stream, [[output]] sinks; never blocks

Modules: :mod:`~wiimocapd.daemon.core` (the tick and the housekeeping between ticks),
:mod:`~wiimocapd.daemon.model` (which model file, fitted to the configured sensors),
:mod:`~wiimocapd.daemon.source` (live, simulated or replayed frames),
:mod:`~wiimocapd.daemon.status` (the ``status`` rows), :mod:`~wiimocapd.daemon.metrics`
(latency, jitter and step percentiles in fixed memory). Outputs are :mod:`wiimocapd.outputs`,
stages :mod:`wiimocapd.stages`, signals :func:`wiimocapd.signals.daemon_signals`.

Signals only set flags: SIGTERM / SIGINT stop after the current frame, SIGHUP starts a
background reload (config + model + outputs' settings) that the tick thread swaps in between two
frames, so ``seq`` never skips. sd_notify: READY once the first pose is out, STATUS every 5 s,
WATCHDOG every half ``WATCHDOG_USEC``, STOPPING.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..config import Config, load_config
from ..logs import configure_logging
from ..signals import daemon_signals
from .core import FLAG_TIME_JUMP, HELD_FLAG_TICKS, Daemon
from .metrics import Histogram, Metrics
from .model import (
    FittedModel,
    fit_model,
    live_filter,
    load_fitted_model,
    ready_stream,
    resolve_model_path,
)
from .source import FrameSource, SourceSpec, open_source
from .status import StatusTracker

__all__ = ["FLAG_TIME_JUMP", "HELD_FLAG_TICKS", "Daemon", "FittedModel", "FrameSource",
           "Histogram", "Metrics", "SourceSpec", "StatusTracker", "build_config", "fit_model",
           "live_filter", "load_fitted_model", "open_source", "ready_stream",
           "resolve_model_path", "run_daemon"]


def build_config(config_path: str | None, overrides: Mapping[str, Any]) -> Config:
    """``--config`` (or the default path, missing = defaults) plus flag overrides."""
    return load_config(config_path, overrides)


def run_daemon(*, config_path: str | None, overrides: Mapping[str, Any], spec: SourceSpec,
               cli_model: str | None, seconds: float | None = None,
               wait_subscriber_s: float = 0.0) -> int:
    """What ``wiimocapd run`` does: load, check, build, run in this (main) thread."""
    config = build_config(config_path, overrides)
    if config.logging.level != "info" or config.logging.json is not None:
        configure_logging(as_json=config.logging.json, level=config.logging.level)
    names = config.controllers.sensor_names
    fitted = load_fitted_model(config, cli_model, names)  # refuse a bad model before any I/O
    fitted.estimator = ready_stream(fitted, config)
    source = open_source(spec, config)

    def reload() -> tuple[Config, FittedModel]:
        new = build_config(config_path, overrides)
        # the running links keep the start-up sensor order; the new model must fit it
        return new, load_fitted_model(new, cli_model, names)

    max_frames = None if seconds is None else max(1, math.floor(seconds * config.capture.rate_hz
                                                                + 1e-9))
    daemon = Daemon(config, source, fitted, max_frames=max_frames,
                    wait_subscriber_s=wait_subscriber_s, reload=reload)
    with daemon_signals(daemon.request_stop, daemon.request_reload):
        return daemon.run()
