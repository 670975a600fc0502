"""SimulatedWiimote, checked against raw bytes from PROTOCOL.md §1 (no host decoder involved)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from wiimocapd.errors import TransportError
from wiimocapd.transports.base import MonotonicClock, TimedReport, Transport, VirtualClock
from wiimocapd.transports.simulated import SimulatedWiimote
from wiimocapd.transports.wiimote_hardware import (
    EEPROM_SIZE,
    NUNCHUK_ONE_G_RAW,
    NUNCHUK_ZERO_RAW,
    accel_calibration_block,
    nunchuk_calibration_block,
)

EEPROM_CAL = bytes.fromhex("848286309f9d9f02402e")  # xwiimote dump, PROTOCOL §1.6
WM_ZERO, WM_ONE = (531, 520, 536), (636, 628, 638)

INIT_F0 = bytes([0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55]) + bytes(15)  # PROTOCOL §1.7
INIT_FB = bytes([0x16, 0x04, 0xA4, 0x00, 0xFB, 0x01, 0x00]) + bytes(15)
READ_ID = bytes([0x17, 0x04, 0xA4, 0x00, 0xFA, 0x00, 0x06])
READ_NC_CAL = bytes([0x17, 0x04, 0xA4, 0x00, 0x20, 0x00, 0x10])
READ_WM_CAL = bytes([0x17, 0x00, 0x00, 0x00, 0x16, 0x00, 0x0A])


# --- tiny local decoders (PROTOCOL §1.4, §1.5, §1.7) ---------------------------------------------


def accel10(report: bytes) -> tuple[int, int, int]:
    """Wii Remote accel from a 0x31/0x35 report ``[id, payload...]`` (§1.5)."""
    p = report[1:]
    return (
        (p[2] << 2) | ((p[0] >> 5) & 3),
        (p[3] << 2) | ((p[1] >> 4) & 2),
        (p[4] << 2) | ((p[1] >> 5) & 2),
    )


def nunchuk10(e: bytes) -> tuple[tuple[int, int, int], bool, bool]:
    """Nunchuk accel and (Z, C) pressed from the first 6 ext bytes (§1.7)."""
    acc = ((e[2] << 2) | ((e[5] >> 2) & 3), (e[3] << 2) | ((e[5] >> 4) & 3),
           (e[4] << 2) | ((e[5] >> 6) & 3))  # fmt: skip
    return acc, not e[5] & 1, not e[5] & 2


def sim_and_clock(**kw: object) -> tuple[SimulatedWiimote, VirtualClock]:
    clock = VirtualClock(1000.0)
    return SimulatedWiimote(clock=clock, **kw), clock  # type: ignore[arg-type]


def collect(sim: SimulatedWiimote, clock: VirtualClock, duration_s: float) -> list[TimedReport]:
    """Everything that arrives within ``duration_s`` of virtual time."""
    end = clock.now() + duration_s
    out = []
    while clock.now() < end:
        r = sim.read(end - clock.now())
        if r is not None:
            out.append(r)
    return out


def ask(
    sim: SimulatedWiimote, clock: VirtualClock, data: bytes, timeout_s: float = 0.1
) -> list[bytes]:
    """Write one report and return the non-data replies (0x20..0x22) within ``timeout_s``."""
    sim.write(data)
    return [r.data for r in collect(sim, clock, timeout_s) if r.data[0] < 0x30]


def init_nunchuk(sim: SimulatedWiimote, clock: VirtualClock) -> None:
    assert ask(sim, clock, INIT_F0) == [bytes.fromhex("2200001600")]
    assert ask(sim, clock, INIT_FB) == [bytes.fromhex("2200001600")]


# --- identity -----------------------------------------------------------------------------------


def test_identity_and_protocol() -> None:
    sim = SimulatedWiimote(index=2)
    assert isinstance(sim, Transport)
    assert sim.info.name == "Nintendo RVL-CNT-01" and sim.info.product_id == 0x0306
    assert (sim.info.vendor_id, sim.info.bus, sim.info.path) == (0x057E, 5, "sim://2")
    assert sim.info.serial.startswith("00:1F:32:")
    tr = SimulatedWiimote(plus=True, serial="00:1F:32:12:34:56")
    assert tr.info.name == "Nintendo RVL-CNT-01-TR" and tr.info.product_id == 0x0330
    assert tr.info.serial == "00:1F:32:12:34:56" and tr.motionplus  # built-in MotionPlus


def test_silent_at_power_up() -> None:
    sim, clock = sim_and_clock()
    assert sim.read(0.5) is None and clock.now() == pytest.approx(1000.5)
    assert sim.mode == 0x30 and not sim.continuous


# --- 0x15 / 0x11 / 0x10 -------------------------------------------------------------------------


def test_status_request() -> None:
    sim, clock = sim_and_clock(battery_raw=0xA5)
    assert ask(sim, clock, bytes([0x15, 0x00])) == [bytes.fromhex("2000000200 00a5")]
    assert ask(sim, clock, bytes([0x11, 0x10 | 0x02])) == [bytes.fromhex("2200001100")]  # ack
    assert ask(sim, clock, bytes([0x11, 0x80])) == []  # no ack bit, no ack
    sim.buttons = 0x0808  # Up + A
    assert ask(sim, clock, bytes([0x15, 0x00])) == [bytes.fromhex("200808820000a5")]
    bare, bclock = sim_and_clock(nunchuk=False)
    assert ask(bare, bclock, bytes([0x15, 0x00])) == [bytes.fromhex("200000000000c8")]


def test_rumble_bit_in_every_report() -> None:
    sim, clock = sim_and_clock()
    sim.write(bytes([0x10, 0x01]))
    assert sim.rumble
    assert ask(sim, clock, bytes([0x11, 0x10])) == [] and not sim.rumble  # any report clears it
    assert ask(sim, clock, bytes([0x10, 0x03])) == []  # rumble is never acknowledged


def test_other_output_reports_accepted() -> None:
    sim, clock = sim_and_clock()
    for rid in (0x13, 0x14, 0x19, 0x1A):
        assert ask(sim, clock, bytes([rid, 0x06])) == [bytes([0x22, 0, 0, rid, 0])]
    assert ask(sim, clock, bytes([0x18, 0x00]) + bytes(20)) == []
    status = ask(sim, clock, bytes([0x15, 0x00]))[0]
    assert status[3] & 0x0C == 0x0C  # IR and speaker flags
    assert ask(sim, clock, bytes([0x55, 0x00])) == []  # unknown id: ignored
    assert ask(sim, clock, bytes([0x12, 0x04])) == [] and sim.mode == 0x30  # too short: ignored
    assert ask(sim, clock, b"") == []
    assert sim.written[-3:] == [bytes([0x55, 0x00]), bytes([0x12, 0x04]), b""]


# --- 0x17 memory reads --------------------------------------------------------------------------


def test_read_eeprom_calibration_exact_bytes() -> None:
    sim, clock = sim_and_clock()
    replies = ask(sim, clock, READ_WM_CAL)
    assert replies == [bytes.fromhex("21000090 0016") + EEPROM_CAL + bytes(6)]


def test_read_multi_chunk() -> None:
    sim, clock = sim_and_clock()
    t0 = clock.now()
    sim.write(bytes([0x17, 0x00, 0x00, 0x00, 0x05, 0x00, 0x25]))  # 37 bytes from 0x0005
    got = [r for r in collect(sim, clock, 0.1) if r.data[0] == 0x21]
    assert [r.data[3] for r in got] == [0xF0, 0xF0, 0x40]  # size-1 nibbles 15, 15, 4
    assert [(r.data[4] << 8) | r.data[5] for r in got] == [0x0005, 0x0015, 0x0025]
    data = b"".join(r.data[6:22] for r in got)
    assert data[:37] == bytes(sim.eeprom[5:42]) and data[37:] == bytes(11)  # zero padded
    dts = [r.t - t0 for r in got]
    assert 0.002 < dts[0] < 0.02 and all(b > a for a, b in zip(dts, dts[1:]))


def test_read_errors() -> None:
    sim, clock = sim_and_clock(nunchuk=False)
    # error 8: EEPROM out of range, whole request refused even if its start is readable
    assert ask(sim, clock, bytes([0x17, 0, 0x00, 0x17, 0x00, 0, 1])) == [
        bytes.fromhex("2100 00f8 1700") + bytes(16)
    ]
    assert ask(sim, clock, bytes([0x17, 0, 0x00, 0x16, 0xF8, 0, 0x10])) == [
        bytes.fromhex("2100 00f8 16f8") + bytes(16)
    ]
    # error 7: no extension at 0xA4, no MotionPlus at 0xA6
    assert ask(sim, clock, READ_ID) == [bytes.fromhex("2100 00f7 00fa") + bytes(16)]
    assert ask(sim, clock, bytes([0x17, 0x04, 0xA6, 0x00, 0xFA, 0x00, 0x06]))[0][3] == 0xF7
    assert ask(sim, clock, bytes([0x17, 0x0C, 0xA4, 0x00, 0xFA, 0x00, 0x06]))[0][3] == 0xF6
    assert ask(sim, clock, bytes([0x17, 0, 0, 0, 0, 0, 0])) == []  # size 0: ignored


def test_read_motionplus_id_when_present() -> None:
    sim, clock = sim_and_clock(motionplus=True)
    replies = ask(sim, clock, bytes([0x17, 0x04, 0xA6, 0x00, 0xFA, 0x00, 0x06]))
    assert replies == [bytes.fromhex("2100 0050 00fa 0000a6200005") + bytes(10)]


def test_eeprom_mirrors_every_64k() -> None:
    sim, clock = sim_and_clock()
    replies = ask(sim, clock, bytes([0x17, 0x00, 0x01, 0x00, 0x16, 0x00, 0x0A]))
    assert replies == [bytes.fromhex("21000090 0016") + EEPROM_CAL + bytes(6)]


def test_busy_while_a_read_is_answered() -> None:
    sim, clock = sim_and_clock()
    sim.write(bytes([0x17, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40]))  # 4 chunks, several ms
    sim.write(READ_WM_CAL)  # second read in flight → error 4
    sim.write(INIT_F0)  # a write too
    replies = [r.data for r in collect(sim, clock, 0.1) if r.data[0] < 0x30]
    # real remotes refuse the read with a 0x22 for report 0x17, error 4 (issue 18), not a 0x21
    assert bytes.fromhex("2200001704") in replies and bytes.fromhex("2200001604") in replies
    assert not [d for d in replies if d[0] == 0x21 and d[3] & 0x0F == 4]
    chunks = [d for d in replies if d[0] == 0x21 and d[3] & 0x0F == 0]
    assert [(d[4] << 8) | d[5] for d in chunks] == [0x00, 0x10, 0x20, 0x30]  # first read intact
    assert ask(sim, clock, READ_WM_CAL)[0][3] == 0x90  # idle again: the retry works


def test_data_reports_pause_during_a_read() -> None:
    sim, clock = sim_and_clock()
    sim.write(bytes([0x12, 0x04, 0x31]))
    collect(sim, clock, 0.1)
    sim.write(bytes([0x17, 0x00, 0x00, 0x00, 0x00, 0x01, 0x00]))  # 16 chunks ≈ 25 ms
    got = collect(sim, clock, 0.2)
    idx = [i for i, r in enumerate(got) if r.data[0] == 0x21]
    assert len(idx) == 16
    assert all(got[i].data[0] == 0x21 for i in range(idx[0], idx[-1] + 1))
    assert sum(r.data[0] == 0x31 for r in got[idx[-1] :]) > 10  # resumes afterwards


def test_reply_loss_and_retry() -> None:
    sim, clock = sim_and_clock(reply_loss=1.0)
    assert ask(sim, clock, READ_WM_CAL) == []  # the reply never arrives
    sim.reply_loss = 0.0
    assert ask(sim, clock, READ_WM_CAL)[0][3] == 0x90  # and the device is not stuck busy


# --- 0x16 memory writes -------------------------------------------------------------------------


def test_write_ack_and_read_back() -> None:
    sim, clock = sim_and_clock(nunchuk=False)
    write = bytes([0x16, 0x00, 0x00, 0x01, 0x00, 0x03, 0xAA, 0xBB, 0xCC]) + bytes(13)
    assert ask(sim, clock, write) == [bytes.fromhex("2200001600")]
    assert ask(sim, clock, bytes([0x17, 0, 0, 0x01, 0x00, 0, 3]))[0][6:9] == b"\xaa\xbb\xcc"
    assert ask(sim, clock, INIT_F0) == [bytes.fromhex("2200001607")]  # no extension: NACK
    oob = bytes([0x16, 0x00, 0x00, 0x16, 0xFF, 0x02, 1, 2]) + bytes(14)
    assert ask(sim, clock, oob) == [bytes.fromhex("2200001608")]
    assert ask(sim, clock, bytes([0x16, 0, 0, 0, 0, 0]) + bytes(16)) == []  # size 0 ignored
    assert ask(sim, clock, INIT_F0[:10]) == []  # short report: ignored
    assert ask(sim, clock, write + bytes(5))[0] == bytes.fromhex("2200001600")  # padding is fine


# --- Nunchuk ------------------------------------------------------------------------------------


def test_nunchuk_needs_init() -> None:
    sim, clock = sim_and_clock()
    assert ask(sim, clock, READ_ID) == [bytes.fromhex("2100 0050 00fa") + b"\xff" * 6 + bytes(10)]
    sim.write(bytes([0x12, 0x04, 0x35]))
    r = [x for x in collect(sim, clock, 0.05) if x.data[0] == 0x35][-1]
    assert r.data[6:] == b"\xff" * 16  # uninitialised extension
    assert not sim.extension_initialised
    init_nunchuk(sim, clock)
    assert sim.extension_initialised
    assert ask(sim, clock, READ_ID) == [bytes.fromhex("2100 0050 00fa 0000a4200000") + bytes(10)]
    cal = ask(sim, clock, READ_NC_CAL)[0]
    assert cal[:6] == bytes.fromhex("2100 00f0 0020")
    block = cal[6:22]
    assert block == nunchuk_calibration_block()
    ck1 = (sum(block[:14]) + 0x55) & 0xFF
    assert block[14] == ck1 and block[15] == (ck1 + 0x55) & 0xFF
    zero = ((block[0] << 2) | (block[3] >> 4 & 3), (block[1] << 2) | (block[3] >> 2 & 3),
            (block[2] << 2) | (block[3] & 3))  # fmt: skip
    assert zero == NUNCHUK_ZERO_RAW and all(abs(z - 512) < 16 for z in zero)
    r = [x for x in collect(sim, clock, 0.05) if x.data[0] == 0x35][-1]
    acc, z_pressed, c_pressed = nunchuk10(r.data[6:12])
    assert acc == (NUNCHUK_ZERO_RAW[0], NUNCHUK_ZERO_RAW[1], NUNCHUK_ONE_G_RAW[2])  # +1 g on z
    assert r.data[6:8] == b"\x80\x80" and not z_pressed and not c_pressed
    assert r.data[12:] == bytes(10)
    sim.nunchuk_buttons = 0x03
    r = [x for x in collect(sim, clock, 0.05) if x.data[0] == 0x35][-1]
    assert nunchuk10(r.data[6:12])[1:] == (True, True)


def test_plug_unplug_stops_reporting_until_mode_is_resent() -> None:
    sim, clock = sim_and_clock()
    init_nunchuk(sim, clock)
    sim.write(bytes([0x12, 0x04, 0x35]))
    assert len(collect(sim, clock, 0.2)) >= 19
    t_unplug = clock.now()
    sim.unplug_extension()
    got = collect(sim, clock, 0.5)
    # only a data report already in flight may still come, then the unsolicited 0x20 (ext flag 0)
    assert [r.data for r in got if r.data[0] < 0x30] == [bytes.fromhex("200000000000c8")]
    assert all(r.t <= t_unplug + sim.latency_s for r in got if r.data[0] >= 0x30)
    sim.write(bytes([0x12, 0x04, 0x35]))
    got = collect(sim, clock, 0.1)
    assert len(got) >= 9 and all(r.data[6:] == b"\xff" * 16 for r in got)
    sim.plug_extension()
    got = collect(sim, clock, 0.5)
    assert [r.data for r in got if r.data[0] < 0x30] == [bytes.fromhex("200000020000c8")]
    assert sum(r.data[0] == 0x35 for r in got) <= 1  # at most one already on its way
    assert not sim.extension_initialised  # a new extension must be initialised again
    assert ask(sim, clock, READ_ID)[0][6:12] == b"\xff" * 6


def test_status_stops_reporting_option() -> None:
    sim, clock = sim_and_clock(status_stops_reporting=True)
    sim.write(bytes([0x12, 0x04, 0x31]))
    collect(sim, clock, 0.1)
    t_request = clock.now()
    sim.write(bytes([0x15, 0x00]))
    got = collect(sim, clock, 0.2)
    assert [r.data[0] for r in got if r.data[0] < 0x30] == [0x20]
    assert all(r.t <= t_request + sim.latency_s for r in got if r.data[0] >= 0x30)


# --- streaming and accel encoding ---------------------------------------------------------------


def test_continuous_streaming_rate_and_ack() -> None:
    sim, clock = sim_and_clock()
    assert ask(sim, clock, bytes([0x12, 0x06, 0x31]), 0.0) == []
    first = sim.read(0.05)
    assert first is not None and first.data == bytes.fromhex("2200001200")  # ack of 0x12
    got = collect(sim, clock, 10.0)
    assert 995 <= len(got) <= 1001
    assert all(len(r.data) == 6 and r.data[0] == 0x31 for r in got)
    gaps = np.diff([r.t for r in got])
    assert np.allclose(gaps, 0.01, atol=1e-6)


def test_report_layouts_and_lengths() -> None:
    expected = {0x30: 3, 0x31: 6, 0x32: 11, 0x33: 18, 0x34: 22, 0x35: 22, 0x36: 22, 0x37: 22,
                0x3D: 22, 0x3E: 22}  # fmt: skip
    for mode, length in expected.items():
        sim, clock = sim_and_clock(nunchuk=False)
        sim.write(bytes([0x12, 0x04, mode]))
        got = collect(sim, clock, 0.05)
        assert got and all(len(r.data) == length for r in got), hex(mode)
    sim, clock = sim_and_clock(nunchuk=False)
    sim.write(bytes([0x12, 0x04, 0x37]))
    r = collect(sim, clock, 0.05)[0].data
    assert r[6:16] == b"\xff" * 10 and r[16:] == b"\xff" * 6  # IR off, no extension
    sim.write(bytes([0x12, 0x04, 0x3D]))
    assert collect(sim, clock, 0.05)[-1].data == b"\x3d" + b"\xff" * 21


def test_interleaved_mode_carries_8bit_accel() -> None:
    sim, clock = sim_and_clock()
    sim.write(bytes([0x12, 0x04, 0x3E]))
    got = collect(sim, clock, 0.05)
    a, b = got[0].data, got[1].data
    assert (a[0], b[0]) == (0x3E, 0x3F)
    # inverse of the kernel's handler_drm_SKAI1/2
    z8 = ((a[1] >> 1) & 0x30) | ((a[2] << 1) & 0xC0) | ((b[1] >> 5) & 0x03) | ((b[2] >> 3) & 0x0C)
    assert (a[3], b[3], z8) == (WM_ZERO[0] >> 2, WM_ZERO[1] >> 2, WM_ONE[2] >> 2)


def test_accel_encoding_round_trip() -> None:
    def source(t: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * math.pi * 0.7 * t
        return (np.array([2.0 * math.sin(w), 1.5 * math.cos(w), 1.0 - math.sin(2 * w)]),
                np.array([-math.cos(w), 3.0 * math.sin(w), 0.5]))  # fmt: skip

    sim, clock = sim_and_clock(accel_source=source, latency_s=0.0)
    init_nunchuk(sim, clock)
    sim.write(bytes([0x12, 0x04, 0x35]))
    got = collect(sim, clock, 2.0)
    assert len(got) > 150
    wm_scale = [o - z for o, z in zip(WM_ONE, WM_ZERO)]
    nc_scale = [o - z for o, z in zip(NUNCHUK_ONE_G_RAW, NUNCHUK_ZERO_RAW)]
    for r in got:
        wm_g, nc_g = source(r.t)  # latency 0: arrival time = sample time
        x, y, z = accel10(r.data)
        exact = [WM_ZERO[i] + wm_g[i] * wm_scale[i] for i in range(3)]
        assert abs(x - exact[0]) <= 0.5 + 1e-6
        for got_v, want in ((y, exact[1]), (z, exact[2])):  # bit 0 is lost (§1.5)
            assert -1.5 - 1e-6 <= got_v - want <= 0.5 + 1e-6
        acc, _z, _c = nunchuk10(r.data[6:12])
        for i in range(3):
            want = NUNCHUK_ZERO_RAW[i] + nc_g[i] * nc_scale[i]
            assert abs(acc[i] - min(1023, max(0, want))) <= 0.5 + 1e-6


def test_accel_clips_to_10_bits() -> None:
    sim, clock = sim_and_clock(accel_source=lambda t: ((9.0, -9.0, 0.0), None))
    sim.write(bytes([0x12, 0x04, 0x31]))
    assert accel10(collect(sim, clock, 0.05)[0].data) == (1023, 0, WM_ZERO[2])


def test_non_continuous_sends_only_changes() -> None:
    sim, clock = sim_and_clock()
    sim.write(bytes([0x12, 0x00, 0x31]))
    assert len(collect(sim, clock, 1.0)) == 1  # at rest: the first report, then nothing
    sim.buttons = 0x0008  # A pressed
    got = collect(sim, clock, 1.0)
    assert len(got) == 1 and got[0].data[2] & 0x08
    noisy, nclock = sim_and_clock(noise_raw=2.0)
    noisy.write(bytes([0x12, 0x00, 0x31]))
    assert len(collect(noisy, nclock, 1.0)) > 50


def test_corrupt_primary_calibration_block() -> None:
    eeprom = bytearray(EEPROM_SIZE)
    eeprom[0x16:0x20] = EEPROM_CAL[:9] + bytes([EEPROM_CAL[9] ^ 0xFF])  # bad checksum
    eeprom[0x20:0x2A] = accel_calibration_block((500, 510, 520), (600, 610, 620))
    sim, clock = sim_and_clock(eeprom=bytes(eeprom))
    assert ask(sim, clock, READ_WM_CAL)[0][6:16] == bytes(eeprom[0x16:0x20])  # host sees it
    sim.write(bytes([0x12, 0x04, 0x31]))
    assert accel10(collect(sim, clock, 0.05)[0].data) == (500, 510, 620)  # sensor: true backup


# --- link faults --------------------------------------------------------------------------------


def test_disconnect_and_reconnect_power_up_state() -> None:
    sim, clock = sim_and_clock()
    init_nunchuk(sim, clock)
    ask(sim, clock, bytes([0x11, 0x20]))
    sim.write(bytes([0x12, 0x04, 0x35]))
    collect(sim, clock, 0.1)
    sim.disconnect()
    assert not sim.connected
    with pytest.raises(TransportError, match="disconnected"):
        sim.read(0.1)
    with pytest.raises(TransportError):
        sim.write(bytes([0x15, 0x00]))
    sim.reconnect()
    assert sim.connected and sim.info.serial == "00:1F:32:00:00:00"
    assert (sim.mode, sim.continuous, sim.leds) == (0x30, False, 0)
    assert not sim.extension_initialised
    assert sim.read(0.3) is None  # no stream until the host sets it up again
    assert ask(sim, clock, bytes([0x15, 0x00])) == [bytes.fromhex("200000020000c8")]
    sim.close()
    with pytest.raises(TransportError, match="closed"):
        sim.read(0.0)


def test_loss_statistics() -> None:
    sim, clock = sim_and_clock(loss=0.2, random_state=3)
    sim.write(bytes([0x12, 0x04, 0x31]))
    n = len(collect(sim, clock, 10.0))
    assert 760 <= n <= 840


def test_jitter_statistics() -> None:
    sim, clock = sim_and_clock(jitter_s=0.001, random_state=4)
    sim.write(bytes([0x12, 0x04, 0x31]))
    t = np.array([r.t for r in collect(sim, clock, 10.0)])
    k = np.round((t - t[0]) / 0.01)
    resid = t - t[0] - k * 0.01
    assert 0.0008 < np.std(resid) < 0.0012
    assert np.all(np.diff(t) > 0)  # arrivals stay in order


def test_bursts_stall_then_deliver_together() -> None:
    sim, clock = sim_and_clock(burst_rate_hz=1.0, burst_ms=80.0, random_state=5)
    sim.write(bytes([0x12, 0x04, 0x31]))
    got = collect(sim, clock, 20.0)
    gaps = np.diff([r.t for r in got])
    n_stalls = int(np.sum(gaps > 0.06))
    assert 8 <= n_stalls <= 35
    assert np.sum(gaps < 0.001) >= 5 * n_stalls  # the queued reports arrive nearly at once
    assert 1990 <= len(got) <= 2001  # delayed, not lost


def test_spikes() -> None:
    sim, clock = sim_and_clock(spike_rate=0.05, random_state=6)
    sim.write(bytes([0x12, 0x04, 0x31]))
    values = [accel10(r.data) for r in collect(sim, clock, 10.0)]
    n_spiky = sum(any(v in (0, 1023) for v in xyz) for xyz in values)
    assert 25 <= n_spiky <= 80


def test_determinism_with_seed() -> None:
    def run(seed: int) -> list[TimedReport]:
        sim, clock = sim_and_clock(jitter_s=0.002, loss=0.1, burst_rate_hz=0.5, noise_raw=1.0,
                                   spike_rate=0.01, random_state=seed)  # fmt: skip
        sim.write(bytes([0x12, 0x04, 0x31]))
        return collect(sim, clock, 3.0)

    assert run(11) == run(11)
    assert run(11) != run(12)


def test_shared_clock_returns_past_reports_in_order() -> None:
    clock = VirtualClock(0.0)
    a = SimulatedWiimote(clock=clock, index=0, random_state=1)
    b = SimulatedWiimote(clock=clock, index=1, random_state=2)
    for sim in (a, b):
        sim.write(bytes([0x12, 0x04, 0x31]))
    got_a = collect(a, clock, 0.5)  # moves the shared clock on
    got_b = [r for r in iter(lambda: b.read(0.0), None)]  # b's reports are all in the past now
    assert len(got_a) >= 49 and len(got_b) >= 49
    assert all(r.t <= clock.now() for r in got_b)
    assert np.all(np.diff([r.t for r in got_b]) > 0)


def test_real_clock_waits() -> None:
    sim = SimulatedWiimote(clock=MonotonicClock(), latency_s=0.002)
    start = time.monotonic()
    sim.write(bytes([0x15, 0x00]))
    r = sim.read(0.5)
    elapsed = time.monotonic() - start
    assert r is not None and r.data[0] == 0x20 and 0.002 <= elapsed < 0.2
    assert r.t == pytest.approx(time.monotonic(), abs=0.05)
    start = time.monotonic()
    assert sim.read(0.03) is None and time.monotonic() - start >= 0.03
