"""What a Wii Remote session is made of: its states, the events it reports, its counters, its
timing constants and the memory requests it queues (see :mod:`wiimocapd.wiimote.session`)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar, Literal

from wiimocapd.controller import (
    Notice,
    SensorPresence,
)
from wiimocapd.wiimote import commands
from wiimocapd.wiimote.calibration import (
    AccelCalibration,
)
from wiimocapd.wiimote.extension import (
    ExtensionKind,
)
from wiimocapd.wiimote.reports import (
    ReportId,
)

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
GAVE_UP_KIND = {"not_ready": ExtensionKind.NOT_READY, "unknown_id": ExtensionKind.UNKNOWN}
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


class Purpose(Enum):
    CALIBRATION = "calibration"
    CALIBRATION_BACKUP = "calibration_backup"
    EXT_INIT1 = "ext_init1"
    EXT_INIT2 = "ext_init2"
    EXT_ID = "ext_id"
    EXT_CALIBRATION = "ext_calibration"
    EXT_VERIFY = "ext_verify"  # id re-read after a status report we did not ask for


EXTENSION_PURPOSES = frozenset(
    {Purpose.EXT_INIT1, Purpose.EXT_INIT2, Purpose.EXT_ID, Purpose.EXT_CALIBRATION,
     Purpose.EXT_VERIFY}
)
ID_PURPOSES = frozenset({Purpose.EXT_ID, Purpose.EXT_VERIFY})


@dataclass
class MemRequest:
    """One 0x16 write or 0x17 read, re-encoded on every send so the rumble bit stays current."""

    purpose: Purpose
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


