"""WiimoteSession driven with byte literals and a tiny in-test responder (no I/O, no clock)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import pytest
from virtual_clock import VirtualClockLoop

from wiimocapd.wiimote.calibration import (
    DEFAULT_NUNCHUK,
    DEFAULT_WIIMOTE,
    encode_nunchuk_calibration,
)
from wiimocapd.wiimote.extension import ExtensionKind
from wiimocapd.wiimote.session import (
    EXT_INIT_ATTEMPTS,
    AccelSample,
    BatteryStatus,
    CalibrationRead,
    ExtensionChanged,
    ExtensionGaveUp,
    ExtensionRetry,
    LinkRecovered,
    LinkStale,
    ReconnectNeeded,
    ReplyError,
    SessionEvent,
    SessionState,
    Streaming,
    WiimoteSession,
    is_wii_remote,
)

# PROTOCOL §1.6 vectors: zero (531,520,536) / 1 g (636,628,638), and (521,...) / (627,626,632)
XWIIMOTE_CAL = bytes.fromhex("84 82 86 30 9f 9d 9f 02 40 2e")
WIIBREW_CAL = bytes.fromhex("82 82 82 15 9C 9C 9E 38 40 3E")
BAD_CAL = XWIIMOTE_CAL[:9] + b"\x00"
NUNCHUK_ID = bytes.fromhex("00 00 a4 20 00 00")
NUNCHUK_ZERO, NUNCHUK_ONE_G = (512, 516, 520), (716, 720, 724)
NUNCHUK_CAL = encode_nunchuk_calibration(NUNCHUK_ZERO, NUNCHUK_ONE_G)

RESET = bytes([0x12, 0x00, 0x30])
STATUS_REQ = bytes([0x15, 0x00])
READ_CAL = bytes([0x17, 0x00, 0x00, 0x00, 0x16, 0x00, 0x0A])
READ_CAL_BACKUP = bytes([0x17, 0x00, 0x00, 0x00, 0x20, 0x00, 0x0A])
EXT_INIT1 = bytes([0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55] + [0] * 15)
EXT_INIT2 = bytes([0x16, 0x04, 0xA4, 0x00, 0xFB, 0x01, 0x00] + [0] * 15)
READ_EXT_ID = bytes([0x17, 0x04, 0xA4, 0x00, 0xFA, 0x00, 0x06])
READ_EXT_CAL = bytes([0x17, 0x04, 0xA4, 0x00, 0x20, 0x00, 0x10])
MODE_31 = bytes([0x12, 0x04, 0x31])
MODE_35 = bytes([0x12, 0x04, 0x35])

TIMEOUT_S = 1.0


# ---------------------------------------------------------------------------------------------
# reply builders


def status(ext: bool, battery: int = 0xC0, leds: int = 0x1, low: bool = False) -> bytes:
    flags = (leds << 4) | (0x02 if ext else 0) | (0x01 if low else 0)
    return bytes([0x20, 0x00, 0x00, flags, 0x00, 0x00, battery])


def read_reply(address: int, data: bytes, error: int = 0, pad: bool = True) -> bytes:
    size = max(len(data), 1)
    body = data.ljust(16, b"\x00") if pad else data
    se = ((size - 1) << 4) | error
    head = bytes([0x21, 0x00, 0x00, se, (address >> 8) & 0xFF, address & 0xFF])
    return head + body


def ack(report_id: int = 0x16, error: int = 0) -> bytes:
    return bytes([0x22, 0x00, 0x00, report_id, error])


def core_accel(raw: tuple[int, int, int]) -> bytes:
    x, y, z = raw
    b0 = (x & 0x03) << 5
    b1 = ((y & 0x02) << 4) | ((z & 0x02) << 5)
    return bytes([0x31, b0, b1, x >> 2, y >> 2, z >> 2])


def nunchuk_bytes(raw: tuple[int, int, int], c: bool = False, z: bool = False) -> bytes:
    x, y, zz = raw
    b5 = ((zz & 3) << 6) | ((y & 3) << 4) | ((x & 3) << 2) | (0 if c else 2) | (0 if z else 1)
    return bytes([0x80, 0x80, x >> 2, y >> 2, zz >> 2, b5])


def core_accel_ext(raw: tuple[int, int, int], ext6: bytes) -> bytes:
    return bytes([0x35]) + core_accel(raw)[1:] + ext6 + b"\x00" * 10


# ---------------------------------------------------------------------------------------------
# an in-test responder and driver


@dataclass
class FakeRemote:
    """Answers output reports the way PROTOCOL §1.3/§1.4 says hardware does."""

    eeprom: dict[int, bytes] = field(
        default_factory=lambda: {0x16: XWIIMOTE_CAL, 0x20: XWIIMOTE_CAL}
    )
    ext_regs: dict[int, bytes] = field(default_factory=dict)  # register address -> block
    extension: bool = False
    latency_s: float = 0.004
    stream_period_s: float = 0.01
    accel: tuple[int, int, int] = (531, 520, 636 + 2)
    nunchuk_accel: tuple[int, int, int] = (512, 516, 724)
    streaming: bool = True  # stream when a continuous mode is set
    # hooks: return a list of replies to use instead, or None for the normal answer
    override: Callable[[bytes, int], list[bytes] | None] | None = None
    mode: int | None = None
    pending: list[tuple[float, bytes]] = field(default_factory=list)
    next_stream_t: float = 0.0
    reads: list[bytes] = field(default_factory=list)

    def plug_nunchuk(self, t: float) -> None:
        self.extension = True
        self.ext_regs.update({0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
        self.mode = None  # "data reporting is disabled and needs to be reset" [XP]
        self.pending.append((t, status(True)))

    def unplug(self, t: float) -> None:
        self.extension = False
        self.mode = None
        self.pending.append((t, status(False)))

    def handle(self, out: bytes, t: float, n: int) -> None:
        replies = self.override(out, n) if self.override else None
        if replies is None:
            replies = self._answer(out)
        for r in replies:
            self.pending.append((t + self.latency_s, r))

    def _answer(self, out: bytes) -> list[bytes]:
        rid = out[0]
        if rid == 0x15:
            return [status(self.extension)]
        if rid == 0x12:
            self.mode = out[2] if out[1] & 0x04 else None
            return []
        if rid == 0x16:
            address = int.from_bytes(out[2:5], "big")
            if address >= 0xA40000 and not self.extension:
                return [ack(0x16, 7)]
            return [ack(0x16, 0)]
        if rid == 0x17:
            self.reads.append(out)
            address = int.from_bytes(out[2:5], "big")
            size = int.from_bytes(out[5:7], "big")
            space = self.ext_regs if out[1] & 0x04 else self.eeprom
            if address not in space or (out[1] & 0x04 and not self.extension):
                return [read_reply(address, bytes(size), error=8 if not out[1] & 4 else 7)]
            data = space[address][:size]
            return [read_reply(address + i, data[i : i + 16]) for i in range(0, len(data), 16)]
        return []

    def due(self, t: float) -> list[bytes]:
        ready = [d for (td, d) in self.pending if td <= t]
        self.pending = [(td, d) for (td, d) in self.pending if td > t]
        if self.streaming and self.mode is not None and t >= self.next_stream_t:
            self.next_stream_t = t + self.stream_period_s
            if self.mode == 0x31:
                ready.append(core_accel(self.accel))
            elif self.mode == 0x35:
                ready.append(core_accel_ext(self.accel, nunchuk_bytes(self.nunchuk_accel)))
        return ready


class Harness(VirtualClockLoop):
    """Steps a session and a FakeRemote on a virtual clock and logs every report both ways."""

    def __init__(self, session: WiimoteSession, remote: FakeRemote, dt: float = 0.002) -> None:
        self.session, self.remote, self.dt = session, remote, dt
        self.t = 0.0
        self.log: list[tuple[str, float, bytes]] = []
        self.events: list[SessionEvent] = []
        self.sent: list[bytes] = []

    def start(self) -> None:
        self.session.start(self.t)
        self._drain()

    def _drain(self) -> None:
        for out in self.session.outgoing():
            self.log.append(("out", self.t, out))
            self.sent.append(out)
            self.remote.handle(out, self.t, len(self.sent))

    def feed(self, data: bytes) -> list[SessionEvent]:
        self.log.append(("in", self.t, data))
        ev = self.session.receive(data, self.t)
        self.events += ev
        self._drain()
        return ev

    def of(self, kind: type) -> list:  # type: ignore[type-arg]
        return [e for e in self.events if isinstance(e, kind)]


def assert_one_memory_request_in_flight(
    log: list[tuple[str, float, bytes]], timeout_s: float
) -> None:
    """Between two 0x16/0x17 sends there is a reply (0x21 or 0x22 for 0x16/0x17) or a timeout."""
    pending: float | None = None
    for direction, t, data in log:
        if direction == "out" and data[0] in (0x16, 0x17):
            assert pending is None or t - pending >= timeout_s - 1e-9, (
                f"second memory request at t={t} while one from t={pending} is in flight")
            pending = t
        elif direction == "in" and data and (
            data[0] == 0x21 or (data[0] == 0x22 and len(data) > 3 and data[3] in (0x16, 0x17))
        ):
            pending = None


def bring_up(remote: FakeRemote | None = None, **kwargs: object) -> Harness:
    h = Harness(WiimoteSession(0, **kwargs), remote or FakeRemote())  # type: ignore[arg-type]
    h.start()
    h.run_until(lambda: h.session.state is SessionState.STREAMING)
    return h


def memory_requests(sent: list[bytes]) -> list[bytes]:
    return [s for s in sent if s[0] in (0x16, 0x17)]


# ---------------------------------------------------------------------------------------------
# bring-up


def test_bring_up_without_extension_is_byte_exact() -> None:
    h = bring_up()
    assert h.sent == [RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL, MODE_31]
    s = h.session
    assert s.calibration is not None and s.calibration.zero == (531, 520, 536)
    assert s.calibration.source == "eeprom_0x16"
    assert s.extension is ExtensionKind.NONE and s.mode == 0x31
    assert h.of(BatteryStatus) == [BatteryStatus(0xC0, 0xC0 / 0xC8, False)]
    assert h.of(CalibrationRead) == [CalibrationRead("remote", s.calibration)]
    assert h.of(Streaming) == [Streaming(0x31)]
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


@pytest.mark.parametrize("slot", [0, 1, 2, 3])
def test_led_for_slot(slot: int) -> None:
    s = WiimoteSession(slot)
    s.start(0.0)
    assert s.outgoing() == [RESET, bytes([0x11, 0x10 << slot]), STATUS_REQ]


def test_led_for_slot_beyond_four_is_never_all_off() -> None:
    for slot in range(4, 20):
        s = WiimoteSession(slot)
        s.start(0.0)
        led = s.outgoing()[1]
        assert led[0] == 0x11 and led[1] >> 4 != 0 and bin(led[1] >> 4).count("1") >= 2


def test_bring_up_with_nunchuk_is_byte_exact() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
    h = bring_up(remote)
    assert h.sent == [
        RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL,
        EXT_INIT1, EXT_INIT2, READ_EXT_ID, READ_EXT_CAL, MODE_35,
    ]
    s = h.session
    assert s.extension is ExtensionKind.NUNCHUK and s.mode == 0x35
    assert s.nunchuk_calibration is not None
    assert s.nunchuk_calibration.zero == NUNCHUK_ZERO
    assert s.nunchuk_calibration.one_g == NUNCHUK_ONE_G
    assert h.of(ExtensionChanged) == [ExtensionChanged(ExtensionKind.NUNCHUK)]
    assert [e.which for e in h.of(CalibrationRead)] == ["remote", "nunchuk"]
    assert h.of(Streaming) == [Streaming(0x35)]
    assert 0xA600FE not in [int.from_bytes(m[2:5], "big") for m in memory_requests(h.sent)]
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_samples_in_g_match_the_calibrations() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
    remote.accel = (531, 520, 638)  # zero x, zero y, +1 g z; y/z LSB 0 (9-bit information)
    remote.nunchuk_accel = (614, 516, 520)  # +0.5 g x
    h = bring_up(remote)
    h.run_for(0.05)
    remote_samples = [e for e in h.of(AccelSample) if e.sensor == "remote"]
    nunchuk_samples = [e for e in h.of(AccelSample) if e.sensor == "nunchuk"]
    assert len(remote_samples) >= 4 and len(nunchuk_samples) == len(remote_samples)
    assert remote_samples[-1].raw == (531, 520, 638)
    assert remote_samples[-1].accel_g == pytest.approx((0.0, 0.0, 1.0))
    assert nunchuk_samples[-1].raw == (614, 516, 520)
    assert nunchuk_samples[-1].accel_g == pytest.approx((0.5, 0.0, 0.0))
    assert all(isinstance(e.t, float) for e in remote_samples)
    assert h.session.nunchuk is not None and not h.session.nunchuk.c


def test_no_samples_before_calibration_and_blank_nunchuk_bytes_ignored() -> None:
    s = WiimoteSession(0)
    s.start(0.0)
    assert s.receive(core_accel((512, 512, 512)), 0.01) == []  # calibration not known yet
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
    h = bring_up(remote)
    ev = h.feed(core_accel_ext((531, 520, 636), b"\xff" * 6))
    assert [e.sensor for e in ev if isinstance(e, AccelSample)] == ["remote"]


# ---------------------------------------------------------------------------------------------
# calibration fallbacks


def test_bad_primary_checksum_reads_the_backup() -> None:
    h = bring_up(FakeRemote(eeprom={0x16: BAD_CAL, 0x20: WIIBREW_CAL}))
    assert h.sent[3:6] == [READ_CAL, READ_CAL_BACKUP, MODE_31]
    cal = h.session.calibration
    assert cal is not None and cal.source == "eeprom_0x20" and cal.zero == (521, 521, 521)
    assert h.session.stats.unusable["bad_calibration"] == 1


def test_both_calibration_blocks_bad_gives_defaults() -> None:
    h = bring_up(FakeRemote(eeprom={0x16: BAD_CAL, 0x20: BAD_CAL}))
    assert h.sent[3:6] == [READ_CAL, READ_CAL_BACKUP, MODE_31]
    assert h.session.calibration is DEFAULT_WIIMOTE
    assert h.of(CalibrationRead) == [CalibrationRead("remote", DEFAULT_WIIMOTE)]


def test_unpadded_clone_calibration_reply_is_used() -> None:
    clone = bytes.fromhex("80 80 80 00 9a 9a 9a 00 40 e3")

    def override(out: bytes, n: int) -> list[bytes] | None:
        if out == READ_CAL:  # as captured from a clone: no zero padding [WiiChinaHook tests]
            return [bytes.fromhex("21 00 03 90 00 16") + clone]
        return None

    h = bring_up(FakeRemote(override=override))
    cal = h.session.calibration
    assert cal is not None and cal.zero == (512, 512, 512) and cal.one_g == (616, 616, 616)


# ---------------------------------------------------------------------------------------------
# errors, timeouts, retries


@pytest.mark.parametrize(("code", "reason"), [(7, "nack"), (8, "invalid_address")])
def test_extension_id_error_streams_the_remote_and_retries(code: int, reason: str) -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        return [read_reply(0x00FA, b"", error=code)] if out == READ_EXT_ID else None

    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID}, override=override)
    h = bring_up(remote)
    assert h.sent[-2:] == [READ_EXT_ID, MODE_31]
    assert h.of(ReplyError) == [ReplyError(0xA400FA, code, reason)]
    assert h.session.extension is ExtensionKind.NONE and h.session.mode == 0x31
    assert h.session.stats.unusable["error_code"] == 1
    h.run_for(10.0)  # every attempt fails the same way: 12 of them, then it gives up
    assert h.sent.count(READ_EXT_ID) == EXT_INIT_ATTEMPTS
    assert len(h.of(ExtensionRetry)) == EXT_INIT_ATTEMPTS - 1 and len(h.of(ExtensionGaveUp)) == 1
    assert h.session.extension is ExtensionKind.NONE and h.session.mode == 0x31


def test_lost_reply_is_retried_after_timeout() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        return [] if out == READ_CAL and n == 4 else None  # lose only the first reply

    h = bring_up(FakeRemote(override=override))
    assert h.sent == [RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL, READ_CAL, MODE_31]
    t_sends = [t for (d, t, data) in h.log if d == "out" and data == READ_CAL]
    assert t_sends[1] - t_sends[0] == pytest.approx(TIMEOUT_S, abs=0.01)
    assert h.session.calibration is not None and h.session.calibration.source == "eeprom_0x16"
    assert h.session.stats.timeouts == 1 and h.session.stats.retries == 1


def test_gives_up_after_max_retries_and_continues_with_defaults() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        return [] if out in (READ_CAL, READ_CAL_BACKUP) else None

    h = bring_up(FakeRemote(override=override), max_retries=2)
    assert h.sent.count(READ_CAL) == 3 and h.sent.count(READ_CAL_BACKUP) == 3
    assert h.sent[-1] == MODE_31
    assert h.session.calibration is DEFAULT_WIIMOTE
    assert h.of(ReplyError) == [
        ReplyError(0x16, None, "timeout"),
        ReplyError(0x20, None, "timeout"),
    ]
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_lost_ack_on_extension_init_gives_up_to_no_extension() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        return [] if out == EXT_INIT1 else None

    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID}, override=override)
    h = bring_up(remote, max_retries=1)
    assert h.sent.count(EXT_INIT1) == 2 and EXT_INIT2 not in h.sent
    assert h.sent[-1] == MODE_31 and h.session.extension is ExtensionKind.NONE


def test_busy_is_retried() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        if out == READ_CAL and n == 4:
            return [read_reply(0x0016, b"", error=4)]
        if out == EXT_INIT2 and n == 7:
            return [ack(0x16, 4)]
        return None

    remote = FakeRemote(
        extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}, override=override
    )
    h = bring_up(remote)
    assert h.sent == [
        RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL, READ_CAL,
        EXT_INIT1, EXT_INIT2, EXT_INIT2, READ_EXT_ID, READ_EXT_CAL, MODE_35,
    ]
    assert h.of(ReplyError) == []
    assert h.session.stats.retries == 2
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_status_request_is_retried_then_bring_up_continues() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        return [] if out == STATUS_REQ else None

    h = bring_up(FakeRemote(override=override), max_retries=1)
    assert h.sent == [RESET, bytes([0x11, 0x10]), STATUS_REQ, STATUS_REQ, READ_CAL, MODE_31]
    assert h.of(ReplyError) == []
    assert h.session.stats.timeouts == 2 and h.session.stats.retries == 1


def test_unmatched_replies_are_counted_and_ignored() -> None:
    s = WiimoteSession(0)
    s.start(0.0)
    s.receive(status(False), 0.01)
    assert s.outgoing() == [RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL]
    s.receive(read_reply(0x00FA, NUNCHUK_ID), 0.02)  # wrong address
    s.receive(ack(0x16), 0.02)  # no write pending
    assert s.stats.foreign == {"address": 1, "not_our_request": 1}
    assert not s.stats.unusable  # foreign replies are not lost data
    assert s.state is SessionState.READING_CALIBRATION and s.memory_request_in_flight
    s.receive(read_reply(0x0016, XWIIMOTE_CAL), 0.03)
    assert s.state is SessionState.STREAMING and s.outgoing() == [MODE_31]


def test_decode_errors_are_counted_never_raised() -> None:
    s = WiimoteSession(0)
    s.start(0.0)
    for data in [b"", b"\x00", b"\x31\x00", b"\x21\x00\x00\x50\x00\xfa\x00"]:
        assert s.receive(data, 0.01) == []
    assert s.receive(b"\x31" + bytes(6), 0.01) == []  # padded: a report (not calibrated yet)
    u = s.stats.unusable
    assert (u["short"], u["unknown_id"], sum(u.values())) == (3, 1, 4)
    assert s.stats.reports_by_id[0x31] == 2 and s.stats.reports_by_id[0x21] == 1


# ---------------------------------------------------------------------------------------------
# status reports and hot-plug


def test_nunchuk_plugged_mid_stream() -> None:
    remote = FakeRemote()
    h = bring_up(remote)
    h.run_for(0.05)
    n = len(h.sent)
    remote.plug_nunchuk(h.t)
    h.run_until(lambda: h.session.mode == 0x35)
    assert h.sent[n:] == [MODE_31, EXT_INIT1, EXT_INIT2, READ_EXT_ID, READ_EXT_CAL, MODE_35]
    assert h.of(ExtensionChanged) == [ExtensionChanged(ExtensionKind.NUNCHUK)]
    h.run_for(0.05)
    assert any(e.sensor == "nunchuk" for e in h.of(AccelSample))
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_nunchuk_unplugged_mid_stream() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
    h = bring_up(remote)
    h.run_for(0.05)
    n = len(h.sent)
    remote.unplug(h.t)
    h.run_for(0.05)
    assert h.sent[n:] == [MODE_31]
    s = h.session
    assert s.extension is ExtensionKind.NONE and s.nunchuk_calibration is None
    assert h.of(ExtensionChanged)[-1] == ExtensionChanged(ExtensionKind.NONE)
    assert h.of(Streaming)[-1] == Streaming(0x31)
    n_nunchuk = len([e for e in h.of(AccelSample) if e.sensor == "nunchuk"])
    h.run_for(0.05)
    assert len([e for e in h.of(AccelSample) if e.sensor == "nunchuk"]) == n_nunchuk


def test_mode_is_resent_after_every_status_report() -> None:
    h = bring_up(FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}))
    n = len(h.sent)
    for i in range(5):
        ev = h.feed(status(True, battery=0x80 - i))
        assert ev == [BatteryStatus(0x80 - i, (0x80 - i) / 0xC8, False)]
    assert [out for out in h.sent[n:] if out[0] == 0x12] == [MODE_35] * 5
    assert h.session.battery == BatteryStatus(0x7C, 0x7C / 0xC8, False)


def test_status_during_bring_up_does_not_break_it() -> None:
    sent_status = False

    def override(out: bytes, n: int) -> list[bytes] | None:
        nonlocal sent_status
        if out in (READ_CAL, READ_EXT_ID) and not sent_status:
            sent_status = out == READ_EXT_ID
            # an unsolicited/duplicate 0x20 just before the real reply
            return [status(True), *remote._answer(out)]
        return None

    remote = FakeRemote(
        extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}, override=override
    )
    h = bring_up(remote)
    assert h.sent == [
        RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL,
        EXT_INIT1, EXT_INIT2, READ_EXT_ID, READ_EXT_CAL, MODE_35,
    ]
    assert h.session.extension is ExtensionKind.NUNCHUK


def test_extension_flag_appearing_during_calibration_read_is_used() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        if out == READ_CAL:
            remote.extension = True
            return [status(True), *remote._answer(out)]
        return None

    remote = FakeRemote(ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}, override=override)
    h = bring_up(remote)
    assert h.sent[-1] == MODE_35 and EXT_INIT1 in h.sent


def test_unplug_during_extension_sequence_aborts_it() -> None:
    def override(out: bytes, n: int) -> list[bytes] | None:
        if out == READ_EXT_ID:
            remote.extension = False
            # the unplug status overtakes the (now stale) id reply
            return [status(False), read_reply(0x00FA, NUNCHUK_ID)]
        return None

    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID}, override=override)
    h = bring_up(remote)
    h.run_for(0.05)
    assert h.sent[-1] == MODE_31 and READ_EXT_CAL not in h.sent
    assert h.session.extension is ExtensionKind.NONE
    assert h.session.stats.unusable["unmatched"] == 0  # the stale reply was swallowed
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_quick_unplug_replug_waits_for_the_abandoned_request() -> None:
    first = True

    def override(out: bytes, n: int) -> list[bytes] | None:
        nonlocal first
        if out == READ_EXT_ID and first:
            first = False
            # unplug + replug overtake the id reply; that reply still occupies the request slot
            remote.pending.append((h.t + 0.001, status(False)))
            remote.pending.append((h.t + 0.002, status(True)))
            remote.pending.append((h.t + 0.050, read_reply(0x00FA, NUNCHUK_ID)))
            return []
        return None

    remote = FakeRemote(
        extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}, override=override
    )
    h = Harness(WiimoteSession(0), remote)
    h.start()
    h.run_until(lambda: h.session.mode == 0x35)
    tail = h.sent[h.sent.index(READ_EXT_ID) + 1 :]
    assert tail == [MODE_31, MODE_31, EXT_INIT1, EXT_INIT2, READ_EXT_ID, READ_EXT_CAL, MODE_35]
    t_init = [t for (d, t, data) in h.log if d == "out" and data == EXT_INIT1]
    assert t_init[1] - t_init[0] >= 0.050  # not before the stale reply came back
    assert_one_memory_request_in_flight(h.log, TIMEOUT_S)


def test_nunchuk_not_ready_calibration_is_re_read() -> None:
    reads = 0

    def override(out: bytes, n: int) -> list[bytes] | None:
        nonlocal reads
        if out == READ_EXT_CAL:
            reads += 1
            if reads <= 2:
                return [read_reply(0x0020, b"\xff" * 16)]
        return None

    remote = FakeRemote(
        extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL}, override=override
    )
    h = bring_up(remote)
    assert h.sent.count(READ_EXT_CAL) == 3 and h.sent[-1] == MODE_35
    ts = [t for (d, t, data) in h.log if d == "out" and data == READ_EXT_CAL]
    assert ts[1] - ts[0] >= 0.1 - 1e-9  # waited before re-reading
    cal = h.session.nunchuk_calibration
    assert cal is not None and cal.source == "nunchuk"


def test_nunchuk_never_ready_falls_back_to_defaults() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: b"\xff" * 16})
    h = bring_up(remote)
    assert h.sent.count(READ_EXT_CAL) == 4 and h.sent[-1] == MODE_35
    cal = h.session.nunchuk_calibration
    assert cal is not None and cal.source == "default" and cal.one_g == DEFAULT_NUNCHUK.one_g


def test_motionplus_passthrough_is_reported_and_not_decoded() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: bytes.fromhex("00 00 a4 20 05 05")})
    h = bring_up(remote)
    kind = ExtensionKind.MOTIONPLUS_NUNCHUK_PASSTHROUGH
    assert h.of(ExtensionChanged) == [ExtensionChanged(kind)]
    assert h.sent[-1] == MODE_31 and READ_EXT_CAL not in h.sent
    h.feed(core_accel_ext((531, 520, 636), nunchuk_bytes((600, 600, 600))))
    assert not [e for e in h.of(AccelSample) if e.sensor == "nunchuk"]


def test_extension_id_all_ff_is_re_read_then_not_ready() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: b"\xff" * 6})
    h = bring_up(remote)
    assert h.sent.count(READ_EXT_ID) == 4 and h.sent[-1] == MODE_31
    assert h.of(ExtensionRetry) == [ExtensionRetry(1, 0.1, "not_ready")]
    h.run_for(12.0)
    assert h.session.extension is ExtensionKind.NOT_READY and h.of(ExtensionGaveUp)


# ---------------------------------------------------------------------------------------------
# timers


def test_periodic_status_request() -> None:
    h = bring_up(status_interval_s=10.0)
    h.remote.stream_period_s = 0.02  # 2 report periods: faster test, no silent-stream re-send
    h.run_for(35.0)
    assert h.sent.count(STATUS_REQ) == 1 + 3
    # every periodic 0x20 reply was followed by the mode, and nothing else re-sent it
    replies = [i for i, (d, _t, data) in enumerate(h.log) if d == "in" and data[0] == 0x20]
    assert len(replies) == 4
    for i in replies[1:]:
        assert next(data for d, _t, data in h.log[i:] if d == "out") == MODE_31
    assert h.sent.count(MODE_31) == 1 + 3
    assert not h.of(LinkStale)


def test_watchdog_stale_recovered_and_reconnect() -> None:
    h = bring_up()
    h.run_for(0.1)
    assert not h.of(LinkStale)
    h.remote.streaming = False
    h.run_for(0.5)
    stale = h.of(LinkStale)
    assert len(stale) == 1 and stale[0].gap_s > 0.2 and stale[0].gap_s < 0.21
    h.remote.streaming = True
    h.run_for(0.05)
    rec = h.of(LinkRecovered)
    assert len(rec) == 1 and rec[0].gap_s > 0.2
    h.remote.streaming = False
    h.run_for(3.0)
    assert len(h.of(LinkStale)) == 2
    reconnect = h.of(ReconnectNeeded)
    assert len(reconnect) == 1 and 2.0 < reconnect[0].gap_s < 2.01


def test_restart_after_reconnect_runs_the_bring_up_again() -> None:
    h = bring_up()
    h.remote.streaming = False
    h.run_for(2.5)
    assert h.of(ReconnectNeeded)
    h.remote.streaming = True
    h.sent.clear()
    h.start()
    h.run_until(lambda: h.session.state is SessionState.STREAMING)
    assert h.sent == [RESET, bytes([0x11, 0x10]), STATUS_REQ, READ_CAL, MODE_31]


# ---------------------------------------------------------------------------------------------
# rumble and device filtering


def test_rumble_bit_in_every_report() -> None:
    remote = FakeRemote(extension=True, ext_regs={0xA400FA: NUNCHUK_ID, 0xA40020: NUNCHUK_CAL})
    h = Harness(WiimoteSession(2, rumble=True), remote)
    h.start()
    h.run_until(lambda: h.session.state is SessionState.STREAMING)
    assert len(h.sent) == 9
    assert all(out[1] & 0x01 for out in h.sent)
    assert h.sent[0] == bytes([0x12, 0x01, 0x30]) and h.sent[-1] == bytes([0x12, 0x05, 0x35])
    h.session.set_rumble(False)
    assert h.session.outgoing() == [bytes([0x10, 0x00])]
    n = len(h.sent)
    h.feed(status(True, leds=0b0100))  # not asked for: the mode, and the id is checked again
    assert h.sent[n:] == [MODE_35, READ_EXT_ID]
    h.feed(status(True, leds=0b0001))  # hid-wiimote lit LED1 at probe: slot 2's LED again
    assert bytes([0x11, 0x40]) in h.sent[n + 2:]


@pytest.mark.parametrize(
    ("product", "name", "expected"),
    [
        (0x0306, "Nintendo RVL-CNT-01", True),
        (0x0330, "Nintendo RVL-CNT-01-TR", True),
        (0x0330, "Nintendo RVL-CNT-01-UC", False),
        (0x0306, "Nintendo RVL-WBC-01", False),
        (0x0330, "", True),
        (0x1234, "Nintendo RVL-CNT-01", False),
    ],
)
def test_is_wii_remote(product: int, name: str, expected: bool) -> None:
    assert is_wii_remote(product, name) is expected


def test_session_refuses_a_wii_u_pro_controller() -> None:
    with pytest.raises(ValueError):
        WiimoteSession(0, product_id=0x0330, name="Nintendo RVL-CNT-01-UC")
    WiimoteSession(0, product_id=0x0330, name="Nintendo RVL-CNT-01-TR")


# ---------------------------------------------------------------------------------------------
# reply matching details (the second master's side is in test_second_master.py)


def _at_extension_id_read() -> WiimoteSession:
    s = WiimoteSession(0)
    s.start(0.0)
    for t, data in [(0.01, status(True)), (0.02, read_reply(0x0016, XWIIMOTE_CAL)),
                    (0.03, ack()), (0.04, ack())]:
        s.receive(data, t)
    assert s.outgoing()[-1] == READ_EXT_ID and s.state is SessionState.READING_EXTENSION_ID
    return s


def test_a_longer_chunk_than_asked_is_cut_to_the_request() -> None:
    s = _at_extension_id_read()
    s.receive(read_reply(0x00FA, NUNCHUK_ID + b"\x5a" * 10), 0.05)  # a clone answers 16 bytes
    assert s.extension is ExtensionKind.NUNCHUK and s.outgoing() == [READ_EXT_CAL]


def test_a_shorter_reply_at_our_address_is_someone_elses() -> None:
    s = _at_extension_id_read()
    s.receive(read_reply(0x00FA, NUNCHUK_ID[:2]), 0.05)
    assert s.stats.foreign == {"size": 1} and s.memory_request_in_flight
    s.receive(read_reply(0x00FA, NUNCHUK_ID), 0.06)
    assert s.extension is ExtensionKind.NUNCHUK


def test_busy_as_real_remotes_send_it_is_retried() -> None:
    s = _at_extension_id_read()
    s.receive(bytes([0x22, 0x00, 0x00, 0x17, 0x04]), 0.05)  # "22 .. 17 04": read refused, busy
    assert not s.memory_request_in_flight and s.outgoing() == []
    s.poll(0.05 + 0.049)
    assert s.outgoing() == []
    s.poll(0.05 + 0.051)
    assert s.outgoing() == [READ_EXT_ID] and s.stats.retries == 1


def test_foreign_replies_and_mode_re_sends_are_debug_notices() -> None:
    from wiimocapd.controller import Notice
    from wiimocapd.wiimote.session import ForeignReply, ModeReasserted

    s = _at_extension_id_read()
    (ev,) = s.receive(ack(), 0.05)  # a write ack while we read
    assert isinstance(ev, ForeignReply) and isinstance(ev, Notice) and ev.level == "debug"
    assert ev.event == "foreign_reply" and ev.fields() == {"report": "0x22",
                                                           "why": "not_our_request"}
    note = ModeReasserted(0x35, 0x30)
    assert note.fields() == {"mode": "0x35", "seen": "0x30"} and note.level == "debug"


def test_session_factory_takes_the_devices_identity() -> None:
    import dataclasses

    from wiimocapd.wiimote.identity import wiimote_info

    s = WiimoteSession.for_device(3, wiimote_info(plus=True), stale_after_s=0.5)
    assert (s.slot, s.product_id, s.stale_after_s) == (3, 0x0330, 0.5)
    pro = dataclasses.replace(wiimote_info(plus=True), name="Nintendo RVL-CNT-01-UC")
    with pytest.raises(ValueError, match="not a Wii Remote"):
        WiimoteSession.for_device(0, pro)
