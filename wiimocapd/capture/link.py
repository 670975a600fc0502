"""One controller in the capture pipeline: its transport, its driver session, its two sensors.

:class:`ControllerLink` holds the only I/O of a controller (``transport.read/write``); the
protocol decisions live in :class:`~wiimocapd.wiimote.session.WiimoteSession`. The same link runs
under the live reader thread and under the offline (replay / simulation) driver.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import structlog

from ..errors import TransportError
from ..transports.base import TimedReport, Transport
from ..wiimote import session as ses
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
    remote_sensor, nunchuk_sensor : int or None
        Frame index of this controller's Wii Remote and Nunchuk sensors (None: not used).
    opener : callable, optional
        Returns a fresh transport (reconnect path); raises TransportError when unavailable.
    transport : Transport, optional
        An already open transport.
    on_report : callable, optional
        Called with every input report (``record`` writes them to a file).
    """

    def __init__(self, slot: int, buffer: SnapshotBuffer, *, remote_sensor: int | None,
                 nunchuk_sensor: int | None, opener: TransportOpener | None = None,
                 transport: Transport | None = None,
                 on_report: Callable[[int, TimedReport], None] | None = None,
                 session_kwargs: dict[str, Any] | None = None, log: Any = None) -> None:
        self.slot = slot
        self.buffer = buffer
        self.remote_sensor = remote_sensor
        self.nunchuk_sensor = nunchuk_sensor
        self.opener = opener
        self.transport = transport
        self.on_report = on_report
        self.session_kwargs = dict(session_kwargs or {})
        self.session: ses.WiimoteSession | None = None
        self.stats = LinkStats()
        self.serial = transport.info.serial if transport is not None else ""
        self.log = (log or structlog.get_logger("wiimocapd.capture")).bind(slot=slot)
        self.last_attempt_t: float | None = None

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
        self.session = ses.WiimoteSession(self.slot, product_id=info.product_id, name=info.name,
                                          **self.session_kwargs)
        self.session.start(t)
        self.stats.connects += 1
        self.stats.state = "bringup"
        self.stats.last_report_t = None
        self.log.info("wiimote_connected", serial=self.serial, name=info.name, path=info.path)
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
        self._set_connected(remote=False, nunchuk=False)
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
        self._dispatch(self.session.poll(t), t)
        self.flush()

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
        if remote is not None and self.remote_sensor is not None:
            self.buffer.set_connected(self.remote_sensor, remote)
        if nunchuk is not None and self.nunchuk_sensor is not None:
            self.buffer.set_connected(self.nunchuk_sensor, nunchuk)

    def _dispatch(self, events: list[Any], t: float | None = None) -> None:
        for ev in events:
            if isinstance(ev, ses.AccelSample):
                idx = self.remote_sensor if ev.sensor == "remote" else self.nunchuk_sensor
                if idx is not None:
                    self.buffer.add(idx, ev.t, ev.accel_g)
            elif isinstance(ev, ses.ExtensionChanged):
                kind = getattr(ev.kind, "name", str(ev.kind)).lower()
                self.stats.extension = kind
                if kind != "nunchuk":
                    self._set_connected(nunchuk=False)
                self.log.info("extension_changed", extension=kind)
            elif isinstance(ev, ses.BatteryStatus):
                self.stats.battery, self.stats.battery_low = ev.fraction, ev.low
            elif isinstance(ev, ses.Streaming):
                self.stats.state = "streaming"
                self.log.info("mode_set", mode=f"0x{int(ev.mode):02x}")
            elif isinstance(ev, ses.LinkStale):
                self.stats.state = "stale"
                self._set_connected(remote=False, nunchuk=False)
                self.log.warning("link_stale", gap_ms=round(ev.gap_s * 1000))
            elif isinstance(ev, ses.LinkRecovered):
                self.stats.state = "streaming"
                self.log.info("link_recovered")
            elif isinstance(ev, ses.ReconnectNeeded):
                self.lose(ev.t, f"no report for {ev.gap_s:.1f} s")
                return
            elif isinstance(ev, ses.CalibrationRead):
                self.log.info("calibration_read", which=str(ev.which))
            elif isinstance(ev, ses.ReplyError):
                self.log.debug("reply_error", address=f"0x{ev.address:06x}", code=ev.error_code)
