"""WiimoteSession beside a second master (the kernel's hid-wiimote) and against clones.

Each test is one thing that stopped a real user (issue 18), driven with byte literals: foreign
replies at our addresses, a foreign reporting mode, an extension that needs several tries, a
MotionPlus mapped over the Nunchuk, reports padded to 22 bytes. Only the session's long-standing
API is used, so the file also runs against older code (and fails there).
"""

from __future__ import annotations

from collections.abc import Callable

from virtual_clock import VirtualClockLoop

from wiimocapd.wiimote.calibration import encode_nunchuk_calibration
from wiimocapd.wiimote.extension import ExtensionKind
from wiimocapd.wiimote.session import AccelSample, SessionState, WiimoteSession

XWIIMOTE_CAL = bytes.fromhex("84 82 86 30 9f 9d 9f 02 40 2e")  # PROTOCOL §1.6
NUNCHUK_ID = bytes.fromhex("00 00 a4 20 00 00")
MOTIONPLUS_INACTIVE_ID = bytes.fromhex("00 00 a6 20 00 05")  # read at 0xA600FA [K]
PASSTHROUGH_ID = bytes.fromhex("00 00 a4 20 05 05")  # M+ mapped, Nunchuk pass-through [K]
NUNCHUK_CAL = encode_nunchuk_calibration((512, 516, 520), (716, 720, 724))

EXT_INIT1 = bytes([0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55] + [0] * 15)
READ_EXT_ID = bytes([0x17, 0x04, 0xA4, 0x00, 0xFA, 0x00, 0x06])
MODE_31 = bytes([0x12, 0x04, 0x31])
MODE_35 = bytes([0x12, 0x04, 0x35])
# what hid-wiimote's requests get back from a first-generation remote without MotionPlus
KERNEL_MP_WRITE_NACK = bytes([0x22, 0x00, 0x00, 0x16, 0x07])  # 0x55 -> 0xA600F0
KERNEL_MP_READ_NACK = bytes([0x21, 0x00, 0x00, 0xF7, 0x00, 0xFA]) + bytes(16)  # read 0xA600FA


def status(ext: bool = True, leds: int = 0x1) -> bytes:
    return bytes([0x20, 0x00, 0x00, (leds << 4) | (0x02 if ext else 0), 0x00, 0x00, 0xC8])


def read_reply(address: int, data: bytes, error: int = 0) -> bytes:
    se = ((max(len(data), 1) - 1) << 4) | error
    return bytes([0x21, 0x00, 0x00, se, (address >> 8) & 0xFF, address & 0xFF]) + data.ljust(
        16, b"\x00")


def ack(error: int = 0) -> bytes:
    return bytes([0x22, 0x00, 0x00, 0x16, error])


def nunchuk_bytes(raw: tuple[int, int, int]) -> bytes:
    x, y, z = raw
    return bytes([0x80, 0x80, x >> 2, y >> 2, z >> 2,
                  ((z & 3) << 6) | ((y & 3) << 4) | ((x & 3) << 2) | 0x03])


def report_35(nunchuk: bytes = nunchuk_bytes((512, 516, 724))) -> bytes:
    return bytes([0x35, 0x00, 0x00, 531 >> 2, 520 >> 2, 638 >> 2]) + nunchuk + bytes(10)


class Remote:
    """A genuine remote with a Nunchuk, answering each request ``latency_s`` later; ``hook``
    may replace the replies to one request (``hook(out, t)`` -> list or None)."""

    def __init__(self, hook: Callable[[bytes, float], list[bytes] | None] | None = None,
                 pad: int | None = None, ext_id: Callable[[float], bytes] = lambda t: NUNCHUK_ID
                 ) -> None:
        self.hook, self.pad, self.ext_id = hook, pad, ext_id
        self.mode: int | None = None
        self.pending: list[tuple[float, bytes]] = []
        self.next_data_t = 0.0

    def answer(self, out: bytes, t: float) -> list[bytes]:
        replies = self.hook(out, t) if self.hook else None
        if replies is not None:
            return replies
        if out[0] == 0x15:
            return [status(True)]
        if out[0] == 0x12:
            self.mode = out[2] if out[1] & 0x04 else None
            return []
        if out[0] == 0x16:
            return [ack()]
        if out[0] == 0x17:
            address = int.from_bytes(out[2:5], "big")
            if address == 0x0016:
                return [read_reply(0x0016, XWIIMOTE_CAL)]
            if address == 0xA400FA:
                return [read_reply(0x00FA, self.ext_id(t))]
            if address == 0xA40020:
                return [read_reply(0x0020, NUNCHUK_CAL)]
        return []

    def due(self, t: float) -> list[bytes]:
        ready = [d for td, d in self.pending if td <= t]
        self.pending = [(td, d) for td, d in self.pending if td > t]
        if self.mode is not None and t >= self.next_data_t:
            self.next_data_t = t + 0.01
            ready.append(report_35() if self.mode == 0x35 else bytes([0x31]) + report_35()[1:6])
        return [r.ljust(self.pad, b"\x00") if self.pad else r for r in ready]


class Rig(VirtualClockLoop):
    """A session and a Remote on a 2 ms virtual clock; ``sent`` and ``events`` logged."""

    def __init__(self, remote: Remote | None = None) -> None:
        self.remote = remote or Remote()
        self.session = WiimoteSession(0)
        self.t, self.dt = 0.0, 0.002
        self.sent: list[tuple[float, bytes]] = []
        self.events: list[object] = []
        self.session.start(self.t)
        self._drain()

    def _drain(self) -> None:
        for out in self.session.outgoing():
            self.sent.append((self.t, out))
            for r in self.remote.answer(out, self.t):
                self.remote.pending.append((self.t + 0.004, r))

    def feed(self, data: bytes) -> None:
        self.events += self.session.receive(data, self.t)
        self._drain()

    def nunchuk_samples(self) -> int:
        return sum(isinstance(e, AccelSample) and e.sensor == "nunchuk" for e in self.events)

    def sends(self, data: bytes) -> list[float]:
        return [t for t, out in self.sent if out == data]


def in_flight(rig: Rig, request: bytes) -> None:
    """Run until ``request`` has been sent and is waiting for its reply."""
    rig.run_until(lambda: any(out == request for _t, out in rig.sent))


def has_nunchuk(rig: Rig) -> bool:
    return rig.session.extension is ExtensionKind.NUNCHUK and rig.session.mode == 0x35


# --- replies that are not ours -----------------------------------------------------------------


def test_hid_wiimotes_nack_at_the_id_address_does_not_drop_the_nunchuk() -> None:
    # hid-wiimote polls 0xA600FA every 4 s; without a MotionPlus the reply is error 7 at 0x00FA,
    # the low address of our extension id read too
    rig = Rig()
    in_flight(rig, READ_EXT_ID)
    rig.feed(KERNEL_MP_READ_NACK)
    rig.run_for(3.0)
    assert has_nunchuk(rig) and rig.nunchuk_samples() > 100


def test_the_motionplus_answering_its_own_read_is_not_our_extension_id() -> None:
    # a -TR's inactive MotionPlus answers hid-wiimote's read of 0xA600FA at 0x00FA, size 6
    rig = Rig()
    in_flight(rig, READ_EXT_ID)
    rig.feed(read_reply(0x00FA, MOTIONPLUS_INACTIVE_ID))
    rig.run_for(1.0)
    assert has_nunchuk(rig) and rig.nunchuk_samples() > 50


def test_hid_wiimotes_write_nack_during_our_init_write_is_retried() -> None:
    # its 0x55 -> 0xA600F0 is refused with "22 .. 16 07" while our 0x55 -> 0xA400F0 waits
    rig = Rig()
    in_flight(rig, EXT_INIT1)
    rig.feed(KERNEL_MP_WRITE_NACK)
    rig.run_for(3.0)
    assert has_nunchuk(rig) and rig.nunchuk_samples() > 100


# --- the reporting mode ------------------------------------------------------------------------


def test_a_report_in_a_mode_we_did_not_ask_for_resends_ours_at_once() -> None:
    rig = Rig()
    rig.run_until(lambda: has_nunchuk(rig))
    rig.run_for(0.5)
    for foreign in (bytes([0x30, 0x00, 0x00]), bytes([0x31, 0, 0, 0x84, 0x82, 0x9f]),
                    bytes([0x34, 0x00, 0x00]) + nunchuk_bytes((512, 516, 724)) + bytes(13)):
        n = len(rig.sent)
        rig.feed(foreign)  # hid-wiimote's own 0x12 (0x30/0x31/0x34) took effect
        assert [out for _t, out in rig.sent[n:]] == [MODE_35], foreign.hex()
        rig.run_for(0.1)


def test_a_silent_stream_gets_the_mode_again_before_it_goes_stale() -> None:
    # hid-wiimote's 0x12 is non-continuous; in 0x30 a remote then sends nothing at all
    rig = Rig()
    rig.run_until(lambda: has_nunchuk(rig))
    rig.run_for(0.5)
    rig.remote.mode = None
    t0 = rig.t
    rig.run_for(0.15)
    resent = [t for t in rig.sends(MODE_35) if t > t0]
    assert resent and resent[0] - t0 < 0.1  # well before the 0.2 s watchdog
    rig.run_for(0.5)
    assert rig.session.state is SessionState.STREAMING and rig.remote.mode == 0x35


# --- extension init ----------------------------------------------------------------------------


def test_extension_init_survives_nine_refused_attempts() -> None:
    refused = [0]

    def hook(out: bytes, t: float) -> list[bytes] | None:
        if out == EXT_INIT1 and refused[0] < 9:
            refused[0] += 1
            return [ack(7)]  # a loose plug NACKs the write
        return None

    rig = Rig(Remote(hook))
    rig.run_for(10.0)
    assert refused[0] == 9 and has_nunchuk(rig) and rig.nunchuk_samples() > 100


def test_extension_init_tries_at_least_ten_times_over_five_seconds() -> None:
    rig = Rig(Remote(lambda out, t: [ack(7)] if out == EXT_INIT1 else None))
    rig.run_for(15.0)
    tries = rig.sends(EXT_INIT1)
    assert len(tries) >= 10 and tries[-1] - tries[0] >= 5.0
    assert rig.session.mode == 0x31 and rig.session.state is SessionState.STREAMING


def test_a_half_inserted_nunchuk_reading_ff_is_initialised_once_it_answers() -> None:
    rig = Rig(Remote(ext_id=lambda t: b"\xff" * 6 if t < 2.0 else NUNCHUK_ID))
    rig.run_for(6.0)
    assert has_nunchuk(rig) and rig.nunchuk_samples() > 100


def test_a_later_status_report_retries_a_failed_extension() -> None:
    broken = [True]
    rig = Rig(Remote(lambda out, t: [ack(7)] if out == EXT_INIT1 and broken[0] else None))
    rig.run_for(15.0)  # every attempt refused
    assert rig.session.extension is not ExtensionKind.NUNCHUK
    broken[0] = False
    rig.feed(status(True))  # the extension flag is still set
    rig.run_for(1.0)
    assert has_nunchuk(rig)


# --- MotionPlus pass-through -------------------------------------------------------------------


def test_passthrough_frames_are_not_decoded_as_nunchuk_data() -> None:
    # somebody maps the MotionPlus over the Nunchuk (hid-wiimote does for an open M+ input node):
    # no flag change, only a status report; afterwards the extension bytes are M+ frames
    ids = [NUNCHUK_ID]
    rig = Rig(Remote(ext_id=lambda t: ids[0]))
    rig.run_until(lambda: has_nunchuk(rig))
    rig.run_for(0.5)
    ids[0] = PASSTHROUGH_ID
    rig.feed(status(True))
    rig.run_for(0.2)
    assert rig.session.extension is ExtensionKind.MOTIONPLUS_NUNCHUK_PASSTHROUGH
    n = rig.nunchuk_samples()
    mp_frame = bytes([0x35, 0, 0, 0x84, 0x82, 0x9f, 0x10, 0x20, 0x30, 0x41, 0x52, 0x63]) + bytes(10)
    rig.feed(mp_frame)  # E5 bit 1 set: MotionPlus data [K handler_ext]
    assert rig.nunchuk_samples() == n and rig.session.mode == 0x31


# --- clones ------------------------------------------------------------------------------------


def test_a_clone_padding_every_report_to_22_bytes_streams_with_its_nunchuk() -> None:
    rig = Rig(Remote(pad=22))
    rig.run_for(1.0)
    assert has_nunchuk(rig) and rig.nunchuk_samples() > 50
