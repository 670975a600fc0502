"""Sans-I/O driver for one Wii Remote (+ Nunchuk): bytes and arrival times in, events and bytes out.

``WiimoteSession`` owns every protocol quirk of PROTOCOL.md §0, §1.9 and §1.11: the byte-exact
bring-up, one memory request in flight, reply matching, timeouts and retries, the mode re-send
after every status report, extension hot-plug, periodic status and the report-gap watchdog.
It never touches a device or a clock: the owner feeds ``receive(data, t)`` / ``poll(t)`` and
writes whatever ``outgoing()`` returns, in order.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Literal, TypeAlias

from wiimocapd.errors import (
    CalibrationError,
    OversizedReportError,
    ReportError,
    ShortReportError,
    UnknownReportError,
)
from wiimocapd.wiimote import commands
from wiimocapd.wiimote.calibration import (
    DEFAULT_NUNCHUK,
    AccelCalibration,
    choose_wiimote_calibration,
    is_blank,
    parse_nunchuk_calibration,
    parse_wiimote_calibration,
)
from wiimocapd.wiimote.extension import (
    ExtensionKind,
    NunchukState,
    decode_nunchuk,
    identify_extension,
)
from wiimocapd.wiimote.reports import (
    ACCEL_REPORT_TYPES,
    EXTENSION_REPORT_TYPES,
    AckReport,
    Buttons,
    InputReport,
    ReadDataReport,
    ReportId,
    StatusReport,
    parse_input,
)

__all__ = [
    "AccelSample",
    "BatteryStatus",
    "CalibrationRead",
    "ExtensionChanged",
    "LinkRecovered",
    "LinkStale",
    "ReconnectNeeded",
    "ReplyError",
    "SessionEvent",
    "SessionState",
    "SessionStats",
    "Streaming",
    "WiimoteSession",
    "is_wii_remote",
]

PRODUCT_RVL_CNT_01 = 0x0306  # Wii Remote (Gen 1 / early RVL-036) [XD]
PRODUCT_RVL_CNT_01_TR = 0x0330  # Wii Remote Plus, shared with the Wii U Pro Controller [XD, K]
NAME_TR = "RVL-CNT-01-TR"
NAME_UC_SUFFIX = "-UC"  # Wii U Pro Controller "Nintendo RVL-CNT-01-UC" [K wiimote_init_set_type]
NAME_BALANCE_BOARD = "RVL-WBC-01"  # also product 0x0306 [K]

# Dolphin error codes for 0x21 (low nibble) and 0x22 [DK]
ERROR_BUSY = 4
ERROR_REASONS = {4: "busy", 6: "invalid_space", 7: "nack", 8: "invalid_address"}

BUSY_RETRY_DELAY_S = 0.05  # give the remote's running read time to finish before re-sending [DK]
NOT_READY_RETRY_DELAY_S = 0.1  # extension registers still 0xFF: wait, re-read [WU nunchuk.c]
NOT_READY_RETRIES = 3
MODE_WITH_NUNCHUK = ReportId.CORE_ACCEL_EXT16  # kernel DRM_KAE for accel + extension [K]
MODE_WITHOUT_NUNCHUK = ReportId.CORE_ACCEL
RESET_MODE = ReportId.CORE  # Dolphin ResetDataReporting: non-continuous 0x30 [PROTOCOL §1.11]
NUNCHUK_DATA_SIZE = 6


def is_wii_remote(product_id: int, name: str) -> bool:
    """True for a Wii Remote or Wii Remote Plus; False for the Wii U Pro and the Balance Board.

    0x0330 is shared by the -TR remote and the -UC Pro Controller, so the name decides, as the
    kernel and Cemu do [K wiimote_init_set_type, CE]; an unrecognised 0x0330 name is a remote [K].
    """
    if NAME_BALANCE_BOARD in name:
        return False
    if product_id == PRODUCT_RVL_CNT_01:
        return True
    if product_id == PRODUCT_RVL_CNT_01_TR:
        return NAME_TR in name or not name.rstrip().endswith(NAME_UC_SUFFIX)
    return False


class SessionState(Enum):
    """Where the bring-up (or an extension hot-plug) stands."""

    IDLE = "idle"  # constructed, start() not called yet
    RESETTING = "resetting"  # 0x12 reset, LEDs and 0x15 sent; waiting for the 0x20
    READING_CALIBRATION = "reading_calibration"  # EEPROM 0x16 (then backup 0x20)
    INIT_EXTENSION = "init_extension"  # 0x55 -> 0xA400F0, 0x00 -> 0xA400FB
    READING_EXTENSION_ID = "reading_extension_id"  # 6 bytes at 0xA400FA
    READING_EXTENSION_CALIBRATION = "reading_extension_calibration"  # 16 bytes at 0xA40020
    STREAMING = "streaming"  # continuous 0x31 / 0x35


EXTENSION_STATES = frozenset(
    {
        SessionState.INIT_EXTENSION,
        SessionState.READING_EXTENSION_ID,
        SessionState.READING_EXTENSION_CALIBRATION,
    }
)


# ---------------------------------------------------------------------------------------------
# events


@dataclass(frozen=True)
class AccelSample:
    """One calibrated accelerometer reading, timestamped with the report's arrival time."""

    t: float
    sensor: Literal["remote", "nunchuk"]
    raw: tuple[int, int, int]
    accel_g: tuple[float, float, float]


@dataclass(frozen=True)
class CalibrationRead:
    """The calibration now in use for a sensor (``source`` says if it is measured or default)."""

    which: Literal["remote", "nunchuk"]
    calibration: AccelCalibration


@dataclass(frozen=True)
class ExtensionChanged:
    """The extension kind changed (plugged, unplugged, identified, or MotionPlus pass-through)."""

    kind: ExtensionKind


@dataclass(frozen=True)
class BatteryStatus:
    """Battery from a 0x20 report (raw 0..255, fraction = raw/255 [K], low flag)."""

    raw: int
    fraction: float
    low: bool


@dataclass(frozen=True)
class LinkStale:
    """No input report for more than ``stale_after_s`` while streaming (sent once per gap)."""

    t: float
    gap_s: float


@dataclass(frozen=True)
class LinkRecovered:
    """A report arrived after a LinkStale; ``gap_s`` is how long the silence lasted."""

    t: float
    gap_s: float


@dataclass(frozen=True)
class ReconnectNeeded:
    """No report for more than ``reconnect_after_s``: reopen the transport and start again."""

    t: float
    gap_s: float


@dataclass(frozen=True)
class ReplyError:
    """A memory request failed (error code from 0x21/0x22, or None after the last timeout)."""

    address: int
    error_code: int | None
    reason: str


@dataclass(frozen=True)
class Streaming:
    """Continuous reporting was (re)configured with this mode (0x31 or 0x35)."""

    mode: int


SessionEvent: TypeAlias = (
    AccelSample
    | CalibrationRead
    | ExtensionChanged
    | BatteryStatus
    | LinkStale
    | LinkRecovered
    | ReconnectNeeded
    | ReplyError
    | Streaming
)


@dataclass
class SessionStats:
    """Counters for the canonical stats log line: reports by id and unusable ones by reason."""

    reports_by_id: Counter[int] = field(default_factory=Counter)
    # short, oversized, unknown_id, malformed, error_code, unmatched, bad_calibration
    unusable: Counter[str] = field(default_factory=Counter)
    timeouts: int = 0
    retries: int = 0


# ---------------------------------------------------------------------------------------------
# memory requests


class _Purpose(Enum):
    CALIBRATION = "calibration"
    CALIBRATION_BACKUP = "calibration_backup"
    EXT_INIT1 = "ext_init1"
    EXT_INIT2 = "ext_init2"
    EXT_ID = "ext_id"
    EXT_CALIBRATION = "ext_calibration"


_EXTENSION_PURPOSES = frozenset(
    {_Purpose.EXT_INIT1, _Purpose.EXT_INIT2, _Purpose.EXT_ID, _Purpose.EXT_CALIBRATION}
)


@dataclass
class _MemRequest:
    """One 0x16 write or 0x17 read, re-encoded on every send so the rumble bit stays current."""

    purpose: _Purpose
    address: int
    size: int = 0  # read size; 0 for a write
    data: bytes = b""  # write payload
    not_before: float = float("-inf")
    sent_at: float = 0.0
    sends: int = 0
    received: bytearray = field(default_factory=bytearray)
    abandoned: bool = False  # its sequence was aborted; swallow the reply, keep the slot busy

    @property
    def is_write(self) -> bool:
        return self.size == 0

    @property
    def next_address_low16(self) -> int:
        # reads > 16 bytes arrive in chunks, each with the address +16 [XP, DC]
        return (self.address + len(self.received)) & 0xFFFF

    def encode(self, rumble: bool) -> bytes:
        if self.is_write:
            return commands.write_memory(self.address, self.data, rumble=rumble)
        return commands.read_memory(self.address, self.size, rumble=rumble)


# ---------------------------------------------------------------------------------------------


class WiimoteSession:
    """Per-controller protocol state machine; pure, deterministic, driven by the caller's clock."""

    def __init__(
        self,
        slot: int,
        *,
        product_id: int = PRODUCT_RVL_CNT_01,
        name: str = "Nintendo RVL-CNT-01",
        rumble: bool = False,
        reply_timeout_s: float = 1.0,
        max_retries: int = 3,
        status_interval_s: float = 10.0,
        stale_after_s: float = 0.2,
        reconnect_after_s: float = 2.0,
    ) -> None:
        if slot < 0:
            raise ValueError(f"slot must be >= 0, got {slot}")
        if not is_wii_remote(product_id, name):
            raise ValueError(f"not a Wii Remote: product 0x{product_id:04x} name {name!r}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        self.slot = slot
        self.product_id = product_id
        self.name = name
        self.rumble = rumble
        self.reply_timeout_s = reply_timeout_s
        self.max_retries = max_retries
        self.status_interval_s = status_interval_s
        self.stale_after_s = stale_after_s
        self.reconnect_after_s = reconnect_after_s
        self.stats = SessionStats()  # kept across start() so a reconnect does not lose counts
        self._out: list[bytes] = []
        self._reset_state()

    def _reset_state(self) -> None:
        self.state = SessionState.IDLE
        self.calibration: AccelCalibration | None = None
        self.nunchuk_calibration: AccelCalibration | None = None
        self.extension = ExtensionKind.NONE
        self.extension_connected = False  # last 0x20 ext flag
        self.battery: BatteryStatus | None = None
        self.buttons = Buttons.NONE
        self.nunchuk: NunchukState | None = None
        self.mode: int | None = None  # reporting mode last sent while streaming
        self._queue: deque[_MemRequest] = deque()
        self._inflight: _MemRequest | None = None
        self._primary_block: bytes | None = None
        self._not_ready_reads = 0
        self._status_sent_at: float | None = None
        self._status_sends = 0
        self._streamed = False  # reached STREAMING since start(): 0x20 then re-sends the mode
        self._next_status_t = 0.0
        self._last_report_t: float | None = None
        self._stale = False
        self._reconnect_signalled = False

    # -- public API ---------------------------------------------------------------------------

    def start(self, t: float) -> None:
        """Begin the bring-up at ``t``: reset the mode, set the LEDs, ask for status [§1.11]."""
        self._reset_state()
        self._out.clear()
        self.state = SessionState.RESETTING
        self._send(commands.set_mode(RESET_MODE, continuous=False, rumble=self.rumble))
        self._send(commands.set_leds(slot=self.slot, rumble=self.rumble))
        self._send_status_request(t)
        self._status_sends = 1

    def receive(self, data: bytes, t: float) -> list[SessionEvent]:
        """Feed one input report that arrived at ``t``; never raises for any bytes."""
        events: list[SessionEvent] = []
        data = bytes(data)
        if not data:
            self.stats.unusable["short"] += 1
            return events
        self.stats.reports_by_id[data[0]] += 1
        self._note_arrival(t, events)
        try:
            report = parse_input(data)
        except ShortReportError:
            self.stats.unusable["short"] += 1
        except OversizedReportError:
            self.stats.unusable["oversized"] += 1
        except UnknownReportError:
            self.stats.unusable["unknown_id"] += 1
        except ReportError:
            self.stats.unusable["malformed"] += 1
        else:
            self._dispatch(report, t, events)
        self._pump(t)
        return events

    def poll(self, t: float) -> list[SessionEvent]:
        """Run timers at ``t``: reply timeouts and retries, delayed re-reads, status, watchdog."""
        events: list[SessionEvent] = []
        self._poll_status_reply(t, events)
        self._poll_inflight(t, events)
        self._pump(t)
        if self.state is SessionState.STREAMING:
            if t >= self._next_status_t:
                # battery every ~10 s, as Dolphin does [DC m_status_outdated_time]
                self._send(commands.request_status(rumble=self.rumble))
                self._next_status_t = t + self.status_interval_s
            self._poll_watchdog(t, events)
        return events

    def outgoing(self) -> list[bytes]:
        """Drain the output reports to write, in order."""
        out, self._out = self._out, []
        return out

    def set_rumble(self, on: bool) -> None:
        """Switch rumble; every later report carries the bit too [XP, K wiiproto_keep_rumble]."""
        self.rumble = on
        self._send(commands.set_rumble(on))

    @property
    def memory_request_in_flight(self) -> bool:
        """True while a 0x16/0x17 awaits its reply (only one may be outstanding [DK])."""
        return self._inflight is not None

    # -- sending ------------------------------------------------------------------------------

    def _send(self, data: bytes) -> None:
        self._out.append(data)

    def _send_status_request(self, t: float) -> None:
        self._send(commands.request_status(rumble=self.rumble))
        self._status_sent_at = t

    def _desired_mode(self) -> int:
        if self.extension is ExtensionKind.NUNCHUK:
            return MODE_WITH_NUNCHUK
        return MODE_WITHOUT_NUNCHUK

    def _send_mode(self, events: list[SessionEvent]) -> None:
        mode = self._desired_mode()
        self._send(commands.set_mode(mode, continuous=True, rumble=self.rumble))
        if mode != self.mode:
            self.mode = mode
            events.append(Streaming(mode))

    def _enter_streaming(self, t: float, events: list[SessionEvent]) -> None:
        self.state = SessionState.STREAMING
        self.mode = None  # force the Streaming event
        self._send_mode(events)
        if not self._streamed:
            self._streamed = True
            self._next_status_t = t + self.status_interval_s
        self._last_report_t = t  # the watchdog counts from here: the stream starts now

    def _enqueue(self, req: _MemRequest) -> None:
        self._queue.append(req)

    def _pump(self, t: float) -> None:
        # one memory request in flight at a time: a second one gets error 4 (busy) [DK]
        if self._inflight is not None or not self._queue or self._queue[0].not_before > t:
            return
        req = self._queue.popleft()
        self._transmit(req, t)

    def _transmit(self, req: _MemRequest, t: float) -> None:
        req.received.clear()
        req.sends += 1
        req.sent_at = t
        self._inflight = req
        self._send(req.encode(self.rumble))

    def _read(
        self, purpose: _Purpose, address: int, size: int, not_before: float = float("-inf")
    ) -> None:
        self._enqueue(_MemRequest(purpose, address, size=size, not_before=not_before))

    def _write(self, purpose: _Purpose, address: int, value: int) -> None:
        self._enqueue(_MemRequest(purpose, address, data=bytes([value])))

    # -- receiving ----------------------------------------------------------------------------

    def _note_arrival(self, t: float, events: list[SessionEvent]) -> None:
        if self._stale and self._last_report_t is not None:
            events.append(LinkRecovered(t, t - self._last_report_t))
        self._stale = False
        self._reconnect_signalled = False
        if self._last_report_t is None or t > self._last_report_t:
            self._last_report_t = t

    def _dispatch(self, report: InputReport, t: float, events: list[SessionEvent]) -> None:
        if isinstance(report, StatusReport):
            self.buttons = report.buttons
            self._on_status(report, t, events)
        elif isinstance(report, ReadDataReport):
            self.buttons = report.buttons
            self._on_read_data(report, t, events)
        elif isinstance(report, AckReport):
            self.buttons = report.buttons
            self._on_ack(report, t, events)
        else:
            self._on_data(report, t, events)

    def _on_data(self, report: InputReport, t: float, events: list[SessionEvent]) -> None:
        buttons = getattr(report, "buttons", None)
        if isinstance(buttons, Buttons):
            self.buttons = buttons
        if isinstance(report, ACCEL_REPORT_TYPES) and self.calibration is not None:
            raw = report.accel
            events.append(AccelSample(t, "remote", raw, self.calibration.to_g(raw)))
        if (
            isinstance(report, EXTENSION_REPORT_TYPES)
            and self.extension is ExtensionKind.NUNCHUK
            and self.nunchuk_calibration is not None
            and len(report.extension) >= NUNCHUK_DATA_SIZE
        ):
            state = decode_nunchuk(report.extension[:NUNCHUK_DATA_SIZE])
            if state is not None:  # all 0xFF = not initialised, ignored [K handler_ext]
                self.nunchuk = state
                cal = self.nunchuk_calibration
                events.append(AccelSample(t, "nunchuk", state.accel, cal.to_g(state.accel)))

    def _on_status(self, report: StatusReport, t: float, events: list[SessionEvent]) -> None:
        self.battery = BatteryStatus(report.battery, report.battery_fraction, report.battery_low)
        events.append(self.battery)
        flag = report.extension_connected
        changed = flag != self.extension_connected
        self.extension_connected = flag
        if self.state is SessionState.IDLE:
            return
        if self.state is SessionState.RESETTING:
            self._status_sent_at = None
            self._begin_calibration()
            return
        if changed and not flag:
            # unplugged: drop the Nunchuk; abort a running extension sequence [§1.9]
            self._abort_extension()
            self._set_extension(ExtensionKind.NONE, events)
            if self.state in EXTENSION_STATES:
                if not self._streamed:
                    self._enter_streaming(t, events)
                    return
                self.state = SessionState.STREAMING
        elif changed and flag and self.state is SessionState.STREAMING:
            # plugged: restore reporting now, then init/ID/calibration, then the new mode [K, §1.9]
            self._send_mode(events)
            self._begin_extension()
            return
        if self._streamed:
            # a 0x20 stops data reporting: re-send the mode after every one [K, XP, DC]
            self._send_mode(events)

    def _on_read_data(self, r: ReadDataReport, t: float, events: list[SessionEvent]) -> None:
        req = self._inflight
        if req is None or req.is_write or r.address_low16 != req.next_address_low16:
            self.stats.unusable["unmatched"] += 1
            return
        if r.error:
            self._on_request_error(req, r.error, t, events)
            return
        remaining = req.size - len(req.received)
        req.received += r.data[:remaining]
        req.sent_at = t  # each chunk restarts the reply timeout
        if len(req.received) >= req.size:
            self._inflight = None
            if not req.abandoned:
                self._on_done(req, bytes(req.received), t, events)

    def _on_ack(self, r: AckReport, t: float, events: list[SessionEvent]) -> None:
        req = self._inflight
        if r.report_id == ReportId.WRITE_MEMORY:
            if req is None or not req.is_write:
                self.stats.unusable["unmatched"] += 1
            elif r.error:
                self._on_request_error(req, r.error, t, events)
            else:
                self._inflight = None
                if not req.abandoned:
                    self._on_done(req, b"", t, events)
        elif r.report_id == ReportId.READ_MEMORY and r.error and req and not req.is_write:
            # a read refused with a 0x22 instead of an error 0x21 [inferred]
            self._on_request_error(req, r.error, t, events)
        elif r.error:
            # e.g. "22 00 00 12 02" from -TR remotes, meaning unknown [wiiuse#88]
            self.stats.unusable["error_code"] += 1

    def _on_request_error(
        self, req: _MemRequest, error: int, t: float, events: list[SessionEvent]
    ) -> None:
        self.stats.unusable["error_code"] += 1
        self._inflight = None
        if req.abandoned:
            return
        if error == ERROR_BUSY and req.sends <= self.max_retries:
            # another read was still running [DK]: put it back, re-send after a short delay
            self.stats.retries += 1
            req.not_before = t + BUSY_RETRY_DELAY_S
            self._queue.appendleft(req)
            return
        reason = ERROR_REASONS.get(error, f"error_{error}")
        events.append(ReplyError(req.address, error, reason))
        self._on_done(req, None, t, events)

    # -- timers -------------------------------------------------------------------------------

    def _poll_status_reply(self, t: float, events: list[SessionEvent]) -> None:
        if self.state is not SessionState.RESETTING or self._status_sent_at is None:
            return
        if t - self._status_sent_at < self.reply_timeout_s:
            return
        self.stats.timeouts += 1
        if self._status_sends <= self.max_retries:
            self.stats.retries += 1
            self._status_sends += 1
            self._send_status_request(t)
            return
        # no 0x20 at all: carry on as if no extension; a later 0x20 triggers the hot-plug path.
        # (No ReplyError: that event is about memory requests; stats.timeouts counts this.)
        self._status_sent_at = None
        self._begin_calibration()

    def _poll_inflight(self, t: float, events: list[SessionEvent]) -> None:
        req = self._inflight
        if req is None or t - req.sent_at < self.reply_timeout_s:
            return
        self.stats.timeouts += 1
        if req.abandoned:
            self._inflight = None
        elif req.sends <= self.max_retries:
            self.stats.retries += 1
            self._transmit(req, t)
        else:
            self._inflight = None
            events.append(ReplyError(req.address, None, "timeout"))
            self._on_done(req, None, t, events)

    def _poll_watchdog(self, t: float, events: list[SessionEvent]) -> None:
        if self._last_report_t is None:
            return
        gap = t - self._last_report_t
        if gap > self.stale_after_s and not self._stale:
            self._stale = True  # watch for missing continuous reports [§0.7]
            events.append(LinkStale(t, gap))
        if gap > self.reconnect_after_s and not self._reconnect_signalled:
            self._reconnect_signalled = True
            events.append(ReconnectNeeded(t, gap))

    # -- the bring-up sequence ----------------------------------------------------------------

    def _begin_calibration(self) -> None:
        self.state = SessionState.READING_CALIBRATION
        self._read(
            _Purpose.CALIBRATION, commands.EEPROM_CALIBRATION, commands.WIIMOTE_CALIBRATION_SIZE
        )

    def _begin_extension(self) -> None:
        # init without encryption; never touch 0xA600FE (MotionPlus) [K, §0.6]
        self.state = SessionState.INIT_EXTENSION
        self._not_ready_reads = 0
        self._write(_Purpose.EXT_INIT1, commands.EXT_INIT1, commands.EXT_INIT1_VALUE)

    def _abort_extension(self) -> None:
        self._queue = deque(r for r in self._queue if r.purpose not in _EXTENSION_PURPOSES)
        if self._inflight is not None and self._inflight.purpose in _EXTENSION_PURPOSES:
            self._inflight.abandoned = True

    def _set_extension(self, kind: ExtensionKind, events: list[SessionEvent]) -> None:
        if kind is not ExtensionKind.NUNCHUK:
            self.nunchuk_calibration = None
            self.nunchuk = None
        if kind is not self.extension:
            self.extension = kind
            events.append(ExtensionChanged(kind))

    def _finish_calibration(
        self, cal: AccelCalibration, t: float, events: list[SessionEvent]
    ) -> None:
        self.calibration = cal
        events.append(CalibrationRead("remote", cal))
        if self.extension_connected:
            self._begin_extension()
        else:
            self._enter_streaming(t, events)

    def _on_done(
        self, req: _MemRequest, data: bytes | None, t: float, events: list[SessionEvent]
    ) -> None:
        """Advance the sequence after a request finished (``data`` None = failed for good)."""
        purpose = req.purpose
        if purpose is _Purpose.CALIBRATION:
            self._primary_block = data
            if data is not None:
                try:
                    cal = parse_wiimote_calibration(data, "eeprom_0x16")
                except CalibrationError:
                    self.stats.unusable["bad_calibration"] += 1
                else:
                    self._finish_calibration(cal, t, events)
                    return
            # Nintendo's rule: block 1 if valid, else block 2, else defaults [WB]
            self._read(
                _Purpose.CALIBRATION_BACKUP,
                commands.EEPROM_CALIBRATION_BACKUP,
                commands.WIIMOTE_CALIBRATION_SIZE,
            )
        elif purpose is _Purpose.CALIBRATION_BACKUP:
            cal = choose_wiimote_calibration(self._primary_block, data)
            if data is not None and cal.source != "eeprom_0x20":
                self.stats.unusable["bad_calibration"] += 1
            self._finish_calibration(cal, t, events)
        elif purpose is _Purpose.EXT_INIT1:
            if data is None:
                self._extension_failed(t, events)
            else:
                self._write(_Purpose.EXT_INIT2, commands.EXT_INIT2, commands.EXT_INIT2_VALUE)
        elif purpose is _Purpose.EXT_INIT2:
            if data is None:
                self._extension_failed(t, events)
            else:
                self.state = SessionState.READING_EXTENSION_ID
                self._read(_Purpose.EXT_ID, commands.EXT_ID, commands.EXT_ID_SIZE)
        elif purpose is _Purpose.EXT_ID:
            self._on_extension_id(data, t, events)
        elif purpose is _Purpose.EXT_CALIBRATION:
            self._on_extension_calibration(data, t, events)

    def _extension_failed(self, t: float, events: list[SessionEvent]) -> None:
        self._set_extension(ExtensionKind.NONE, events)
        self._enter_streaming(t, events)

    def _on_extension_id(self, data: bytes | None, t: float, events: list[SessionEvent]) -> None:
        if data is None:  # error 7/8 or timeouts: no usable extension
            self._extension_failed(t, events)
            return
        kind = identify_extension(data)
        if kind is ExtensionKind.NOT_READY and self._not_ready_reads < NOT_READY_RETRIES:
            self._not_ready_reads += 1
            self._read(
                _Purpose.EXT_ID,
                commands.EXT_ID,
                commands.EXT_ID_SIZE,
                not_before=t + NOT_READY_RETRY_DELAY_S,
            )
            return
        # MotionPlus pass-through ids are reported as such (log-worthy) but no data is decoded:
        # its Nunchuk accel loses bits in that mode [K, §0.6]
        self._set_extension(kind, events)
        if kind is ExtensionKind.NUNCHUK:
            self.state = SessionState.READING_EXTENSION_CALIBRATION
            self._not_ready_reads = 0
            self._read(
                _Purpose.EXT_CALIBRATION, commands.EXT_CALIBRATION, commands.EXT_CALIBRATION_SIZE
            )
        else:
            self._enter_streaming(t, events)

    def _on_extension_calibration(
        self, data: bytes | None, t: float, events: list[SessionEvent]
    ) -> None:
        if data is not None and is_blank(data) and self._not_ready_reads < NOT_READY_RETRIES:
            # "the Wiimote is lagging behind init": re-read after a short delay [WU nunchuk.c]
            self._not_ready_reads += 1
            self._read(
                _Purpose.EXT_CALIBRATION,
                commands.EXT_CALIBRATION,
                commands.EXT_CALIBRATION_SIZE,
                not_before=t + NOT_READY_RETRY_DELAY_S,
            )
            return
        cal = DEFAULT_NUNCHUK if data is None else parse_nunchuk_calibration(data)
        self.nunchuk_calibration = cal
        events.append(CalibrationRead("nunchuk", cal))
        self._enter_streaming(t, events)
