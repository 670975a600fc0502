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

from collections import deque
from typing import Any, Final

from wiimocapd.controller import (
    AccelSample,
    BatteryStatus,
    ButtonState,
    LinkRecovered,
    LinkStale,
    ReconnectNeeded,
    SessionEvent,
    Streaming,
)
from wiimocapd.errors import (
    ReportError,
    ShortReportError,
    UnknownReportError,
)
from wiimocapd.transports.base import DeviceInfo
from wiimocapd.wiimote import commands
from wiimocapd.wiimote.calibration import (
    AccelCalibration,
)
from wiimocapd.wiimote.extension import (
    ExtensionKind,
    NunchukState,
    decode_nunchuk,
)
from wiimocapd.wiimote.identity import NAME_RVL_CNT_01, PRODUCT_RVL_CNT_01, is_wii_remote
from wiimocapd.wiimote.reports import (
    ACCEL_REPORT_TYPES,
    EXTENSION_REPORT_TYPES,
    INPUT_PAYLOAD_LEN,
    AckReport,
    Buttons,
    InputReport,
    ReadDataReport,
    ReportId,
    StatusReport,
    decode_accel,
    decode_buttons,
    parse_input,
)
from wiimocapd.wiimote.session_bringup import BringUp
from wiimocapd.wiimote.session_types import (
    BUSY_RETRY_DELAY_S,
    ERROR_BUSY,
    ERROR_REASONS,
    EXT_INIT_ATTEMPTS,
    EXTENSION_STATES,
    ID_PURPOSES,
    MAX_BUSY_RETRIES,
    MODE_RESEND_MIN_S,
    MODE_SILENCE_S,
    MODE_TAIL_S,
    MODE_WITH_NUNCHUK,
    MODE_WITHOUT_NUNCHUK,
    MOTIONPLUS_REGISTER_FILE,
    NUNCHUK_DATA_SIZE,
    RESET_MODE,
    CalibrationRead,
    ExtensionChanged,
    ExtensionGaveUp,
    ExtensionRetry,
    ForeignReply,
    MemRequest,
    ModeReasserted,
    MotionPlusActive,
    Purpose,
    ReplyError,
    SessionState,
    SessionStats,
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
# ---------------------------------------------------------------------------------------------

#: The streaming modes decoded inline (:meth:`WiimoteSession._on_streamed`): id -> payload length.
_STREAMED_PAYLOAD: Final = {int(r): INPUT_PAYLOAD_LEN[r]
                            for r in (ReportId.CORE_ACCEL, ReportId.CORE_ACCEL_EXT16)}


class WiimoteSession(BringUp):
    """Per-controller protocol state machine; pure, deterministic, driven by the caller's clock."""

    #: Decode reports in the mode we set without building report objects (~100 of them a
    #: second per remote); False takes the general path for every report (tests compare them).
    inline_streamed: bool = True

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
        self.led_override: int | None = None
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
        self._queue: deque[MemRequest] = deque()
        self._inflight: MemRequest | None = None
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
        rid = data[0]
        self.stats.reports_by_id[rid] += 1
        self._note_arrival(t, events)
        if rid == self.mode and rid in _STREAMED_PAYLOAD and len(data) > _STREAMED_PAYLOAD[rid] \
                and self.inline_streamed:
            self._on_streamed(rid, data, t, events)
            if self._queue:
                self._pump(t)
            return events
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
        # each timer is looked at only when armed (this runs before and after every report)
        if self._status_sent_at is not None:
            self._poll_status_reply(t, events)
        if self._inflight is not None:
            self._poll_inflight(t, events)
        if self._ext_retry_at is not None:
            self._poll_extension_retry(t)
        if self._queue:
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

    def set_indicator(self, leds: int | None, rumble: bool) -> None:
        """Show ``leds`` (4-bit mask; None = the slot's pattern) with rumble on or off: the
        calibration's guidance. The slot pattern is restored where hid-wiimote resets it."""
        leds = None if leds is None else leds & 0xF
        if leds == self.led_override and rumble == self.rumble:
            return
        self.led_override = leds
        self.rumble = rumble
        self._send(commands.set_leds(self._shown_leds(), rumble=rumble))

    def _shown_leds(self) -> int:
        return commands.slot_leds(self.slot) if self.led_override is None else self.led_override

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

    def _enqueue(self, req: MemRequest) -> None:
        self._queue.append(req)

    def _pump(self, t: float) -> None:
        # one memory request in flight at a time: a second one gets error 4 (busy) [DK]
        if self._inflight is not None or not self._queue or self._queue[0].not_before > t:
            return
        req = self._queue.popleft()
        self._transmit(req, t)

    def _transmit(self, req: MemRequest, t: float) -> None:
        req.received.clear()
        req.sends += 1
        req.sent_at = t
        self._inflight = req
        self._send(req.encode(self.rumble))

    def _read(
        self, purpose: Purpose, address: int, size: int, not_before: float = float("-inf")
    ) -> None:
        self._enqueue(MemRequest(purpose, address, size=size, not_before=not_before))

    def _write(self, purpose: Purpose, address: int, value: int) -> None:
        self._enqueue(MemRequest(purpose, address, data=bytes([value])))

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
            self._set_buttons(report.buttons, t, events)
            self._on_status(report, t, events)
        elif isinstance(report, ReadDataReport):
            self._set_buttons(report.buttons, t, events)
            self._on_read_data(report, t, events)
        elif isinstance(report, AckReport):
            self._set_buttons(report.buttons, t, events)
            self._on_ack(report, t, events)
        else:
            self._on_data(report, t, events)

    def _set_buttons(self, buttons: Buttons, t: float, events: list[SessionEvent]) -> None:
        if buttons != self.buttons:
            self.buttons = buttons
            events.append(ButtonState(t, "remote", int(buttons)))

    def _foreign(self, report_id: int, why: str, events: list[SessionEvent]) -> None:
        self.stats.foreign[why] += 1
        events.append(ForeignReply(report_id, why))

    def _on_data(self, report: InputReport, t: float, events: list[SessionEvent]) -> None:
        self._last_data_t = t
        buttons = getattr(report, "buttons", None)
        if isinstance(buttons, Buttons):
            self._set_buttons(buttons, t, events)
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

    def _on_streamed(self, rid: int, data: bytes, t: float, events: list[SessionEvent]) -> None:
        """:meth:`_on_data` of a report in the mode we set, 0x31 or 0x35 (all but a few reports
        a second), decoded from the bytes without a report object: the same events and state
        (a test feeds both paths the same streams). [K wiimod_accel_in_accel, handler_ext]"""
        self._last_data_t = t
        self._set_buttons(decode_buttons(data[1:3]), t, events)
        cal = self.calibration
        if cal is not None:
            raw = decode_accel(data[1:6])
            events.append(AccelSample(t, "remote", raw, cal.to_g(raw)))
        if rid == ReportId.CORE_ACCEL_EXT16 and self.extension is ExtensionKind.NUNCHUK:
            ncal = self.nunchuk_calibration
            if ncal is not None:
                state = decode_nunchuk(data[6:6 + NUNCHUK_DATA_SIZE])
                if state is not None:
                    self.nunchuk = state
                    events.append(AccelSample(t, "nunchuk", state.accel, ncal.to_g(state.accel)))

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
        if report.leds != self._shown_leds():
            # hid-wiimote lights LED1 when it probes [K wiimod_led_probe]: show our slot again
            self._send(commands.set_leds(self._shown_leds(), rumble=self.rumble))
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
                self._read(Purpose.EXT_VERIFY, commands.EXT_ID, commands.EXT_ID_SIZE)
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
        if (req.purpose in ID_PURPOSES and not req.received and len(r.data) > 2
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

    def _on_busy(self, req: MemRequest, t: float, events: list[SessionEvent]) -> None:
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
        self, req: MemRequest, error: int, t: float, events: list[SessionEvent],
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
