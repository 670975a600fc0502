"""One controller in the capture pipeline: its transport, its driver session, its sensors.

:class:`ControllerLink` holds the only I/O of a controller (``transport.read/write``); the
protocol decisions live in a session made by its ``session_factory`` (for a Wii Remote
:meth:`~wiimocapd.wiimote.session.WiimoteSession.for_device`), which speaks the
controller-neutral protocol of :mod:`wiimocapd.controller`. The same link runs under the live
reader thread and under the offline (replay / simulation) driver.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import structlog

from ..controller import (
    AccelSample,
    BatteryStatus,
    ButtonState,
    ControllerSession,
    LinkRecovered,
    LinkStale,
    Notice,
    ReconnectNeeded,
    SensorPresence,
    SessionEvent,
    SessionFactory,
    Streaming,
)
from ..errors import TransportError
from ..transports.base import TimedReport, Transport
from .snapshot import SnapshotBuffer

TransportOpener = Callable[[], Transport]


@dataclass
class LinkStats:
    """Per-controller counters for the ``status`` topic and the periodic log line."""

    reports: int = 0
    connects: int = 0
    losses: int = 0
    last_report_t: float | None = None
    max_gap_s: float = 0.0
    battery: float | None = None
    battery_low: bool = False
    extension: str = "none"
    state: str = "disconnected"
    window_reports: int = 0
    window_t0: float | None = None
    reports_per_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def recent_rate(self) -> float:
        """Reports per second over the last full 1 s window, or over the reports so far
        before the first window has closed (0 with fewer than two)."""
        if self.reports_per_s or self.window_t0 is None or self.last_report_t is None:
            return self.reports_per_s
        span = self.last_report_t - self.window_t0
        return (self.window_reports - 1) / span if span > 0 else 0.0


class ControllerLink:
    """Drives one controller: feeds its reports to a session and its samples to the buffer.

    Parameters
    ----------
    slot : int
        Player slot 0..3 (sets the LED).
    buffer : SnapshotBuffer
        Where calibrated samples go.
    sensors : mapping of str to int or None
        Frame index of each of the controller's sensors by the session's name for it (a Wii
        Remote's ``"remote"`` and ``"nunchuk"``); None or absent: not in the frame.
    session_factory : callable
        ``factory(slot, transport.info, **session_kwargs)`` -> the controller's session.
    opener : callable, optional
        Returns a fresh transport (reconnect path); raises TransportError when unavailable.
    transport : Transport, optional
        An already open transport.
    on_report : callable, optional
        Called with every input report (``record`` writes them to a file).
    """

    def __init__(self, slot: int, buffer: SnapshotBuffer, *,
                 sensors: Mapping[str, int | None], session_factory: SessionFactory,
                 opener: TransportOpener | None = None, transport: Transport | None = None,
                 on_report: Callable[[int, TimedReport], None] | None = None,
                 session_kwargs: dict[str, Any] | None = None, log: Any = None) -> None:
        self.slot = slot
        self.buffer = buffer
        self.sensors = dict(sensors)
        self.session_factory = session_factory
        self.opener = opener
        self.transport = transport
        self.on_report = on_report
        self.session_kwargs = dict(session_kwargs or {})
        self.session: ControllerSession | None = None
        self.stats = LinkStats()
        self.serial = transport.info.serial if transport is not None else ""
        self.log = (log or structlog.get_logger("wiimocapd.capture")).bind(slot=slot)
        self.last_attempt_t: float | None = None
        #: (leds, rumble) the tick thread wants shown (calibration guidance); applied by the
        #: thread that drives the session, on its next poll
        self.wanted_indication: tuple[int | None, bool] = (None, False)
        self._shown_indication: tuple[int | None, bool] = (None, False)

    # -- lifecycle ---------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self.transport is not None and self.session is not None

    def start(self, t: float) -> None:
        """Begin the bring-up on the current transport at time ``t``."""
        if self.transport is None:
            raise TransportError(f"slot {self.slot}: no transport")
        info = self.transport.info
        self.serial = info.serial or self.serial
        self.session = self.session_factory(self.slot, info, **self.session_kwargs)
        self.session.start(t)
        self.stats.connects += 1
        self.stats.state = "bringup"
        self.stats.last_report_t = None
        self.stats.extra["driver"] = info.driver or "unknown"
        self._shown_indication = (None, False)  # a fresh session shows the slot, no rumble
        self.log.info("wiimote_connected", serial=self.serial, name=info.name, path=info.path,
                      driver=info.driver or "unknown")
        self.flush()

    def try_reconnect(self, t: float, interval_s: float = 1.0) -> bool:
        """Reopen the transport at most every ``interval_s``; True when it is back."""
        if self.opener is None:
            return False
        if self.last_attempt_t is not None and t - self.last_attempt_t < interval_s:
            return False
        self.last_attempt_t = t
        try:
            self.transport = self.opener()
        except TransportError:
            return False
        self.start(t)
        return True

    def lose(self, t: float, reason: str) -> None:
        """Drop the transport: sensors flagged, held values kept, reconnect path armed."""
        if self.transport is not None:
            try:
                self.transport.close()
            except Exception:  # closing a dead device must never take the pipeline down
                pass
        self.transport = None
        self.session = None
        self.stats.losses += 1
        self.stats.state = "disconnected"
        self.last_attempt_t = t
        self._set_all(False)
        self.log.warning("wiimote_lost", serial=self.serial, reason=reason)

    # -- data path ---------------------------------------------------------------------------
    def handle(self, report: TimedReport) -> None:
        """Feed one input report that arrived at ``report.t``."""
        if self.session is None:
            return
        if self.on_report is not None:
            self.on_report(self.slot, report)
        st = self.stats
        if st.last_report_t is not None:
            st.max_gap_s = max(st.max_gap_s, report.t - st.last_report_t)
        st.last_report_t = report.t
        st.reports += 1
        st.window_reports += 1
        if st.window_t0 is None:
            st.window_t0 = report.t
        elif report.t - st.window_t0 >= 1.0:
            st.reports_per_s = st.window_reports / (report.t - st.window_t0)
            st.window_reports, st.window_t0 = 0, report.t
        self._dispatch(self.session.receive(report.data, report.t))
        self.flush()

    def poll(self, t: float) -> None:
        """Run the session's timers (retries, status requests, watchdog)."""
        if self.session is None:
            return
        events = self.session.poll(t)
        if events:
            self._dispatch(events, t)
        if self.wanted_indication != self._shown_indication:
            self._apply_indication()
        self.flush()

    def indicate(self, leds: int | None, rumble: bool) -> None:
        """Ask for LEDs (None: the slot's) and rumble; any thread, applied on the next poll."""
        self.wanted_indication = (leds, bool(rumble))

    def _apply_indication(self) -> None:
        wanted = self.wanted_indication
        set_indicator = getattr(self.session, "set_indicator", None)
        if wanted != self._shown_indication and set_indicator is not None:
            set_indicator(*wanted)
            self._shown_indication = wanted

    def flush(self) -> None:
        """Write what the session wants sent; a failed write means the device is gone."""
        if self.session is None or self.transport is None:
            return
        for data in self.session.outgoing():
            try:
                self.transport.write(data)
            except TransportError as err:
                self.lose(self.stats.last_report_t or 0.0, f"write failed: {err}")
                return

    def step(self, now: Callable[[], float], timeout_s: float = 0.05,
             scan_interval_s: float = 1.0) -> None:
        """One iteration of the live reader loop: read, decode, run timers."""
        if self.transport is None:
            if not self.try_reconnect(now(), scan_interval_s):
                # nothing to read: wait a little so the loop does not spin
                time.sleep(min(timeout_s, 0.05))
            return
        try:
            report = self.transport.read(timeout_s)
        except TransportError as err:
            self.lose(now(), f"read failed: {err}")
            return
        if report is not None:
            self.handle(report)
        self.poll(now())

    # -- events --------------------------------------------------------------------------------
    def _set_connected(self, *, remote: bool | None = None, nunchuk: bool | None = None) -> None:
        if remote is not None:
            self._set_sensor("remote", remote)
        if nunchuk is not None:
            self._set_sensor("nunchuk", nunchuk)

    def _set_sensor(self, sensor: str, connected: bool) -> None:
        idx = self.sensors.get(sensor)
        if idx is not None:
            self.buffer.set_connected(idx, connected)

    def _set_all(self, connected: bool) -> None:
        for name in self.sensors:
            self._set_sensor(name, connected)

    def _dispatch(self, events: list[SessionEvent], t: float | None = None) -> None:
        for ev in events:
            match ev:
                case AccelSample():
                    idx = self.sensors.get(ev.sensor)
                    if idx is not None:
                        self.buffer.add(idx, ev.t, ev.accel_g)
                case SensorPresence():
                    self.stats.extension = ev.detail
                    if not ev.present:
                        self._set_sensor(ev.sensor, False)
                    self.log.info("extension_changed", extension=ev.detail)
                case ButtonState():
                    idx = self.sensors.get(ev.sensor)
                    if idx is not None:
                        self.buffer.set_buttons(idx, ev.mask)
                case BatteryStatus():
                    self.stats.battery, self.stats.battery_low = ev.fraction, ev.low
                case Streaming():
                    self.stats.state = "streaming"
                    self.log.info("mode_set", mode=f"0x{int(ev.mode):02x}")
                case LinkStale():
                    self.stats.state = "stale"
                    self._set_all(False)
                    self.log.warning("link_stale", gap_ms=round(ev.gap_s * 1000))
                case LinkRecovered():
                    self.stats.state = "streaming"
                    self.log.info("link_recovered")
                case ReconnectNeeded():
                    self.lose(ev.t, f"no report for {ev.gap_s:.1f} s")
                    return
                case Notice():
                    getattr(self.log, ev.level)(ev.event, **ev.fields())
