"""The daemon: controllers (or a recording) -> 60 Hz frames -> pose model -> ZeroMQ PUB.

One pipeline for every source (STYLE.md §2, SlimeVR's single tick thread)::

    reader threads / replay timeline ──> SnapshotBuffer ──> tick thread (this module):
        frame = buffer.take(t)                     60 Hz, capture clock (recording time in replay)
        step  = StreamingEstimator.step(accel_g, available)    causal, one frame at a time
        publish pose, sensors; status ~1 Hz; skeleton >= 1 Hz  (ZmqPublisher, never blocks)

* live: :func:`~wiimocapd.capture.sources.live_links` (hidraw, reconnect by slot address) under
  :class:`~wiimocapd.capture.pipeline.LiveCapture`; ``--simulate`` puts four simulated remotes on
  the real clock under the same LiveCapture;
* replay: :func:`~wiimocapd.capture.sources.replay_run`, i.e. ``run_timeline`` paced by the
  monotonic clock as recorded (``fast``: unpaced; ``loop``: again, ``t`` continuing).

The tick thread owns the model state and the PUB socket (pyzmq sockets are not thread-safe);
the reader threads only touch their transport and the buffer. Signals only set flags: SIGTERM /
SIGINT stop after the current frame, SIGHUP starts a background reload (config + model) whose
result the tick thread swaps in between two frames, so ``seq`` never skips. sd_notify: READY after
the first published frame, STATUS every 5 s, WATCHDOG every half ``WATCHDOG_USEC``, STOPPING.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import structlog
import zmq

from .bundled import BUNDLED_MODEL_NAME, bundled_model_path
from .capture import sources
from .capture.link import ControllerLink
from .capture.pipeline import LiveCapture
from .capture.snapshot import SensorFrame, SnapshotBuffer
from .config import (
    DEFAULT_MODEL_PATH,
    Config,
    PublishConfig,
    SlotConfig,
    SmoothingConfig,
    load_config,
)
from .errors import ModelError, WiimocapError
from .layout import slot_layout
from .logs import configure_logging
from .publish import wire
from .publish.publisher import (
    SkeletonBeacon,
    ZmqPublisher,
    is_remote_endpoint,
    load_curve_public_keys,
    load_curve_secret_key,
)
from .publish.sender import PublisherThread
from .sdnotify import Notifier, watchdog_interval_s
from .signals import held_reload_requested
from .transports.base import MonotonicClock
from .transports.recording import Recording, read_recording

log = structlog.get_logger("wiimocapd.daemon")

#: The Wii Remote's continuous report rate on a PC (no sniff mode, PROTOCOL §0.5); ``dropped`` on
#: the status topic is estimated against it (no sequence numbers in the reports).
NOMINAL_REPORT_HZ = 100.0

STATUS_PERIOD_S = 1.0
STATS_WINDOW_S = 10.0
NOTIFY_STATUS_PERIOD_S = 5.0
#: A connected sensor held this many ticks or more sets the pose's wire flag ``stale`` (a lost
#: report is common at 100 Hz reports / 60 Hz ticks; two ticks without a sample is not).
HELD_FLAG_TICKS = 2
#: Pose flag of the first frame after ticks were skipped (the process was paused): ``t`` jumps,
#: ``seq`` does not.
FLAG_TIME_JUMP = "time_jump"
#: At most one ``time_jump`` log line per this many seconds (the others are counted in it) ...
TIME_JUMP_LOG_S = 10.0
#: ... except for a jump this long (a pause, not a starved tick): always its own line.
TIME_JUMP_ALWAYS_LOG_S = 0.5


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


# ---------------------------------------------------------------------------------- the model


@dataclass
class FittedModel:
    """A loaded model checked against the configured sensors, ready to stream.

    ``perm[i]`` is the frame index of the model's sensor ``i``: the model may list the same
    sensors in another order than the configuration (slots assigned differently).
    """

    model: Any
    path: Path
    perm: np.ndarray
    skeleton: dict[str, Any]
    joints_version: int
    estimator: Any = None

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
    from .model.smoothing import CausalLowPass, OneEuroFilter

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


def frame_availability(connected: np.ndarray, ticks_since_fresh: np.ndarray) -> np.ndarray:
    """Which sensors the model may use this frame: the model package's rule (connected, and
    held for at most its ``MAX_HELD_TICKS``), so live and offline predictions agree."""
    from .model.runtime import frame_availability as _availability

    return _availability(connected, ticks_since_fresh)


def load_pose_model(path: Path) -> Any:
    """Load a model with the model package's loader (imported lazily: numpy-heavy)."""
    try:
        from .model.runtime import load_pose_model as _load
    except ImportError as err:  # pragma: no cover - only in a checkout without the runtime
        raise ModelError(f"model runtime not available: {err}") from err
    return _load(path)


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
    perm = np.array([names.index(n) for n in wanted], dtype=np.int64)
    try:
        skeleton = wire.skeleton_message(
            joints=list(model.joint_names),
            parents=list(model.parents),
            offsets=np.asarray(model.offsets_m),
        )
    except WiimocapError as err:
        raise ModelError(f"{path}: skeleton unusable on the wire: {err}") from err
    return FittedModel(model, path, perm, skeleton, int(skeleton["joints_version"]))


def load_fitted_model(config: Config, cli_model: str | None,
                      sensor_names: Sequence[str]) -> FittedModel:
    """Resolve, load and check the model in one call (start-up and SIGHUP)."""
    path = resolve_model_path(config, cli_model)
    model = load_pose_model(path)
    return fit_model(model, path, sensor_names)


# --------------------------------------------------------------------------------- the source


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
            if pace is not None and pace.start is not None and frame.t_newest is not None:
                frame = dataclasses.replace(frame, t_newest=pace.start + frame.t_newest)
            yield frame if offset == 0.0 else dataclasses.replace(frame, t=frame.t + offset)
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
        sims = sources.simulated_controllers(4, clock=clock, profile=spec.profile, seed=spec.seed,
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


# ------------------------------------------------------------------------------------ status


def _wire_state(link: ControllerLink) -> str:
    """LinkStats.state -> the status topic's life cycle (docs/wire-format.md)."""
    state = link.stats.state
    if state == "disconnected":
        return "lost" if link.stats.connects else "searching"
    if state == "bringup":
        return "calibrating" if link.stats.last_report_t is not None else "connecting"
    return state if state in wire.CONTROLLER_STATES else "connecting"


class StatusTracker:
    """Per-slot link health over the last :data:`STATS_WINDOW_S`, from the links' counters.

    Sampled once per status period by the tick thread; ``dropped`` estimates the data reports
    missing against :data:`NOMINAL_REPORT_HZ` while streaming (plus the undecodable ones). A slot
    whose link is replaced (each pass of ``--replay --loop`` builds new links, their counters
    at zero) starts its window again: counters of two links are not one series.
    """

    def __init__(self, slots: Sequence[SlotConfig]) -> None:
        self.slots = {s.slot: s for s in slots}
        self._hist: dict[int, deque[tuple[float, int, float, int]]] = {
            s: deque() for s in self.slots}
        self._link: dict[int, ControllerLink] = {}
        self._last_state: dict[int, str] = {}

    def rows(self, t: float, links: Sequence[ControllerLink]) -> list[wire.ControllerStatus]:
        """One status row per configured slot at capture time ``t``."""
        by_slot = {lk.slot: lk for lk in links}
        rows = []
        for n, slot in sorted(self.slots.items()):
            link = by_slot.get(n)
            if link is None:
                rows.append(wire.ControllerStatus(n, None, (slot.remote, slot.nunchuk), False,
                                                  "searching"))
                continue
            st = link.stats
            state = _wire_state(link)
            gap = st.max_gap_s
            st.max_gap_s = 0.0  # windowed here; a race with the reader only loses one max
            unusable = 0
            session = link.session
            if session is not None:
                unusable = int(sum(session.stats.unusable.values()))
            hist = self._hist[n]
            if self._link.get(n) is not link:
                self._link[n] = link
                hist.clear()
            hist.append((t, st.reports, gap, unusable))
            while len(hist) > 1 and t - hist[0][0] > STATS_WINDOW_S:
                hist.popleft()
            t0, r0, _, u0 = hist[0]
            span = t - t0
            received = st.reports - r0
            rate = received / span if span > 0 else st.recent_rate()
            dropped = 0
            if state == "streaming" and span > 0:
                dropped = max(0, round(span * NOMINAL_REPORT_HZ) - received)
            dropped += max(0, unusable - u0)
            battery = st.battery
            if battery is not None:
                battery = min(1.0, max(0.0, float(battery)))
            rows.append(wire.ControllerStatus(
                slot=n, serial=link.serial or None, segments=(slot.remote, slot.nunchuk),
                connected=link.connected and state in ("streaming", "stale"), state=state,
                battery=battery, reports_per_s=round(rate, 2), dropped=dropped,
                max_gap_ms=round(1000 * max(h[2] for h in hist), 2),
                extension=None if st.extension in ("none", "") else st.extension))
            if self._last_state.get(n) != state:
                self._last_state[n] = state
                log.info("controller_state", slot=n, state=state, serial=link.serial or None)
        return rows


# ----------------------------------------------------------------------------------- metrics


class Histogram:
    """Counts of durations in fixed log-spaced bins (1 µs .. 100 s, 2.3 % apart): percentiles
    of a whole run in constant memory (HdrHistogram's idea). A percentile is the geometric
    middle of its bin, within 1.2 % of the value; values outside the range land in the end bins."""

    LO_S: float = 1e-6
    DECADES: int = 8
    PER_DECADE: int = 100

    def __init__(self) -> None:
        self.counts = np.zeros(self.DECADES * self.PER_DECADE, dtype=np.int64)
        self.n = 0
        self.max = 0.0

    def add(self, seconds: float) -> None:
        """Count one duration (negative and NaN count as the lowest bin)."""
        x = seconds / self.LO_S
        i = int(math.log10(x) * self.PER_DECADE) if x > 1.0 else 0
        self.counts[min(i, len(self.counts) - 1)] += 1
        self.n += 1
        self.max = max(self.max, seconds)

    def percentile(self, q: float) -> float | None:
        """The ``q``-th percentile in seconds (None when empty)."""
        if self.n == 0:
            return None
        rank = max(1, math.ceil(q / 100.0 * self.n))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        return self.LO_S * 10.0 ** ((i + 0.5) / self.PER_DECADE)


@dataclass
class Metrics:
    """What the daemon measures about itself (``daemon_stats`` log line, sd_notify STATUS):
    percentiles over the whole run, in fixed memory (a service runs for months)."""

    frames: int = 0
    latency_s: Histogram = field(default_factory=Histogram)
    jitter_s: Histogram = field(default_factory=Histogram)
    """|tick interval - tick period|"""
    step_s: Histogram = field(default_factory=Histogram)
    reloads: int = 0
    time_jumps: int = 0
    started_mono: float = field(default_factory=time.monotonic)

    def summary(self) -> dict[str, Any]:
        """Percentiles in ms (None when nothing measured)."""

        def pct(h: Histogram, q: float) -> float | None:
            v = h.percentile(q)
            return None if v is None else round(v * 1000.0, 3)

        elapsed = time.monotonic() - self.started_mono
        return {
            "frames": self.frames,
            "pose_hz": round(self.frames / elapsed, 2) if elapsed > 0 else 0.0,
            "latency_p50_ms": pct(self.latency_s, 50), "latency_p99_ms": pct(self.latency_s, 99),
            "jitter_p50_ms": pct(self.jitter_s, 50), "jitter_p99_ms": pct(self.jitter_s, 99),
            "jitter_max_ms": round(self.jitter_s.max * 1000.0, 3),
            "step_p50_ms": pct(self.step_s, 50), "step_p99_ms": pct(self.step_s, 99),
            "reloads": self.reloads, "time_jumps": self.time_jumps,
        }


# ------------------------------------------------------------------------------------ daemon


@dataclass
class _FailedStep:
    """Stands in for a StreamStep when the model raised: the held pose, flagged ``no_model``."""

    quat: np.ndarray
    cluster: int = -1
    blend: list[tuple[int, float]] | None = None
    flags: tuple[str, ...] = ("no_model",)


@dataclass
class _Reload:
    """A finished background reload, waiting for the tick thread."""

    config: Config | None = None
    fitted: FittedModel | None = None
    publisher: PublisherThread | None = None
    """A new publisher (the CURVE keys changed), or None to keep the running one."""
    error: str | None = None


class Daemon:
    """Runs the pipeline until the source ends, ``max_frames`` are out, or :meth:`request_stop`.

    Parameters
    ----------
    config : Config
        Validated configuration (CLI overrides applied).
    source : FrameSource
        Built by :func:`open_source` (or by a test).
    fitted : FittedModel
        The model, already checked against ``config``'s sensors.
    max_frames : int, optional
        Stop after publishing this many frames (``--seconds``).
    wait_subscriber_s : float
        Before the first frame, wait up to this long for a first subscriber (0: do not wait).
    reload : callable, optional
        ``reload() -> (Config, FittedModel)``, run in a background thread on SIGHUP.
    context : zmq.Context, optional
        For ``inproc://`` endpoints in tests.
    notifier : Notifier, optional
        sd_notify client; default from ``$NOTIFY_SOCKET``.
    """

    def __init__(self, config: Config, source: FrameSource, fitted: FittedModel, *,
                 max_frames: int | None = None, wait_subscriber_s: float = 0.0,
                 reload: Callable[[], tuple[Config, FittedModel]] | None = None,
                 context: zmq.Context[Any] | None = None, notifier: Notifier | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.source = source
        self.fitted = fitted
        self.max_frames = max_frames
        self.wait_subscriber_s = wait_subscriber_s
        self.reload_fn = reload
        self.context = context
        self.notifier = notifier or Notifier.from_env()
        self.clock = clock
        self.names = config.controllers.sensor_names
        self.metrics = Metrics()
        self.status = StatusTracker(config.controllers.slots)
        self.beacon = SkeletonBeacon(1.0)
        self.seq = 0
        self.publisher: PublisherThread | None = None
        self.stop_event = threading.Event()
        self.stop_reason = ""
        self._reload_requested = threading.Event()
        self._reload_thread: threading.Thread | None = None
        self._pending: _Reload | None = None
        self._pending_lock = threading.Lock()
        self._bad_flags: set[str] = set()
        self._last_quat: np.ndarray | None = None
        self._curve: tuple[str | None, list[str] | None] = (None, None)
        self._jump_logged = (-math.inf, 0)
        self.model_errors = 0

    # -- control (any thread, signal handlers) -------------------------------------------------
    def request_stop(self, reason: str = "requested") -> None:
        """Stop after the current frame."""
        self.stop_reason = self.stop_reason or reason
        self.stop_event.set()

    def request_reload(self) -> None:
        """Reload config and model in the background; swapped in between two frames."""
        self._reload_requested.set()

    def install_signal_handlers(self) -> None:
        """SIGTERM/SIGINT stop, SIGHUP reloads (main thread only; handlers just set flags).
        A SIGHUP that arrived while starting (:func:`wiimocapd.signals.hold_reloads`) becomes
        a reload now."""
        signal.signal(signal.SIGTERM, lambda *_: self.request_stop("SIGTERM"))
        signal.signal(signal.SIGINT, lambda *_: self.request_stop("SIGINT"))
        signal.signal(signal.SIGHUP, lambda *_: self.request_reload())
        if held_reload_requested():
            log.info("reload_requested_during_start")
            self.request_reload()

    # -- publisher -------------------------------------------------------------------------------
    def _open_publisher(self, pc: PublishConfig) -> PublisherThread:
        """Bind ``pc``'s endpoints (errors here, in the caller) and start the publisher thread."""
        secret = load_curve_secret_key(pc.curve_secret_key_file) \
            if pc.curve_secret_key_file else None
        clients = load_curve_public_keys(pc.curve_client_keys_file) \
            if pc.curve_client_keys_file else None
        pub = ZmqPublisher(pc.endpoints, sndhwm=pc.sndhwm, allow_remote=pc.allow_remote,
                           curve_secret_key=secret, curve_client_keys=clients,
                           context=self.context, xpub=True, max_subscribers=pc.max_subscribers)
        self._curve = (secret, clients)
        log.info("publisher_bound", endpoints=pub.endpoints, sndhwm=pc.sndhwm,
                 curve=secret is not None, max_subscribers=pc.max_subscribers)
        _warn_if_open(pc, secret is not None)
        return PublisherThread(pub)

    def _reconfigure_publisher(self, new: Config, result: _Reload) -> Config:
        """Apply a changed ``[publish]`` (reload thread). Endpoints, ``sndhwm``,
        ``max_subscribers`` and ``allow_remote`` change on the running socket, so subscribers
        of an endpoint that stays keep streaming without a gap; other CURVE keys need a new
        socket (every subscriber reconnects). On failure the old ``[publish]`` stays."""
        old, pc = self.config.publish, new.publish
        pub = self.publisher
        assert pub is not None
        try:
            secret = load_curve_secret_key(pc.curve_secret_key_file) \
                if pc.curve_secret_key_file else None
            clients = load_curve_public_keys(pc.curve_client_keys_file) \
                if pc.curve_client_keys_file else None
            if (secret, clients) != self._curve:
                log.warning("publisher_rebuilt", reason="CURVE keys changed",
                            effect="every subscriber reconnects")
                pub.close()
                try:
                    result.publisher = self._open_publisher(pc)
                except WiimocapError:
                    result.publisher = self._open_publisher(old)
                    raise
                return new
            if pc == old:
                return new
            pub.rebind(pc.endpoints, allow_remote=pc.allow_remote)
            if pc.sndhwm != old.sndhwm:
                pub.set_sndhwm(pc.sndhwm)
            if pc.max_subscribers != old.max_subscribers:
                pub.set_max_subscribers(pc.max_subscribers)
            log.info("publisher_rebound", endpoints=pub.endpoints, sndhwm=pc.sndhwm,
                     max_subscribers=pc.max_subscribers)
            _warn_if_open(pc, secret is not None)
            return new
        except WiimocapError as err:
            log.error("rebind_failed", error=str(err), kept=list(old.endpoints))
            return dataclasses.replace(new, publish=old)

    # -- reload (background thread) ------------------------------------------------------------
    def _reload_worker(self) -> None:
        """Everything slow or fallible of a reload, off the tick thread: read and check the
        config and model, build and run the new estimator once, rebind the publisher. The
        tick thread then only swaps references (:meth:`_apply`)."""
        self.notifier.reloading()
        result = _Reload()
        try:
            if self.reload_fn is None:
                raise WiimocapError("no reload source (not started from the command line)")
            config, fitted = self.reload_fn()
            old = self.config
            ignored = [name for name in ("controllers", "capture")
                       if getattr(config, name) != getattr(old, name)]
            if ignored:  # links and the tick rate are built once; changing them needs a restart
                log.warning("reload_needs_restart", sections=ignored)
                config = dataclasses.replace(config, controllers=old.controllers,
                                             capture=old.capture)
            fitted.estimator = ready_stream(fitted, config)
            result.config = self._reconfigure_publisher(config, result)
            result.fitted = fitted
        except WiimocapError as err:
            result.error = str(err)
        except Exception as err:  # a reload must never take the stream down
            log.exception("reload_crashed")
            result.error = f"{type(err).__name__}: {err}"
        with self._pending_lock:
            self._pending = result

    def _maybe_reload(self) -> None:
        if self._reload_requested.is_set() and self._reload_thread is None:
            self._reload_requested.clear()
            log.info("reload_started")
            self._reload_thread = threading.Thread(target=self._reload_worker, daemon=True,
                                                   name="reload")
            self._reload_thread.start()
        with self._pending_lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        self._reload_thread = None
        if pending.publisher is not None:
            self.publisher = pending.publisher
        if pending.error is not None:
            log.error("reload_failed", error=pending.error, kept=str(self.fitted.path))
            self.notifier.ready(f"reload failed: {pending.error}"[:200])
            return
        assert pending.config is not None and pending.fitted is not None
        try:
            self._apply(pending.config, pending.fitted)
        except Exception as err:  # never end the daemon on a reload: keep what runs
            log.exception("reload_failed", error=f"{type(err).__name__}: {err}",
                          kept=str(self.fitted.path))
            self.notifier.ready(f"reload failed: {type(err).__name__}: {err}"[:200])

    def _apply(self, new: Config, fitted: FittedModel) -> None:
        """Swap in a reloaded config and a model whose estimator is built (tick thread,
        between two frames)."""
        if new.logging != self.config.logging:
            configure_logging(as_json=new.logging.json, level=new.logging.level)
        self.fitted = fitted
        self.config = new
        self.metrics.reloads += 1
        log.info("reloaded", model=str(fitted.path), joints_version=fitted.joints_version,
                 smoothing=new.smoothing.filter,
                 endpoints=self.publisher.endpoints if self.publisher else None)
        self.notifier.ready(self._status_text())

    # -- the tick --------------------------------------------------------------------------------
    def _pose_body(self, frame: SensorFrame, t_pub: float, jumped: bool) -> dict[str, Any]:
        fitted = self.fitted
        available = frame_availability(frame.connected, frame.ticks_since_fresh)
        perm = fitted.perm
        t0 = self.clock()
        try:
            step = fitted.estimator.step(frame.accel_g[perm], available[perm])
            self._last_quat = step.quat
        except Exception as err:  # one bad frame must not end the stream: hold the last pose
            self.model_errors += 1
            if self.model_errors == 1 or self.model_errors % 600 == 0:
                log.exception("model_step_failed", count=self.model_errors, error=str(err))
            quat = self._last_quat if self._last_quat is not None else \
                np.tile([1.0, 0.0, 0.0, 0.0], (len(fitted.skeleton["joints"]), 1))
            step = _FailedStep(quat)
        self.metrics.step_s.add(self.clock() - t0)
        flags = []
        for f in step.flags:
            if wire._FLAG_RE.fullmatch(f):
                flags.append(f)
            elif f not in self._bad_flags:
                self._bad_flags.add(f)
                log.warning("model_flag_dropped", flag=f)
        held = frame.connected & (frame.ticks_since_fresh >= HELD_FLAG_TICKS)
        if held.any() and "stale" not in flags:
            flags.append("stale")
        if jumped:
            flags.append(FLAG_TIME_JUMP)
        missing = [n for n, ok in zip(self.names, available, strict=True) if not ok]
        blend = step.blend
        return wire.pose_message(
            seq=self.seq, t=frame.t, t_pub=t_pub, joints_version=fitted.joints_version,
            quat=step.quat, fresh=frame.fresh, cluster=int(step.cluster),
            blend=None if blend is None else [(int(c), float(w)) for c, w in blend],
            missing=missing, flags=flags)

    def _time_jumped(self, t: float, last_t: float | None) -> bool:
        """True when frame time ``t`` skipped ticks since ``last_t`` (the process was paused,
        or a replay jumped); logged, at most one line per :data:`TIME_JUMP_LOG_S` unless the
        jump is a pause (:data:`TIME_JUMP_ALWAYS_LOG_S`)."""
        period = 1.0 / self.config.capture.rate_hz
        if last_t is None or t - last_t <= 1.5 * period:
            return False
        self.metrics.time_jumps += 1
        now = self.clock()
        last_line, since = self._jump_logged
        if now - last_line >= TIME_JUMP_LOG_S or t - last_t >= TIME_JUMP_ALWAYS_LOG_S:
            log.warning("time_jump", seq=self.seq, jump_s=round(t - last_t, 4),
                        skipped_ticks=round((t - last_t) / period) - 1,
                        jumps_since_last_line=since + 1,
                        hint="the process was paused (SIGSTOP, suspend, VM) or starved of CPU;"
                             " the stream resumes on the current tick")
            self._jump_logged = (now, 0)
        else:
            self._jump_logged = (last_line, since + 1)
        return True

    def _status_text(self) -> str:
        m = self.metrics.summary()
        n = sum(1 for lk in self.source.links if lk.connected)
        lat = f", latency p50 {m['latency_p50_ms']:.1f} ms" if m["latency_p50_ms"] else ""
        return (f"{self.source.kind}: {m['pose_hz']:.1f} poses/s, seq {self.seq}, "
                f"{n}/{len(self.config.controllers.slots)} controllers{lat}")

    def run(self) -> int:
        """The tick loop (call from the thread that should own the socket). Returns 0."""
        if self.fitted.estimator is None:
            self.fitted.estimator = ready_stream(self.fitted, self.config)
        self.publisher = self._open_publisher(self.config.publish)
        watchdog_s = watchdog_interval_s()
        next_watchdog = self.clock()
        next_notify = self.clock() + NOTIFY_STATUS_PERIOD_S
        next_stats = self.clock() + STATS_WINDOW_S
        next_status_t: float | None = None
        last_tick: float | None = None
        last_t: float | None = None
        period = 1.0 / self.config.capture.rate_hz
        ready = False
        try:
            if self.wait_subscriber_s > 0:
                log.info("waiting_for_subscriber", timeout_s=self.wait_subscriber_s)
                if not self.publisher.wait_for_subscriber(self.wait_subscriber_s,
                                                          self.stop_event):
                    log.warning("no_subscriber", waited_s=self.wait_subscriber_s)
            self.metrics.started_mono = self.clock()
            log.info("daemon_started", source=self.source.kind, model=str(self.fitted.path),
                     joints=len(self.fitted.skeleton["joints"]),
                     rate_hz=self.config.capture.rate_hz, sensors=list(self.names),
                     smoothing=self.config.smoothing.filter)
            for frame in self.source.frames:
                if self.stop_event.is_set():
                    break
                now = self.clock()
                if last_tick is not None:
                    self.metrics.jitter_s.add(abs(now - last_tick - period))
                last_tick = now
                self._maybe_reload()
                pub = self.publisher
                assert pub is not None
                if pub.failed is not None:
                    self.stop_reason = "publisher_failed"
                    raise WiimocapError(f"publisher thread failed: {pub.failed}")
                jumped = self._time_jumped(frame.t, last_t)
                last_t = frame.t
                version = self.fitted.joints_version
                wait = not self.source.monotonic  # a replay's tick has no deadline
                if self.beacon.due(frame.t, version):
                    pub.publish(wire.TOPIC_SKELETON, self.fitted.skeleton, wait=wait)
                if next_status_t is None or frame.t >= next_status_t or frame.t < \
                        next_status_t - 2 * STATUS_PERIOD_S:
                    next_status_t = frame.t + STATUS_PERIOD_S
                    pub.publish(wire.TOPIC_STATUS, wire.status_message(
                        t=frame.t, controllers=self.status.rows(frame.t, self.source.links)),
                        wait=wait)
                body = self._pose_body(frame, time.time(), jumped)
                pub.publish(wire.TOPIC_POSE, body, wait=wait)
                pub.publish(wire.TOPIC_SENSORS, wire.sensors_message(
                    seq=self.seq, t=frame.t, names=self.names, accel_g=frame.accel_g,
                    fresh=frame.fresh, ticks_since_fresh=frame.ticks_since_fresh), wait=wait)
                done = self.clock()
                if self.source.monotonic and frame.t_newest is not None:
                    self.metrics.latency_s.add(done - frame.t_newest)
                self.seq += 1
                self.metrics.frames += 1
                if not ready:
                    ready = True
                    self.notifier.ready(self._status_text())
                    log.info("first_frame_published", t=round(frame.t, 4))
                if watchdog_s is not None and done >= next_watchdog:
                    self.notifier.watchdog()
                    next_watchdog = done + watchdog_s / 2
                if done >= next_notify:
                    next_notify = done + NOTIFY_STATUS_PERIOD_S
                    self.notifier.status(self._status_text())
                if done >= next_stats:
                    next_stats = done + STATS_WINDOW_S
                    self._log_stats()
                if self.max_frames is not None and self.seq >= self.max_frames:
                    self.request_stop("max_frames")
                    break
            else:
                self.stop_reason = self.stop_reason or "source_ended"
        finally:
            self.notifier.stopping()
            self.source.close()
            reloading = self._reload_thread
            if reloading is not None:  # a reload still running: let it end, drop what it built
                reloading.join(2.0)
                with self._pending_lock:
                    late, self._pending = self._pending, None
                if late is not None and late.publisher is not None:
                    late.publisher.close()
            summary = self.metrics.summary()
            if self.publisher is not None:
                self.publisher.close()
                summary.update(sent=self.publisher.sent, send_refused=self.publisher.dropped,
                               subscribers_dropped=sum(self.publisher.guard_cuts.values()))
            log.info("daemon_stopped", reason=self.stop_reason or "error", seq=self.seq,
                     **summary)
        return 0

    def _log_stats(self) -> None:
        """The canonical lines every 10 s: one per controller, one for the daemon (STYLE §7)."""
        for lk in self.source.links:
            st = lk.stats
            log.info("controller_stats", slot=lk.slot, state=st.state,
                     reports_per_s=round(st.reports_per_s, 1), reports=st.reports,
                     losses=st.losses, battery=st.battery)
        pub = self.publisher
        extra = {} if pub is None else {"subscribers": pub.subscribers,
                                        "subscribers_dropped": sum(pub.guard_cuts.values())}
        log.info("daemon_stats", seq=self.seq, **self.metrics.summary(), **extra)


def _warn_if_open(pc: PublishConfig, curve: bool) -> None:
    """One warning when the stream is served beyond this host without encryption."""
    remote = [e for e in pc.endpoints if is_remote_endpoint(e)]
    if remote and not curve:
        log.warning("publish_unencrypted_remote", endpoints=remote,
                    keys=["publish.allow_remote", "publish.curve_secret_key_file"],
                    hint="anyone who can reach these interfaces can read the stream; set "
                         "publish.curve_secret_key_file (docs/wire-format.md, CURVE)")


def ready_stream(fitted: FittedModel, config: Config) -> Any:
    """Build ``fitted``'s estimator for ``config`` and step it once on a neutral frame (every
    array allocated, compiled code loaded), then reset it: what the tick thread swaps in costs
    it nothing new. ModelError if the model cannot stream."""
    try:
        estimator = fitted.new_stream(config)
        n = len(fitted.perm)
        estimator.step(np.zeros((n, 3)), np.ones(n, dtype=bool))
        estimator.reset()
    except (MemoryError, ValueError, IndexError, TypeError, FloatingPointError) as err:
        raise ModelError(f"{fitted.path}: the model cannot stream ({type(err).__name__}: "
                         f"{err})") from err
    return estimator


# ------------------------------------------------------------------------------- entry point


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
    if threading.current_thread() is threading.main_thread():
        daemon.install_signal_handlers()
    return daemon.run()
