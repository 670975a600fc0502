"""Where the daemon's frames come from: live controllers, simulated ones, or a recording.

* live: :func:`~wiimocapd.capture.sources.live_links` (hidraw, reconnect by slot address) under
  :class:`~wiimocapd.capture.pipeline.LiveCapture`; ``--simulate`` puts four simulated remotes on
  the real clock under the same LiveCapture;
* replay: :func:`~wiimocapd.capture.sources.replay_run`, i.e. ``run_timeline`` paced by the
  monotonic clock as recorded (``fast``: unpaced; ``loop``: again, ``t`` continuing).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import structlog

from ..capture import sources
from ..capture.link import ControllerLink
from ..capture.pipeline import LiveCapture
from ..capture.snapshot import SensorFrame, SnapshotBuffer
from ..config import Config
from ..errors import WiimocapError
from ..transports.base import MonotonicClock
from ..transports.recording import Recording, read_recording

log = structlog.get_logger("wiimocapd.daemon")


@dataclass
class SourceSpec:
    """What to capture from; the ``run`` flags."""

    replay: str | None = None
    fast: bool = False
    loop: bool = False
    simulate: bool = False
    profile: str = "realistic"
    seed: int = 0
    kernel: str | None = None  # simulate: the kernel driver bound to each remote


@dataclass
class FrameSource:
    """A built capture pipeline: frames to consume, its links (for ``status``), a closer.

    ``monotonic`` says whether the frames' ``t_newest`` (arrival of the newest sample) is on
    ``time.monotonic()``, the tick thread's clock, so the latency from a report's arrival to
    its pose's publication can be measured: live, and in a paced replay, whose recorded
    arrivals happen at the pass's start plus their recording time.
    """

    kind: str
    links: list[ControllerLink]
    frames: Iterator[SensorFrame]
    close: Callable[[], None] = lambda: None
    monotonic: bool = False
    sims: list[Any] = field(default_factory=list)


class _PassClock(MonotonicClock):
    """The monotonic clock pacing one replay pass. Its first reading is the pass's start, which
    ``run_timeline`` takes as recording time 0, so a report recorded at ``t`` arrives at
    ``start + t`` on the monotonic clock."""

    def __init__(self) -> None:
        self.start: float | None = None

    def now(self) -> float:
        t = super().now()
        if self.start is None:
            self.start = t
        return t


def _replay_frames(recording: Recording, config: Config, fast: bool, loop: bool,
                   links: list[ControllerLink]) -> Iterator[SensorFrame]:
    """Frames of a recording, again and again with ``loop``; ``t`` keeps growing across passes
    (each pass is offset by the previous pass's last tick), so clients see one timeline. Paced,
    ``t_newest`` is on the monotonic clock (:class:`FrameSource`)."""
    offset = 0.0
    while True:
        pace = None if fast else _PassClock()
        run = sources.replay_run(recording, fast=fast, config=config, pace=pace)
        links[:] = run.links
        last = None
        for frame in run.frames:
            if last is None and pace is not None and pace.start is not None:
                # where recording time 0 of this pass is on the monotonic clock (bench-daemon)
                log.info("replay_pass_started", t=round(offset, 6),
                         start_monotonic_s=round(pace.start, 6))
            last = frame
            # one copy of the frame at most (a replace costs more than the rest of this loop)
            t = frame.t + offset
            if pace is not None and pace.start is not None and frame.t_newest is not None:
                frame = dataclasses.replace(frame, t=t, t_newest=pace.start + frame.t_newest)
            elif offset != 0.0:
                frame = dataclasses.replace(frame, t=t)
            yield frame
        if not loop:
            return
        if last is None:
            raise WiimocapError("recording yields no frames; cannot --loop it")
        offset += last.t
        log.info("replay_looped", offset_s=round(offset, 3))


def open_source(spec: SourceSpec, config: Config) -> FrameSource:
    """Build the capture pipeline ``spec`` asks for, on the configured sensor order."""
    if spec.replay is not None:
        recording = read_recording(spec.replay)
        links: list[ControllerLink] = []
        frames = _replay_frames(recording, config, spec.fast, spec.loop, links)
        return FrameSource("replay", links, frames, monotonic=not spec.fast)
    buffer = SnapshotBuffer.of_layout(config.controllers.layout)
    clock = MonotonicClock()
    if spec.simulate:
        from ..mounting.wearer import guided_simulated_controllers

        # wearers who follow the calibration guidance of their remote's LEDs and rumble
        sims = guided_simulated_controllers(config.controllers.sensor_names, clock=clock,
                                            profile=spec.profile, seed=spec.seed,
                                            kernel=spec.kernel)
        links = sources.simulated_links(sims, buffer, config=config)
    else:
        sims = []
        links = sources.live_links(config, buffer)
        sources.open_now(links)
    live = LiveCapture(links, buffer, rate_hz=config.capture.rate_hz, clock=clock,
                       scan_interval_s=config.capture.scan_interval_s)
    return FrameSource("simulate" if spec.simulate else "live", links, live.frames(),
                       close=live.stop, monotonic=True, sims=sims)
