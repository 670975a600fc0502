"""Drivers that turn controller links into a 60 Hz stream of :class:`SensorFrame`.

Two drivers share the links, sessions and snapshot buffer:

* :func:`run_timeline` processes every controller's reports in arrival-time order and takes a
  snapshot at each tick of the recording's own clock. It runs replays (as fast as possible or
  paced by a clock) and simulated controllers on virtual clocks, deterministically.
* :class:`LiveCapture` runs one reader thread per controller against real time and a tick loop
  on the monotonic clock (the daemon and ``capture`` without ``--replay``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import EndOfRecording, TransportError
from ..transports.base import Clock, MonotonicClock, TimedReport
from .link import ControllerLink
from .snapshot import SensorFrame, SnapshotBuffer

DEFAULT_RATE_HZ = 60.0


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
                 scan_interval_s: float = 1.0) -> Iterator[SensorFrame]:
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
        if t_end is None and all(finished[i] or links[i].opener is None and
                                 links[i].transport is None for i in range(n)):
            return


class LiveCapture:
    """Reader threads (one per controller) plus a tick loop on a real clock.

    The tick loop runs in the caller's thread: :meth:`frames` yields each frame as soon as
    it is taken, so the consumer (model worker, ``capture --jsonl``) sees it without a queue.
    """

    def __init__(self, links: Sequence[ControllerLink], buffer: SnapshotBuffer, *,
                 rate_hz: float = DEFAULT_RATE_HZ, clock: Clock | None = None,
                 read_timeout_s: float = 0.05, scan_interval_s: float = 1.0) -> None:
        self.links = list(links)
        self.buffer = buffer
        self.rate_hz = rate_hz
        self.clock = clock or MonotonicClock()
        self.read_timeout_s = read_timeout_s
        self.scan_interval_s = scan_interval_s
        self.stop_event = threading.Event()
        self.threads: list[threading.Thread] = []
        self.errors: list[BaseException] = []
        self.tick_lateness_s: list[float] = []

    def _reader(self, link: ControllerLink) -> None:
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
                if len(self.tick_lateness_s) > 100_000:
                    del self.tick_lateness_s[:50_000]
                if on_tick is not None:
                    on_tick(woke)
                yield self.buffer.take(woke)
        finally:
            if self.errors:
                raise self.errors[0]
