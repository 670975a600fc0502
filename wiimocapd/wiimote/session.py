"""Sans-I/O driver for one Wii Remote (+ Nunchuk): bytes and arrival times in, events and bytes out.

``WiimoteSession`` owns every protocol quirk of PROTOCOL.md §0, §1.9 and §1.11: the byte-exact
bring-up, one memory request in flight, reply matching, timeouts and retries, the mode re-send
after every status report, extension hot-plug, periodic status and the report-gap watchdog.
It never touches a device or a clock: the owner feeds ``receive(data, t)`` / ``poll(t)`` and
writes whatever ``outgoing()`` returns, in order.

It is not the remote's only master. On a stock Linux system the kernel's hid-wiimote driver is
bound to the same device and talks to it too (PROTOCOL §0.2, §2.2): its requests' replies reach
every hidraw reader, and it sets its own reporting mode. So a reply is used only when it answers
what this session asked (acknowledged report id; for reads the address, chunk size and, for the
extension id, the register file it came from); everything else is *foreign*, counted and ignored.
A data report in a mode we did not ask for, or a silent stream, gets our mode re-sent; a failed
extension init is retried with back-off, and again on a later status report.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar, Literal

from wiimocapd.controller import (
    AccelSample,
    BatteryStatus,
    LinkRecovered,
    LinkStale,
    Notice,
    ReconnectNeeded,
    SensorPresence,
    SessionEvent,
    Streaming,
)
from wiimocapd.errors import (
    CalibrationError,
    ReportError,
    ShortReportError,
    UnknownReportError,
)
from wiimocapd.transports.base import DeviceInfo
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
from wiimocapd.wiimote.identity import NAME_RVL_CNT_01, PRODUCT_RVL_CNT_01, is_wii_remote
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
    "ExtensionGaveUp",
    "ExtensionRetry",
    "ForeignReply",
    "LinkRecovered",
    "LinkStale",
    "ModeReasserted",
    "MotionPlusActive",
    "ReconnectNeeded",
    "ReplyError",
    "SessionEvent",
    "SessionState",
    "SessionStats",
    "Streaming",
    "WiimoteSession",
    "is_wii_remote",
]

# Dolphin error codes for 0x21 (low nibble) and 0x22 [DK]
ERROR_BUSY = 4
ERROR_REASONS = {4: "busy", 6: "invalid_space", 7: "nack", 8: "invalid_address"}

BUSY_RETRY_DELAY_S = 0.05  # give the remote's running read time to finish before re-sending [DK]
# Busy is not a failure (the other master's read was running): re-send this many times, ~1 s.
MAX_BUSY_RETRIES = 20
NOT_READY_RETRY_DELAY_S = 0.1  # extension registers still 0xFF: wait, re-read [WU nunchuk.c]
NOT_READY_RETRIES = 3
# Extension init attempts and the pause before each retry: 0.1, 0.2, 0.4, then 0.8 s, so 12
# attempts span ~7 s. wiiuse repeats its whole init up to 10 times, 500 ms apart [WU events.c].
EXT_INIT_ATTEMPTS = 12
EXT_RETRY_BASE_S = 0.1
EXT_RETRY_MAX_S = 0.8
MODE_WITH_NUNCHUK = ReportId.CORE_ACCEL_EXT16  # kernel DRM_KAE for accel + extension [K]
MODE_WITHOUT_NUNCHUK = ReportId.CORE_ACCEL
RESET_MODE = ReportId.CORE  # Dolphin ResetDataReporting: non-continuous 0x30 [PROTOCOL §1.11]
# Mode guard. A report of another mode re-sends ours at once, then not again for
# MODE_RESEND_MIN_S (the reports already on their way would each ask for it); a report of the
# mode we just left, within MODE_TAIL_S of leaving it, is that mode's tail, not a foreign change.
# (hid-wiimote answers a 0x20 with its own 0x12 within a millisecond or two, after ours: the
# re-send must not wait for our own routine one to age.)
# With no data report for MODE_SILENCE_S (4 report periods) the mode is re-sent too: hid-wiimote
# sets a *non-continuous* mode, 0x30 when none of its input nodes is open, which stops the
# stream without a report in another mode [K wiiproto_req_drm]. A re-send during a link stall
# costs nothing; the watchdog (stale_after_s) reports the stall as before.
MODE_RESEND_MIN_S = 0.02
MODE_TAIL_S = 0.05
MODE_SILENCE_S = 0.04
NUNCHUK_DATA_SIZE = 6
_GAVE_UP_KIND = {"not_ready": ExtensionKind.NOT_READY, "unknown_id": ExtensionKind.UNKNOWN}
MOTIONPLUS_REGISTER_FILE = 0xA6  # byte 2 of an id read from 0xA600FA (inactive M+) [K, WU]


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
# Wii Remote events (the controller-neutral ones come from wiimocapd.controller)


@dataclass(frozen=True)
class ExtensionChanged(SensorPresence):
    """The extension kind changed (plugged, unplugged, identified, or MotionPlus pass-through);
    the Nunchuk sensor is present only while the kind is NUNCHUK."""

    kind: ExtensionKind

    @property
    def sensor(self) -> str:
        return "nunchuk"

    @property
    def present(self) -> bool:
        return self.kind is ExtensionKind.NUNCHUK

    @property
    def detail(self) -> str:
        return self.kind.value


@dataclass(frozen=True)
class CalibrationRead(Notice):
    """The calibration now in use for a sensor (``source`` says if it is measured or default)."""

    which: Literal["remote", "nunchuk"]
    calibration: AccelCalibration
    event: ClassVar[str] = "calibration_read"
    level: ClassVar[str] = "info"

    def fields(self) -> dict[str, Any]:
        cal = self.calibration
        return {"which": self.which, "source": cal.source, "zero": list(cal.zero),
                "one_g": list(cal.one_g)}


@dataclass(frozen=True)
class ReplyError(Notice):
    """A memory request failed (error code from 0x21/0x22, or None after the last timeout)."""

    address: int
    error_code: int | None
    reason: str
    event: ClassVar[str] = "reply_error"
    level: ClassVar[str] = "debug"

    def fields(self) -> dict[str, Any]:
        return {"address": f"0x{self.address:06x}", "code": self.error_code,
                "reason": self.reason}


@dataclass(frozen=True)
class ForeignReply(Notice):
    """A 0x21/0x22 that answers nothing we asked: another master's (hid-wiimote's) or a late
    duplicate. Ignored."""

    report_id: int
    why: str
    event: ClassVar[str] = "foreign_reply"
    level: ClassVar[str] = "debug"

    def fields(self) -> dict[str, Any]:
        return {"report": f"0x{self.report_id:02x}", "why": self.why}


@dataclass(frozen=True)
class ModeReasserted(Notice):
    """Our reporting mode was sent again: ``seen`` is the foreign mode that arrived, or None
    when the stream had gone silent."""

    mode: int
    seen: int | None
    event: ClassVar[str] = "mode_reasserted"
    level: ClassVar[str] = "debug"

    def fields(self) -> dict[str, Any]:
        return {"mode": f"0x{self.mode:02x}",
                "seen": None if self.seen is None else f"0x{self.seen:02x}"}


@dataclass(frozen=True)
class ExtensionRetry(Notice):
    """Extension init attempt ``attempt`` failed; the next one starts after ``delay_s``."""

    attempt: int
    delay_s: float
    reason: str
    event: ClassVar[str] = "extension_init_retry"
    level: ClassVar[str] = "info"

    def fields(self) -> dict[str, Any]:
        return {"attempt": self.attempt, "delay_s": round(self.delay_s, 3), "reason": self.reason}


@dataclass(frozen=True)
class ExtensionGaveUp(Notice):
    """Every attempt of an init series failed; a later status report starts a new series."""

    attempts: int
    reason: str
    event: ClassVar[str] = "extension_init_failed"
    level: ClassVar[str] = "warning"

    def fields(self) -> dict[str, Any]:
        return {"attempts": self.attempts, "reason": self.reason,
                "hint": "re-seat the Nunchuk plug; retried on the next status report"}


@dataclass(frozen=True)
class MotionPlusActive(Notice):
    """The extension port answers as an active MotionPlus: somebody else (hid-wiimote, for an
    open Motion Plus input node) mapped it. Its pass-through frames are dropped [K, §0.6]."""

    kind: ExtensionKind
    event: ClassVar[str] = "motionplus_active"
    level: ClassVar[str] = "warning"

    def fields(self) -> dict[str, Any]:
        return {"kind": self.kind.value,
                "hint": "close the program reading the remote's Motion Plus input device; "
                        "the Nunchuk is unavailable meanwhile"}


@dataclass
class SessionStats:
    """Counters for the canonical stats log line: reports by id, unusable ones by reason."""

    reports_by_id: Counter[int] = field(default_factory=Counter)
    # short, unknown_id, malformed, error_code, bad_calibration
    unusable: Counter[str] = field(default_factory=Counter)
    foreign: Counter[str] = field(default_factory=Counter)  # replies by why; not data lost
    timeouts: int = 0
    retries: int = 0
    mode_resends: int = 0  # our mode re-sent after a foreign mode or a silent stream
    extension_attempts: int = 0


# ---------------------------------------------------------------------------------------------
# memory requests


class _Purpose(Enum):
    CALIBRATION = "calibration"
    CALIBRATION_BACKUP = "calibration_backup"
    EXT_INIT1 = "ext_init1"
    EXT_INIT2 = "ext_init2"
    EXT_ID = "ext_id"
    EXT_CALIBRATION = "ext_calibration"
    EXT_VERIFY = "ext_verify"  # id re-read after a status report we did not ask for


_EXTENSION_PURPOSES = frozenset(
    {_Purpose.EXT_INIT1, _Purpose.EXT_INIT2, _Purpose.EXT_ID, _Purpose.EXT_CALIBRATION,
     _Purpose.EXT_VERIFY}
)
_ID_PURPOSES = frozenset({_Purpose.EXT_ID, _Purpose.EXT_VERIFY})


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
    busy: int = 0  # busy replies so far
    received: bytearray = field(default_factory=bytearray)
    abandoned: bool = False  # its sequence was aborted; swallow the reply, keep the slot busy

    @property
    def is_write(self) -> bool:
        return self.size == 0

    @property
    def report_id(self) -> int:
        return ReportId.WRITE_MEMORY if self.is_write else ReportId.READ_MEMORY

    @property
    def next_address_low16(self) -> int:
        # reads > 16 bytes arrive in chunks, each with the address +16 [XP, DC]
        return (self.address + len(self.received)) & 0xFFFF

    @property
    def next_chunk_size(self) -> int:
        return min(commands.MAX_WRITE_SIZE, self.size - len(self.received))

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
        name: str = NAME_RVL_CNT_01,
        rumble: bool = False,
        reply_timeout_s: float = 1.0,
        max_retries: int = 3,
        status_interval_s: float = 10.0,
        stale_after_s: float = 0.2,
        reconnect_after_s: float = 2.0,
        extension_attempts: int = EXT_INIT_ATTEMPTS,
    ) -> None:
        if slot < 0:
            raise ValueError(f"slot must be >= 0, got {slot}")
        if not is_wii_remote(product_id, name):
            raise ValueError(f"not a Wii Remote: product 0x{product_id:04x} name {name!r}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        if extension_attempts < 1:
            raise ValueError(f"extension_attempts must be >= 1, got {extension_attempts}")
        self.slot = slot
        self.product_id = product_id
        self.name = name
        self.rumble = rumble
        self.reply_timeout_s = reply_timeout_s
        self.max_retries = max_retries
        self.status_interval_s = status_interval_s
        self.stale_after_s = stale_after_s
        self.reconnect_after_s = reconnect_after_s
        self.extension_attempts = extension_attempts
        self.stats = SessionStats()  # kept across start() so a reconnect does not lose counts
        self._out: list[bytes] = []
        self._reset_state()

    @classmethod
    def for_device(cls, slot: int, info: DeviceInfo, **kwargs: Any) -> WiimoteSession:
        """The session factory of :class:`~wiimocapd.capture.link.ControllerLink`."""
        return cls(slot, product_id=info.product_id, name=info.name, **kwargs)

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
        self._status_sent_at: float | None = None  # our 0x15 awaiting its 0x20
        self._status_sends = 0
        self._streamed = False  # reached STREAMING since start(): 0x20 then re-sends the mode
        self._next_status_t = 0.0
        self._last_report_t: float | None = None
        self._last_data_t: float | None = None
        self._stale = False
        self._reconnect_signalled = False
        self._mode_sent_at = float("-inf")
        self._reasserted_at = float("-inf")
        self._prev_mode: int | None = None
        self._mode_changed_at = float("-inf")
        self._ext_attempt = 0  # attempts of the current init series
        self._ext_active = False  # an attempt (or id verification) is running
        self._ext_retry_at: float | None = None
        self._ext_gave_up = False  # last series failed: a later 0x20 starts another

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
        except UnknownReportError:
            self.stats.unusable["unknown_id"] += 1
        except ReportError:
            self.stats.unusable["malformed"] += 1
        else:
            self._dispatch(report, t, events)
        self._pump(t)
        return events

    def poll(self, t: float) -> list[SessionEvent]:
        """Run timers at ``t``: reply timeouts and retries, delayed re-reads, extension retries,
        status, the silent-stream guard and the watchdog."""
        events: list[SessionEvent] = []
        self._poll_status_reply(t, events)
        self._poll_inflight(t, events)
        self._poll_extension_retry(t)
        self._pump(t)
        if self._streamed:
            self._poll_silence(t, events)
            self._poll_watchdog(t, events)  # also while an extension init runs
        if self.state is SessionState.STREAMING and t >= self._next_status_t:
            # battery every ~10 s, as Dolphin does [DC m_status_outdated_time]
            self._send_status_request(t)
            self._next_status_t = t + self.status_interval_s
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

    def _send_mode(self, events: list[SessionEvent], t: float, announce: bool = False) -> None:
        mode = self._desired_mode()
        self._send(commands.set_mode(mode, continuous=True, rumble=self.rumble))
        self._mode_sent_at = t
        if mode != self.mode:
            if self.mode is not None:
                self._prev_mode, self._mode_changed_at = self.mode, t
            self.mode = mode
            announce = True
        if announce:
            events.append(Streaming(mode))

    def _reassert_mode(self, seen: int | None, t: float, events: list[SessionEvent]) -> None:
        self.stats.mode_resends += 1
        self._reasserted_at = t
        self._send_mode(events, t)
        events.append(ModeReasserted(self._desired_mode(), seen))

    def _enter_streaming(self, t: float, events: list[SessionEvent]) -> None:
        self.state = SessionState.STREAMING
        self._send_mode(events, t, announce=True)
        if not self._streamed:
            self._streamed = True
            self._next_status_t = t + self.status_interval_s
        self._last_report_t = t  # the watchdog counts from here: the stream starts now
        self._last_data_t = t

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

    def _foreign(self, report_id: int, why: str, events: list[SessionEvent]) -> None:
        self.stats.foreign[why] += 1
        events.append(ForeignReply(report_id, why))

    def _on_data(self, report: InputReport, t: float, events: list[SessionEvent]) -> None:
        self._last_data_t = t
        buttons = getattr(report, "buttons", None)
        if isinstance(buttons, Buttons):
            self.buttons = buttons
        rid = getattr(report, "report_id", None)
        if self._streamed and self.mode is not None and rid is not None and rid != self.mode:
            tail = rid == self._prev_mode and t - self._mode_changed_at < MODE_TAIL_S
            if not tail and t - self._reasserted_at >= MODE_RESEND_MIN_S:
                self._reassert_mode(int(rid), t, events)  # somebody else set this mode [K]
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
        # ours if our 0x15 is waiting for it; otherwise a hot-plug or another master's request
        solicited = self._status_sent_at is not None
        self._status_sent_at = None
        flag = report.extension_connected
        changed = flag != self.extension_connected
        self.extension_connected = flag
        if self.state is SessionState.IDLE:
            return
        if self.state is SessionState.RESETTING:
            self._begin_calibration()
            return
        if report.leds != commands.slot_leds(self.slot):
            # hid-wiimote lights LED1 when it probes [K wiimod_led_probe]: show our slot again
            self._send(commands.set_leds(slot=self.slot, rumble=self.rumble))
        if changed and not flag:
            # unplugged: drop the Nunchuk; abort a running extension sequence [§1.9]
            self._abort_extension()
            self._set_extension(ExtensionKind.NONE, events)
            if self.state in EXTENSION_STATES:
                if not self._streamed:
                    self._enter_streaming(t, events)
                    return
                self.state = SessionState.STREAMING
        elif changed and flag and self._streamed:
            # plugged: restore reporting now, then init/ID/calibration, then the new mode [K, §1.9]
            self._send_mode(events, t)
            self._abort_extension()
            self._begin_extension()
            return
        elif flag and self._streamed and not self._ext_busy and self._ext_retry_at is None:
            if self._ext_gave_up:
                self._begin_extension()  # the flag is still set: a fresh series [WU, K]
            elif not solicited and self.extension is ExtensionKind.NUNCHUK:
                # a status we did not ask for: the port may have changed under us (a MotionPlus
                # mapped over the Nunchuk raises no flag change [K]); re-read the id only
                self._ext_active = True
                self._read(_Purpose.EXT_VERIFY, commands.EXT_ID, commands.EXT_ID_SIZE)
        if self._streamed:
            # a 0x20 stops data reporting: re-send the mode after every one [K, XP, DC]
            self._send_mode(events, t)

    def _on_read_data(self, r: ReadDataReport, t: float, events: list[SessionEvent]) -> None:
        req = self._inflight
        if req is None or req.is_write:
            self._foreign(ReportId.READ_DATA, "no_read_in_flight", events)
            return
        if r.address_low16 != req.next_address_low16:
            self._foreign(ReportId.READ_DATA, "address", events)
            return
        if r.error:
            if r.error == ERROR_BUSY:
                self._on_busy(req, t, events)
            else:
                # may be another master's NACK at the same low address (hid-wiimote's 0xA600FA
                # poll answers at 0x00FA too): extension requests retry the whole init
                self._on_request_error(req, r.error, t, events)
            return
        need = req.next_chunk_size
        if r.size < need:
            # a shorter read at the same address is somebody else's; a longer chunk is a clone's
            # (the kernel also cuts a reply to the size it asked for [K handler_data])
            self._foreign(ReportId.READ_DATA, "size", events)
            return
        if (req.purpose in _ID_PURPOSES and not req.received and len(r.data) > 2
                and r.data[2] == MOTIONPLUS_REGISTER_FILE):
            # "?? ?? A6 20 00 05" is the inactive MotionPlus answering a read of 0xA600FA:
            # somebody else's read; an extension id at 0xA400FA has A4 there [K, §1.7]
            self._foreign(ReportId.READ_DATA, "motionplus_register_file", events)
            return
        req.received += r.data[:need]
        req.sent_at = t  # each chunk restarts the reply timeout
        if len(req.received) >= req.size:
            self._inflight = None
            if not req.abandoned:
                self._on_done(req, bytes(req.received), t, events)

    def _on_ack(self, r: AckReport, t: float, events: list[SessionEvent]) -> None:
        req = self._inflight
        if req is not None and r.report_id == req.report_id:
            if r.error == ERROR_BUSY:
                self._on_busy(req, t, events)  # real remotes refuse a read with 22 .. 17 04
            elif r.error:
                self._on_request_error(req, r.error, t, events)
            elif req.is_write:
                self._inflight = None
                if not req.abandoned:
                    self._on_done(req, b"", t, events)
            else:
                self._foreign(ReportId.ACK, "read_acknowledged", events)
        elif r.error and r.report_id not in (ReportId.WRITE_MEMORY, ReportId.READ_MEMORY):
            # e.g. "22 00 00 12 02" from -TR remotes, meaning unknown [wiiuse#88]
            self.stats.unusable["error_code"] += 1
        else:
            self._foreign(ReportId.ACK, "not_our_request", events)

    def _on_busy(self, req: _MemRequest, t: float, events: list[SessionEvent]) -> None:
        """Another read was running (perhaps another master's) [DK]: re-send after a pause."""
        self._inflight = None
        if req.abandoned:
            return
        req.busy += 1
        if req.busy > MAX_BUSY_RETRIES:
            self._on_request_error(req, ERROR_BUSY, t, events, inflight=False)
            return
        self.stats.retries += 1
        req.not_before = t + BUSY_RETRY_DELAY_S
        self._queue.appendleft(req)

    def _on_request_error(
        self, req: _MemRequest, error: int, t: float, events: list[SessionEvent],
        inflight: bool = True,
    ) -> None:
        self.stats.unusable["error_code"] += 1
        if inflight:
            self._inflight = None
        if req.abandoned:
            return
        reason = ERROR_REASONS.get(error, f"error_{error}")
        events.append(ReplyError(req.address, error, reason))
        self._on_done(req, None, t, events)

    # -- timers -------------------------------------------------------------------------------

    def _poll_status_reply(self, t: float, events: list[SessionEvent]) -> None:
        if self._status_sent_at is None or t - self._status_sent_at < self.reply_timeout_s:
            return
        if self.state is not SessionState.RESETTING:
            self._status_sent_at = None  # a lost periodic status: the next one comes anyway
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

    def _poll_extension_retry(self, t: float) -> None:
        if self._ext_retry_at is not None and t >= self._ext_retry_at and not self._ext_busy:
            self._ext_retry_at = None
            self._start_extension_attempt()

    def _poll_silence(self, t: float, events: list[SessionEvent]) -> None:
        if self.mode is None or self._last_data_t is None:
            return
        if t - max(self._last_data_t, self._mode_sent_at) >= MODE_SILENCE_S:
            self._reassert_mode(None, t, events)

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

    @property
    def _ext_busy(self) -> bool:
        return self._ext_active or any(r.purpose in _EXTENSION_PURPOSES for r in self._queue)

    def _begin_calibration(self) -> None:
        self.state = SessionState.READING_CALIBRATION
        self._read(
            _Purpose.CALIBRATION, commands.EEPROM_CALIBRATION, commands.WIIMOTE_CALIBRATION_SIZE
        )

    def _begin_extension(self) -> None:
        """A new init series: up to ``extension_attempts`` attempts with back-off."""
        self._ext_attempt = 0
        self._ext_gave_up = False
        self._ext_retry_at = None
        self._start_extension_attempt()

    def _start_extension_attempt(self) -> None:
        # init without encryption; never touch 0xA600FE (MotionPlus) [K, §0.6]
        self._ext_attempt += 1
        self.stats.extension_attempts += 1
        self._ext_active = True
        self.state = SessionState.INIT_EXTENSION
        self._not_ready_reads = 0
        self._write(_Purpose.EXT_INIT1, commands.EXT_INIT1, commands.EXT_INIT1_VALUE)

    def _abort_extension(self) -> None:
        self._queue = deque(r for r in self._queue if r.purpose not in _EXTENSION_PURPOSES)
        if self._inflight is not None and self._inflight.purpose in _EXTENSION_PURPOSES:
            self._inflight.abandoned = True
        self._ext_active = False
        self._ext_retry_at = None
        self._ext_gave_up = False
        self._ext_attempt = 0

    def _set_extension(self, kind: ExtensionKind, events: list[SessionEvent]) -> None:
        if kind is not ExtensionKind.NUNCHUK:
            self.nunchuk_calibration = None
            self.nunchuk = None
        if kind is not self.extension:
            self.extension = kind
            events.append(ExtensionChanged(kind))
            if kind in (ExtensionKind.MOTIONPLUS_ACTIVE,
                        ExtensionKind.MOTIONPLUS_NUNCHUK_PASSTHROUGH,
                        ExtensionKind.MOTIONPLUS_CLASSIC_PASSTHROUGH):
                events.append(MotionPlusActive(kind))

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
                self._extension_attempt_failed(t, events, "init_write")
            else:
                self._write(_Purpose.EXT_INIT2, commands.EXT_INIT2, commands.EXT_INIT2_VALUE)
        elif purpose is _Purpose.EXT_INIT2:
            if data is None:
                self._extension_attempt_failed(t, events, "init_write")
            else:
                self.state = SessionState.READING_EXTENSION_ID
                self._read(_Purpose.EXT_ID, commands.EXT_ID, commands.EXT_ID_SIZE)
        elif purpose is _Purpose.EXT_ID:
            self._on_extension_id(data, t, events)
        elif purpose is _Purpose.EXT_CALIBRATION:
            self._on_extension_calibration(data, t, events)
        elif purpose is _Purpose.EXT_VERIFY:
            self._on_extension_verify(data, t, events)

    def _extension_attempt_failed(self, t: float, events: list[SessionEvent],
                                  reason: str) -> None:
        """This attempt is over: schedule the next one, or give up until a later 0x20.

        The extension kind stays what it was while retries remain (a Nunchuk being
        re-initialised keeps streaming whatever it sends); giving up drops it."""
        self._ext_active = False
        if self._ext_attempt < self.extension_attempts:
            delay = min(EXT_RETRY_BASE_S * 2 ** (self._ext_attempt - 1), EXT_RETRY_MAX_S)
            self._ext_retry_at = t + delay
            events.append(ExtensionRetry(self._ext_attempt, delay, reason))
        else:
            self._ext_gave_up = True
            events.append(ExtensionGaveUp(self._ext_attempt, reason))
            self._set_extension(_GAVE_UP_KIND.get(reason, ExtensionKind.NONE), events)
        # stream the remote (and a still-working Nunchuk) while the retries wait
        if not self._streamed or self.state in EXTENSION_STATES:
            self._enter_streaming(t, events)

    def _on_extension_id(self, data: bytes | None, t: float, events: list[SessionEvent]) -> None:
        if data is None:  # error 7/8 (perhaps another master's) or timeouts
            self._extension_attempt_failed(t, events, "id_read")
            return
        kind = identify_extension(data)
        if kind is ExtensionKind.NOT_READY:
            if self._not_ready_reads < NOT_READY_RETRIES:
                self._not_ready_reads += 1
                self._read(_Purpose.EXT_ID, commands.EXT_ID, commands.EXT_ID_SIZE,
                           not_before=t + NOT_READY_RETRY_DELAY_S)
                return
            # all 0xFF although the flag says plugged: half inserted, or still waking up [CW]
            self._extension_attempt_failed(t, events, "not_ready")
            return
        if kind is ExtensionKind.UNKNOWN:
            self._extension_attempt_failed(t, events, "unknown_id")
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
            self._ext_active = False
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
        self._ext_active = False
        self._ext_attempt = 0
        events.append(CalibrationRead("nunchuk", cal))
        self._enter_streaming(t, events)

    def _on_extension_verify(self, data: bytes | None, t: float,
                             events: list[SessionEvent]) -> None:
        """Id re-read after an unsolicited 0x20, the Nunchuk in use: act only on a clear
        answer (a failed read may be another master's reply; the Nunchuk stays)."""
        self._ext_active = False
        if data is None:
            return
        kind = identify_extension(data)
        if kind is ExtensionKind.NUNCHUK or kind is ExtensionKind.UNKNOWN:
            return
        if kind is ExtensionKind.NOT_READY:
            self._begin_extension()  # blank registers: initialise it again
            return
        self._set_extension(kind, events)  # e.g. a MotionPlus mapped over it: frames dropped
        self._send_mode(events, t)
