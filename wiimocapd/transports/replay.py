"""Replays recorded input reports of one device as a Transport (writes go nowhere).

Pacing is kept apart from file parsing (python-can's ``MessageSync`` beside its readers): a
``ReplayTransport`` takes any iterable of reports and an optional Clock.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from wiimocapd.errors import EndOfRecording, TransportError
from wiimocapd.transports.base import Clock, DeviceInfo, TimedReport
from wiimocapd.transports.recording import Recording


class ReplayTransport:
    """Yields one device's recorded input reports, as fast as possible or paced by a Clock.

    Recording time ``e.t`` maps to ``e.t + t0_offset`` on the output timeline. Without a clock,
    ``read`` returns the next report at once with that time. With a clock, report ``e`` is due at
    clock time ``origin + e.t + t0_offset`` (``origin`` defaults to ``clock.now()`` at
    construction); ``read`` sleeps until then or returns None if that is beyond ``timeout_s``, and
    the returned ``t`` is the due time. After the last report, ``read`` raises EndOfRecording.
    Dumps hold input only, so writes are kept in ``written`` and otherwise dropped.
    """

    def __init__(
        self,
        events: Iterable[TimedReport],
        info: DeviceInfo,
        clock: Clock | None = None,
        t0_offset: float = 0.0,
        *,
        origin: float | None = None,
    ) -> None:
        self.info = info
        self.clock = clock
        self.t0_offset = float(t0_offset)
        self.origin = (clock.now() if clock is not None else 0.0) if origin is None else origin
        self.written: list[bytes] = []
        self.n_read = 0
        self._events: Iterator[TimedReport] = iter(events)
        self._next: TimedReport | None = None
        self._closed = False

    def _peek(self) -> TimedReport:
        """The next recorded report, or EndOfRecording."""
        if self._next is None:
            try:
                self._next = next(self._events)
            except StopIteration:
                raise EndOfRecording(f"{self.info.path or 'replay'}: end of recording") from None
        return self._next

    def _take(self, t: float) -> TimedReport:
        """Consume the peeked report, stamped with ``t``."""
        report = self._next
        assert report is not None
        if t != report.t or type(report.data) is not bytes:
            report = TimedReport(t, bytes(report.data))
        self._next = None
        self.n_read += 1
        return report

    def read(self, timeout_s: float) -> TimedReport | None:
        """Next recorded report; None if (paced) it is not due within ``timeout_s``."""
        if self._closed:
            raise TransportError(f"{self.info.path or 'replay'}: transport is closed")
        event = self._peek()
        t_rec = event.t + self.t0_offset
        if self.clock is None:
            return self._take(t_rec)
        due = self.origin + t_rec
        now = self.clock.now()
        if due > now:
            wait_s = due - now
            if wait_s > timeout_s:
                self._sleep(max(0.0, timeout_s))
                return None
            self._sleep(wait_s, until=due)
        return self._take(due)

    def _sleep(self, seconds: float, until: float | None = None) -> None:
        """Sleep on the clock; a VirtualClock lands exactly on ``until`` (no float drift)."""
        assert self.clock is not None
        advance_to = getattr(self.clock, "advance_to", None)
        if until is not None and callable(advance_to):
            advance_to(until)
        else:
            self.clock.sleep(seconds)

    def write(self, data: bytes) -> None:
        """Accept an output report: recorded in ``written``, never answered (dumps hold input)."""
        if self._closed:
            raise TransportError(f"{self.info.path or 'replay'}: transport is closed")
        self.written.append(bytes(data))

    def close(self) -> None:
        """Stop replaying; later reads and writes raise TransportError."""
        self._closed = True


def replay_transports(
    recording: Recording, clock: Clock | None = None, t0_offset: float = 0.0
) -> list[ReplayTransport]:
    """One ReplayTransport per recorded device, in device order, sharing one time origin.
    Reports are read from the recording as the replay goes (no copy of the file's events)."""
    origin = clock.now() if clock is not None else 0.0
    transports = []
    for dev in recording.devices:
        events = (TimedReport(t, data) for t, data in recording.reports_of(dev.index))
        transports.append(ReplayTransport(events, dev.info, clock, t0_offset, origin=origin))
    return transports
