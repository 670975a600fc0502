"""Drivers that turn controller links into a 60 Hz stream of :class:`SensorFrame`.

Two drivers share the links, sessions and snapshot buffer:

* :func:`run_timeline` processes every controller's reports in arrival-time order and takes a
  snapshot at each tick of the recording's own clock. It runs replays (as fast as possible or
  paced by a clock) and simulated controllers on virtual clocks, deterministically.
* :class:`LiveCapture` runs one reader thread per controller against real time and a tick loop
  on the monotonic clock (the daemon and ``capture`` without ``--replay``).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import structlog

from ..errors import EndOfRecording, TransportError
from ..osthread import name_current_thread
from ..transports.base import Clock, MonotonicClock, TimedReport
from .link import ControllerLink
from .snapshot import SensorFrame, SnapshotBuffer

DEFAULT_RATE_HZ = 60.0
log = structlog.get_logger("wiimocapd.capture")


@dataclass(frozen=True)
class SlotSensors:
    """Which frame positions a controller slot feeds."""

    slot: int
    remote: int | None
    nunchuk: int | None


def run_timeline(links: Sequence[ControllerLink], buffer: SnapshotBuffer, *,
                 rate_hz: float = DEFAULT_RATE_HZ, t_begin: float = 0.0,
                 t_end: float | None = None, device_clocks: Sequence[Clock | None] | None = None,
                 pace: Clock | None = None, speed: float = 1.0,
                 scan_interval_s: float = 1.0, max_gap_s: float | None = None
                 ) -> Iterator[SensorFrame]:
    """Yield one frame per ``1/rate_hz`` of timeline time from ``t_begin``.

    Links that hold a transport (replay or simulated) start their session at ``t_begin``; a link
    without one (absent controller) yields flagged sensors until its opener succeeds. Reports are
    handled strictly in arrival order across controllers, and every
    report that arrived at or before a tick is in that tick's snapshot. The stream ends at
    ``t_end``, or when every replayed controller has reached the end of its recording.

    Parameters
    ----------
    device_clocks : sequence of Clock or None
        The clock of each link's transport when it runs on virtual time (simulated devices):
        reads then wait at most until the next tick. None for replays, whose reads return the
        next recorded report at once.
    pace : Clock, optional
        Sleep on this clock so ticks come out at ``speed`` times real time; None = as fast as
        possible.
    max_gap_s : float, optional
        Replays: when no controller has a report for longer than this, the timeline jumps to
        the tick before the next report (logged; the frames' ``t`` shows the jump), so a
        recording's work is bounded by its reports (a corrupt timestamp 11 days on would
        otherwise be 57 million frames). None: never.
    """
    n = len(links)
    clocks: list[Clock | None] = list(device_clocks) if device_clocks is not None else [None] * n
    pending: list[TimedReport | None] = [None] * n
    drained_until = [-np.inf] * n
    finished = [False] * n
    period = 1.0 / rate_hz
    for link in links:
        if link.transport is not None:  # an absent controller joins through its opener
            link.start(t_begin)
    wall0 = pace.now() if pace is not None else 0.0
    k = 0
    while True:
        k += 1
        tick = t_begin + k * period
        if t_end is not None and tick > t_end + 1e-9:
            return
        if pace is not None:
            pace.sleep(wall0 + (tick - t_begin) / speed - pace.now())
        while True:
            best = -1
            for i, link in enumerate(links):
                if finished[i] or link.transport is None:
                    continue
                if pending[i] is None and drained_until[i] < tick:
                    clock = clocks[i]
                    timeout = 0.0 if clock is None else max(0.0, tick - clock.now())
                    try:
                        pending[i] = link.transport.read(timeout)
                    except EndOfRecording:
                        finished[i] = True
                        continue
                    except TransportError as err:
                        link.lose(tick, f"read failed: {err}")
                        continue
                    if pending[i] is None:
                        drained_until[i] = tick
                        continue
                r, held = pending[i], pending[best] if best >= 0 else None
                if r is not None and r.t <= tick and (held is None or r.t < held.t):
                    best = i
            if best < 0:
                break
            report = pending[best]
            pending[best] = None
            assert report is not None
            links[best].poll(report.t)
            links[best].handle(report)
        skip_to = None
        if max_gap_s is not None:
            ahead = [r.t for i, r in enumerate(pending) if r is not None and not finished[i]]
            if ahead and all(r is not None or finished[i] or links[i].transport is None
                             for i, r in enumerate(pending)) and min(ahead) - tick > max_gap_s:
                skip_to = math.ceil((min(ahead) - t_begin) / period - 1e-9) - 1
        for clock in clocks:
            # a virtual device clock is only moved by reads: keep a disconnected device in step
            # with the timeline, so it comes back (reconnect) at the right time
            advance_to = getattr(clock, "advance_to", None)
            if callable(advance_to):
                advance_to(tick)
        for i, link in enumerate(links):
            if link.transport is None and not finished[i]:
                if link.try_reconnect(tick, scan_interval_s):
                    pending[i], drained_until[i] = None, -np.inf
            else:
                link.poll(tick)
        yield buffer.take(tick)
        if skip_to is not None and skip_to > k:
            log.info("replay_gap_skipped", from_t=round(tick, 6),
                     to_t=round(t_begin + (skip_to + 1) * period, 6),
                     gap_s=round((skip_to - k) * period, 3))
            wall0 -= (skip_to - k) * period / speed
            k = skip_to
        if t_end is None and all(finished[i] or links[i].opener is None and
                                 links[i].transport is None for i in range(n)):
            return


class LiveCapture:
    """Reader threads (one per controller) plus a tick loop on a real clock.

    The tick loop runs in the caller's thread: :meth:`frames` yields each frame as soon as
    it is taken, so the consumer (model worker, ``capture --jsonl``) sees it without a queue.
    A tick more than one period late (the process was paused: SIGSTOP, a VM or laptop
    suspend, a long GC) is taken once, at once, and the ticks it missed are skipped: the
    stream resumes on the current tick instead of catching up in a burst; ``skipped_ticks``
    counts them and the frame's ``t`` shows the jump. ``tick_lateness_s`` keeps the lateness of
    the last ``lateness_window`` ticks.
    """

    def __init__(self, links: Sequence[ControllerLink], buffer: SnapshotBuffer, *,
                 rate_hz: float = DEFAULT_RATE_HZ, clock: Clock | None = None,
                 read_timeout_s: float = 0.05, scan_interval_s: float = 1.0,
                 lateness_window: int = 3600) -> None:
        self.links = list(links)
        self.buffer = buffer
        self.rate_hz = rate_hz
        self.clock = clock or MonotonicClock()
        self.read_timeout_s = read_timeout_s
        self.scan_interval_s = scan_interval_s
        self.stop_event = threading.Event()
        self.threads: list[threading.Thread] = []
        self.errors: list[BaseException] = []
        self.tick_lateness_s: deque[float] = deque(maxlen=lateness_window)
        self.skipped_ticks = 0

    def _reader(self, link: ControllerLink) -> None:
        name_current_thread()
        try:
            while not self.stop_event.is_set():
                link.step(self.clock.now, self.read_timeout_s, self.scan_interval_s)
        except BaseException as err:  # kept for the owner, like python-can's Notifier
            link.log.exception("reader_crashed")
            self.errors.append(err)
            self.stop_event.set()

    def start(self) -> None:
        """Start the bring-up of every connected link and its reader thread."""
        now = self.clock.now()
        for link in self.links:
            if link.transport is not None:
                link.start(now)
            th = threading.Thread(target=self._reader, args=(link,), daemon=True,
                                  name=f"wiimote-{link.slot}")
            self.threads.append(th)
            th.start()

    def stop(self) -> None:
        """Stop the readers and wait for them (each wakes within its read timeout)."""
        self.stop_event.set()
        for th in self.threads:
            th.join(timeout=2.0)
        for link in self.links:
            if link.transport is not None:
                try:
                    link.transport.close()
                except Exception:
                    pass

    def frames(self, duration_s: float | None = None,
               on_tick: Callable[[float], None] | None = None) -> Iterator[SensorFrame]:
        """Yield frames at ``rate_hz`` until stopped or ``duration_s`` has passed."""
        if not self.threads:
            self.start()
        period = 1.0 / self.rate_hz
        t0 = self.clock.now()
        k = 0
        try:
            while not self.stop_event.is_set():
                k += 1
                due = t0 + k * period
                if duration_s is not None and due - t0 > duration_s + 1e-9:
                    return
                self.clock.sleep(due - self.clock.now())
                woke = self.clock.now()
                self.tick_lateness_s.append(woke - due)
                if woke - due > period:  # paused: this tick is the current one, skip the rest
                    now_k = math.floor((woke - t0) / period)
                    if t0 + (now_k + 1) * period - woke < period / 2:
                        now_k += 1  # and keep the next tick at least half a period away
                    self.skipped_ticks += now_k - k
                    k = now_k
                if on_tick is not None:
                    on_tick(woke)
                yield self.buffer.take(woke)
        finally:
            if self.errors:
                raise self.errors[0]
