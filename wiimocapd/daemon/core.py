"""The tick thread: one frame -> stages -> model -> every output, and the jobs between frames.

:meth:`Daemon._tick` is the per-frame work (the processing stages, the model's causal step, one
:class:`~wiimocapd.outputs.base.PoseFrame` fanned out to every output); :meth:`Daemon._housekeeping`
is everything else a tick may have to do first: swap in a finished reload, poll the outputs,
the ``status`` topic (about 1 Hz on frame time), and on the wall clock sd_notify READY /
WATCHDOG / STATUS and the 10 s stats lines.

The tick thread owns the model state, the stages and the outputs; the reader threads only touch
their transport and the buffer. SIGHUP starts a background reload (config, model, outputs'
settings) whose result the tick thread swaps in between two frames, so ``seq`` never skips.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from ..capture.snapshot import SensorFrame
from ..config import Config
from ..errors import WiimocapError
from ..logs import configure_logging
from ..osthread import name_current_thread
from ..outputs.base import OutputEnv, OutputFailed, PoseFrame, StatusFrame
from ..outputs.fanout import OutputChange, OutputSet
from ..publish import wire
from ..sdnotify import Notifier, watchdog_interval_s
from ..stages import StageChain, build_stages, link_controllers
from .metrics import Metrics
from .model import FittedModel, ready_stream
from .source import FrameSource
from .status import STATS_WINDOW_S, StatusTracker

log = structlog.get_logger("wiimocapd.daemon")

STATUS_PERIOD_S = 1.0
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
#: A failing model or stage is logged on its first error and then every this many.
LOG_EVERY = 600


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
    stages: StageChain | None = None
    """A new chain (the new model reads the sensors in another order), or None to reload the
    running stages with the new config."""
    outputs: OutputChange | None = None
    error: str | None = None


class Daemon:
    """Runs the pipeline until the source ends, ``max_frames`` are out, or :meth:`request_stop`.

    Parameters
    ----------
    config : Config
        Validated configuration (CLI overrides applied).
    source : FrameSource
        Built by :func:`~wiimocapd.daemon.source.open_source` (or by a test).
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
                 context: Any = None, notifier: Notifier | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.source = source
        self.fitted = fitted
        self.max_frames = max_frames
        self.wait_subscriber_s = wait_subscriber_s
        self.reload_fn = reload
        self.notifier = notifier or Notifier.from_env()
        self.clock = clock
        self.names = config.controllers.sensor_names
        self.metrics = Metrics()
        self.status = StatusTracker(config.controllers.slots)
        self.stages = self._build_stages(config, fitted)
        self.outputs = OutputSet(config.output_configs(),
                                 OutputEnv(config=config, realtime=source.monotonic,
                                           zmq_context=context))
        self.seq = 0
        self.stop_event = threading.Event()
        self.stop_reason = ""
        self._reload_requested = threading.Event()
        self._reload_thread: threading.Thread | None = None
        self._pending: _Reload | None = None
        self._pending_lock = threading.Lock()
        self._bad_flags: set[str] = set()
        self._last_quat: np.ndarray | None = None
        self._jump_logged = (-math.inf, 0)
        self.model_errors = 0
        self.stage_errors = 0
        # housekeeping's schedule (set by run)
        self._ready = False
        self._watchdog_s: float | None = None
        self._next_watchdog = self._next_notify = self._next_stats = 0.0
        self._next_status_t: float | None = None
        self._last_tick: float | None = None
        self._last_t: float | None = None

    def _build_stages(self, config: Config, fitted: FittedModel) -> StageChain:
        return build_stages(config, self.names, fitted.sensor_names,
                            live=self.source.kind != "replay",
                            controllers=link_controllers(self.source.links))

    # -- control (any thread, signal handlers) -------------------------------------------------
    def request_stop(self, reason: str = "requested") -> None:
        """Stop after the current frame."""
        self.stop_reason = self.stop_reason or reason
        self.stop_event.set()

    def request_reload(self) -> None:
        """Reload config and model in the background; swapped in between two frames."""
        self._reload_requested.set()

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> int:
        """The tick loop (call from the thread that should own the outputs). Returns 0."""
        if self.fitted.estimator is None:
            self.fitted.estimator = ready_stream(self.fitted, self.config)
        try:
            self.outputs.open()
        except BaseException:  # a bad endpoint at start: nothing ran, release the source
            self.source.close()
            raise
        self._watchdog_s = watchdog_interval_s()
        now = self.clock()
        self._next_watchdog = now
        self._next_notify = now + NOTIFY_STATUS_PERIOD_S
        self._next_stats = now + STATS_WINDOW_S
        try:
            self.outputs.send_skeleton(self.fitted.skeleton)
            if self.wait_subscriber_s > 0:
                log.info("waiting_for_subscriber", timeout_s=self.wait_subscriber_s)
                if not self.outputs.wait_for_subscriber(self.wait_subscriber_s,
                                                        self.stop_event):
                    log.warning("no_subscriber", waited_s=self.wait_subscriber_s)
            self.metrics.started_mono = self.clock()
            log.info("daemon_started", source=self.source.kind, model=str(self.fitted.path),
                     joints=len(self.fitted.skeleton.names),
                     rate_hz=self.config.capture.rate_hz, sensors=list(self.names),
                     smoothing=self.config.smoothing.filter,
                     outputs=[c.key for c in self.outputs.configs],
                     stages=self.stages.kinds)
            for frame in self.source.frames:
                if self.stop_event.is_set():
                    break
                self._housekeeping(frame)
                self._tick(frame)
                if self.max_frames is not None and self.seq >= self.max_frames:
                    self.request_stop("max_frames")
                    break
            else:
                self.stop_reason = self.stop_reason or "source_ended"
        except OutputFailed:
            self.stop_reason = "output_failed"
            raise
        finally:
            self._stop()
        return 0

    def _stop(self) -> None:
        self.notifier.stopping()
        self.source.close()
        reloading = self._reload_thread
        if reloading is not None:  # a reload still running: let it end, drop what it built
            reloading.join(2.0)
            with self._pending_lock:
                late, self._pending = self._pending, None
            if late is not None:
                self._discard(late)
        self._close_stages(self.stages)
        summary = self.metrics.summary()
        self.outputs.close()
        stats = self.outputs.stats()  # after close: what the closing flushed counts
        stats.pop("subscribers", None)  # the live count is for the periodic line
        log.info("daemon_stopped", reason=self.stop_reason or "error", seq=self.seq,
                 **summary, **stats)

    def _discard(self, pending: _Reload) -> None:
        """Close what a reload that is not applied built (outputs, a chain)."""
        if pending.outputs is not None:
            OutputSet.discard(pending.outputs)
        if pending.stages is not None and pending.stages is not self.stages:
            self._close_stages(pending.stages)

    @staticmethod
    def _close_stages(stages: StageChain) -> None:
        try:
            stages.close()
        except Exception:
            log.exception("stage_close_failed")

    # -- between frames --------------------------------------------------------------------------
    def _housekeeping(self, frame: SensorFrame) -> None:
        """What a tick does before its pose: the tick-interval figure, a finished reload, the
        outputs' poll, the ``status`` topic when due; on the wall clock, READY (once a pose is
        out), WATCHDOG, the sd_notify STATUS line and the 10 s stats lines."""
        now = self.clock()
        if self._last_tick is not None:
            period = 1.0 / self.config.capture.rate_hz
            self.metrics.jitter_s.add(abs(now - self._last_tick - period))
        self._last_tick = now
        self._maybe_reload()
        self.outputs.poll()
        due = self._next_status_t
        if due is None or frame.t >= due or frame.t < due - 2 * STATUS_PERIOD_S:
            self._next_status_t = frame.t + STATUS_PERIOD_S
            rows = self.status.rows(frame.t, self.source.links)
            self.outputs.send_status(StatusFrame(frame.t, tuple(rows), self.stages.status()))
        if not self._ready and self.seq > 0:
            self._ready = True
            self.notifier.ready(self._status_text())
            log.info("first_frame_published", t=round(self._last_t or 0.0, 4))
        if self._watchdog_s is not None and now >= self._next_watchdog:
            self.notifier.watchdog()
            self._next_watchdog = now + self._watchdog_s / 2
        if now >= self._next_notify:
            self._next_notify = now + NOTIFY_STATUS_PERIOD_S
            self.notifier.status(self._status_text())
        if now >= self._next_stats:
            self._next_stats = now + STATS_WINDOW_S
            self._log_stats()

    def _status_text(self) -> str:
        m = self.metrics.summary()
        n = sum(1 for lk in self.source.links if lk.connected)
        lat = f", latency p50 {m['latency_p50_ms']:.1f} ms" if m["latency_p50_ms"] else ""
        return (f"{self.source.kind}: {m['pose_hz']:.1f} poses/s, seq {self.seq}, "
                f"{n}/{len(self.config.controllers.slots)} controllers{lat}")

    def _log_stats(self) -> None:
        """The canonical lines every 10 s: one per controller, one for the daemon (STYLE §7)."""
        for lk in self.source.links:
            st = lk.stats
            log.info("controller_stats", slot=lk.slot, state=st.state,
                     reports_per_s=round(st.reports_per_s, 1), reports=st.reports,
                     losses=st.losses, battery=st.battery)
        stats = self.outputs.stats()
        for key in ("sent", "send_refused"):  # totals: in daemon_stopped
            stats.pop(key, None)
        log.info("daemon_stats", seq=self.seq, **self.metrics.summary(), **stats)

    # -- the frame ---------------------------------------------------------------------------------
    def _tick(self, frame: SensorFrame) -> None:
        """One frame: the stages, the model's step, one PoseFrame to every output."""
        jumped = self._time_jumped(frame.t, self._last_t)
        self._last_t = frame.t
        staged = self._stage(frame)
        fitted = self.fitted
        t0 = self.clock()
        try:
            if staged is None:
                raise _StagesFailed
            step = fitted.estimator.step(staged.accel_g, staged.available)
            self._last_quat = step.quat
        except Exception as err:  # one bad frame must not end the stream: hold the last pose
            if not isinstance(err, _StagesFailed):
                self.model_errors += 1
                if self.model_errors == 1 or self.model_errors % LOG_EVERY == 0:
                    log.exception("model_step_failed", count=self.model_errors, error=str(err))
            quat = self._last_quat if self._last_quat is not None else \
                np.tile([1.0, 0.0, 0.0, 0.0], (len(fitted.skeleton.names), 1))
            step = _FailedStep(quat)
        self.metrics.step_s.add(self.clock() - t0)
        if staged is not None:
            unavailable, stage_flags = self.stages.unavailable(staged), self.stages.flags()
        else:
            unavailable, stage_flags = set(self.names), []
        self.outputs.send_pose(PoseFrame(
            seq=self.seq, t=frame.t, t_pub=time.time(), joints_version=fitted.joints_version,
            quat=step.quat, cluster=int(step.cluster),
            blend=None if step.blend is None else tuple((int(c), float(w))
                                                        for c, w in step.blend),
            flags=self._flags((*step.flags, *stage_flags), frame, jumped),
            sensor_names=self.names,
            accel_g=frame.accel_g, fresh=frame.fresh, connected=frame.connected,
            available=np.array([n not in unavailable for n in self.names], dtype=bool),
            ticks_since_fresh=frame.ticks_since_fresh,
            t_arrival=frame.t_newest if self.source.monotonic else None))
        if self.source.monotonic and frame.t_newest is not None:
            self.metrics.latency_s.add(self.clock() - frame.t_newest)
        self.seq += 1
        self.metrics.frames += 1

    def _stage(self, frame: SensorFrame) -> SensorFrame | None:
        """``frame`` through the stages; None (logged) if one raised."""
        try:
            staged = self.stages.process(frame)
        except Exception as err:
            self.stage_errors += 1
            if self.stage_errors == 1 or self.stage_errors % LOG_EVERY == 0:
                log.exception("stage_failed", count=self.stage_errors, error=str(err))
            return None
        if self.source.kind != "replay":
            self._indicate()
        return staged

    def _indicate(self) -> None:
        """What the stages want the remotes to show (the calibration's LEDs and rumble), handed
        to the links: the threads that drive them send it. A link that refuses is logged; the
        stream goes on."""
        shown = self.stages.indications()
        for link in self.source.links:
            if link.slot in shown:
                try:
                    link.indicate(*shown[link.slot])
                except Exception as err:
                    self.stage_errors += 1
                    if self.stage_errors == 1 or self.stage_errors % LOG_EVERY == 0:
                        log.exception("indicate_failed", slot=link.slot, error=str(err))

    def _flags(self, raised: tuple[str, ...], frame: SensorFrame,
               jumped: bool) -> tuple[str, ...]:
        """The model's and the stages' flags that are valid on the wire (each once), plus
        ``stale`` and ``time_jump``."""
        flags: list[str] = []
        for f in raised:
            if f in flags:
                continue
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
        return tuple(flags)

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

    # -- reload ----------------------------------------------------------------------------------
    def _reload_worker(self) -> None:
        """Everything slow or fallible of a reload, off the tick thread: read and check the
        config and model, build and run the new estimator once, apply the outputs' new
        settings (or open new ones). The tick thread then only swaps references
        (:meth:`_apply`)."""
        name_current_thread()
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
            if fitted.sensor_names != self.stages.context.sensor_names:
                result.stages = self._build_stages(config, fitted)
            result.outputs = change = self.outputs.prepare(config.output_configs(), config)
            ran = {c.key: c for c in change.configs}
            publish = ran["publish"].settings if "publish" in ran else old.publish
            result.config = dataclasses.replace(
                config, publish=publish, output=tuple(c for c in change.configs
                                                      if c.key != "publish"))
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
        if pending.error is not None:
            self._discard(pending)
            log.error("reload_failed", error=pending.error, kept=str(self.fitted.path))
            self.notifier.ready(f"reload failed: {pending.error}"[:200])
            return
        try:
            self._apply(pending)
        except Exception as err:  # never end the daemon on a reload: keep what runs
            self._discard(pending)
            log.exception("reload_failed", error=f"{type(err).__name__}: {err}",
                          kept=str(self.fitted.path))
            self.notifier.ready(f"reload failed: {type(err).__name__}: {err}"[:200])

    def _apply(self, pending: _Reload) -> None:
        """Swap in a reload (tick thread, between two frames): the config and a model whose
        estimator is built, the outputs, the stages (or their new settings)."""
        new, fitted, outputs = pending.config, pending.fitted, pending.outputs
        assert new is not None and fitted is not None and outputs is not None
        if new.logging != self.config.logging:
            configure_logging(as_json=new.logging.json, level=new.logging.level)
        self.outputs.apply(outputs, fitted.skeleton)
        if pending.stages is not None:
            old, self.stages = self.stages, pending.stages
            self._close_stages(old)
        else:
            for kind, err in self.stages.reload(new):
                log.error("stage_reload_failed", stage=kind, error=f"{type(err).__name__}: {err}",
                          kept="its previous settings")
        self.fitted = fitted
        self.config = new
        self.metrics.reloads += 1
        log.info("reloaded", model=str(fitted.path), joints_version=fitted.joints_version,
                 smoothing=new.smoothing.filter, outputs=[c.key for c in self.outputs.configs],
                 endpoints=getattr(self.outputs.outputs[0], "endpoints", None)
                 if self.outputs.outputs else None)
        self.notifier.ready(self._status_text())


class _StagesFailed(Exception):
    """The stages raised for this frame (logged by :meth:`Daemon._stage`): hold the pose."""
