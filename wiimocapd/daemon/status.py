"""The ``status`` topic's rows: per slot, the link's life cycle and health over a window."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import structlog

from ..capture.link import ControllerLink
from ..config import SlotConfig
from ..publish import wire

log = structlog.get_logger("wiimocapd.daemon")

#: The Wii Remote's continuous report rate on a PC (no sniff mode, PROTOCOL §0.5); ``dropped`` on
#: the status topic is estimated against it (no sequence numbers in the reports).
NOMINAL_REPORT_HZ = 100.0
#: The window of the status rows' rates, and the period of the ``controller_stats`` lines.
STATS_WINDOW_S = 10.0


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
