"""The bring-up half of a Wii Remote session: the EEPROM calibration, then the extension's
initialisation, id and calibration, with retries and back-off (PROTOCOL §1.6, §1.7, §1.11)."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from wiimocapd.controller import (
    SessionEvent,
)
from wiimocapd.errors import (
    CalibrationError,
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
    identify_extension,
)
from wiimocapd.wiimote.session_types import (
    EXT_RETRY_BASE_S,
    EXT_RETRY_MAX_S,
    EXTENSION_PURPOSES,
    EXTENSION_STATES,
    GAVE_UP_KIND,
    NOT_READY_RETRIES,
    NOT_READY_RETRY_DELAY_S,
    CalibrationRead,
    ExtensionChanged,
    ExtensionGaveUp,
    ExtensionRetry,
    MemRequest,
    MotionPlusActive,
    Purpose,
    SessionState,
    SessionStats,
)


class BringUp:
    """The calibration and extension sequence of
    :class:`~wiimocapd.wiimote.session.WiimoteSession` (its other half: reply matching,
    streaming, the watchdog)."""

    # set by WiimoteSession (its __init__ and _reset_state)
    state: SessionState
    stats: SessionStats
    extension_attempts: int
    calibration: AccelCalibration | None
    nunchuk_calibration: AccelCalibration | None
    extension: ExtensionKind
    extension_connected: bool
    nunchuk: NunchukState | None
    _queue: deque[MemRequest]
    _inflight: MemRequest | None
    _primary_block: bytes | None
    _not_ready_reads: int
    _streamed: bool
    _ext_attempt: int
    _ext_active: bool
    _ext_retry_at: float | None
    _ext_gave_up: bool

    if TYPE_CHECKING:  # WiimoteSession's
        def _read(self, purpose: Purpose, address: int, size: int,
                  not_before: float = float("-inf")) -> None: ...
        def _write(self, purpose: Purpose, address: int, value: int) -> None: ...
        def _enter_streaming(self, t: float, events: list[SessionEvent]) -> None: ...
        def _send_mode(self, events: list[SessionEvent], t: float,
                       announce: bool = False) -> None: ...

    @property
    def _ext_busy(self) -> bool:
        return self._ext_active or any(r.purpose in EXTENSION_PURPOSES for r in self._queue)

    def _begin_calibration(self) -> None:
        self.state = SessionState.READING_CALIBRATION
        self._read(
            Purpose.CALIBRATION, commands.EEPROM_CALIBRATION, commands.WIIMOTE_CALIBRATION_SIZE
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
        self._write(Purpose.EXT_INIT1, commands.EXT_INIT1, commands.EXT_INIT1_VALUE)

    def _abort_extension(self) -> None:
        self._queue = deque(r for r in self._queue if r.purpose not in EXTENSION_PURPOSES)
        if self._inflight is not None and self._inflight.purpose in EXTENSION_PURPOSES:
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
        self, req: MemRequest, data: bytes | None, t: float, events: list[SessionEvent]
    ) -> None:
        """Advance the sequence after a request finished (``data`` None = failed for good)."""
        purpose = req.purpose
        if purpose is Purpose.CALIBRATION:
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
                Purpose.CALIBRATION_BACKUP,
                commands.EEPROM_CALIBRATION_BACKUP,
                commands.WIIMOTE_CALIBRATION_SIZE,
            )
        elif purpose is Purpose.CALIBRATION_BACKUP:
            cal = choose_wiimote_calibration(self._primary_block, data)
            if data is not None and cal.source != "eeprom_0x20":
                self.stats.unusable["bad_calibration"] += 1
            self._finish_calibration(cal, t, events)
        elif purpose is Purpose.EXT_INIT1:
            if data is None:
                self._extension_attempt_failed(t, events, "init_write")
            else:
                self._write(Purpose.EXT_INIT2, commands.EXT_INIT2, commands.EXT_INIT2_VALUE)
        elif purpose is Purpose.EXT_INIT2:
            if data is None:
                self._extension_attempt_failed(t, events, "init_write")
            else:
                self.state = SessionState.READING_EXTENSION_ID
                self._read(Purpose.EXT_ID, commands.EXT_ID, commands.EXT_ID_SIZE)
        elif purpose is Purpose.EXT_ID:
            self._on_extension_id(data, t, events)
        elif purpose is Purpose.EXT_CALIBRATION:
            self._on_extension_calibration(data, t, events)
        elif purpose is Purpose.EXT_VERIFY:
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
            self._set_extension(GAVE_UP_KIND.get(reason, ExtensionKind.NONE), events)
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
                self._read(Purpose.EXT_ID, commands.EXT_ID, commands.EXT_ID_SIZE,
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
                Purpose.EXT_CALIBRATION, commands.EXT_CALIBRATION, commands.EXT_CALIBRATION_SIZE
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
                Purpose.EXT_CALIBRATION,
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
