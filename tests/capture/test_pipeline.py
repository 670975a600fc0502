"""The capture pipeline with simulated controllers: ticks, means, holds, spikes, faults, live path.

Everything except the last test runs on virtual clocks through ``run_timeline``: deterministic and
instant. The expected frame values are recomputed here from the raw bytes of the reports the links
saw (their ``on_report`` hook), with this file's own bit unpacking and calibration arithmetic.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np
import pytest

from wiimocapd.capture import sources
from wiimocapd.capture.link import ControllerLink
from wiimocapd.capture.pipeline import LiveCapture, run_timeline
from wiimocapd.capture.snapshot import NUNCHUK_RANGE_G, REMOTE_RANGE_G, SnapshotBuffer
from wiimocapd.errors import TransportError
from wiimocapd.transports.base import MonotonicClock, TimedReport
from wiimocapd.transports.simulated import SimulatedWiimote
from wiimocapd.transports.wiimote_hardware import accel_calibration_block, default_eeprom
from wiimocapd.wiimote import session as ses

RATE = 60.0
WM_ZERO, WM_ONE = np.array([531, 520, 536]), np.array([636, 628, 638])  # simulator's EEPROM
NC_ZERO, NC_ONE = np.array([514, 509, 517]), np.array([718, 713, 721])  # simulator's Nunchuk


def rig(n: int = 4, seconds: float = 5.0, *, on_report: Any = None, **overrides: Any
        ) -> tuple[list[SimulatedWiimote], list[ControllerLink], SnapshotBuffer, Any]:
    """``n`` simulators + links + buffer, and the frame iterator over ``seconds``."""
    buffer = SnapshotBuffer()
    sims = sources.simulated_controllers(n, **overrides)
    links = sources.simulated_links(sims, buffer, on_report=on_report)
    frames = run_timeline(links, buffer, t_end=seconds, device_clocks=[s.clock for s in sims])
    return sims, links, buffer, frames


def decode_35(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Raw remote and Nunchuk counts of a 0x35 report (PROTOCOL §1.5, §1.7), independently."""
    a0, a1 = data[1], data[2]
    remote = np.array([(data[3] << 2) | ((a0 >> 5) & 3), (data[4] << 2) | (((a1 >> 5) & 1) << 1),
                       (data[5] << 2) | (((a1 >> 6) & 1) << 1)])
    e = data[6:12]
    nunchuk = np.array([(e[2] << 2) | ((e[5] >> 2) & 3), (e[3] << 2) | ((e[5] >> 4) & 3),
                        (e[4] << 2) | ((e[5] >> 6) & 3)])
    return remote, nunchuk


def test_jittered_lossy_100hz_gives_one_frame_per_tick_with_exact_means_and_holds() -> None:
    seen: dict[int, list[TimedReport]] = defaultdict(list)
    _sims, links, _buf, frames_it = rig(
        4, 6.0, on_report=lambda slot, r: seen[slot].append(r), profile="ideal",
        jitter_s=0.003, loss=0.05)
    frames = list(frames_it)
    assert len(frames) == 6 * 60
    np.testing.assert_allclose([f.t for f in frames], np.arange(1, 361) / RATE, atol=1e-9)

    # independent expectation: per tick, the mean of the 0x35 samples that arrived in (t-1/60, t]
    ticks = np.array([f.t for f in frames])
    expect = np.full((len(frames), 8, 3), np.nan)
    for slot, reports in seen.items():
        rows = [(r.t, *decode_35(r.data)) for r in reports if r.data[0] == 0x35]
        t = np.array([row[0] for row in rows])
        remote_g = (np.array([row[1] for row in rows]) - WM_ZERO) / (WM_ONE - WM_ZERO)
        nunchuk_g = (np.array([row[2] for row in rows]) - NC_ZERO) / (NC_ONE - NC_ZERO)
        k = np.searchsorted(ticks, t - 1e-12)  # report at t belongs to the first tick >= t
        for sensor, values in ((2 * slot, remote_g), (2 * slot + 1, nunchuk_g)):
            for i in np.unique(k):
                expect[i, sensor] = values[k == i].mean(axis=0)
    got = np.stack([f.accel_g for f in frames])
    fresh = np.stack([f.fresh for f in frames])
    assert (fresh == ~np.isnan(expect[..., 0])).all()
    np.testing.assert_allclose(got[fresh], expect[fresh], atol=1e-12)

    # holds: a period without a sample repeats the previous frame's value and counts up
    held = 0
    for i in range(1, len(frames)):
        for s in np.flatnonzero(~frames[i].fresh):
            if frames[i - 1].ticks_since_fresh[s] > 1000:
                continue
            np.testing.assert_array_equal(frames[i].accel_g[s], frames[i - 1].accel_g[s])
            assert frames[i].ticks_since_fresh[s] == frames[i - 1].ticks_since_fresh[s] + 1
            held += 1
    assert held > 20  # 5 % loss + jitter leave empty periods at 100 Hz / 60 Hz
    assert all(lk.stats.state == "streaming" for lk in links)


def test_spikes_are_replaced() -> None:
    _sims, _links, buffer, frames_it = rig(4, 5.0, profile="ideal", spike_rate=0.05)
    got = np.stack([f.accel_g for f in frames_it])
    ranges = np.array([REMOTE_RANGE_G, NUNCHUK_RANGE_G] * 4)
    assert (np.abs(got) <= ranges[None, :, None]).all()
    assert buffer.spikes.out_of_range.sum() > 0
    assert buffer.spikes.out_of_range[0::2].sum() > 0  # garbage Wii Remote axes were caught


def test_full_bring_up_modes_and_led_per_slot() -> None:
    sims, links, _buf, frames_it = rig(4, 1.0, nunchuk=[True, False, True, False])
    frames = list(frames_it)
    assert [lk.stats.state for lk in links] == ["streaming"] * 4
    assert [lk.session.mode for lk in links] == [0x35, 0x31, 0x35, 0x31]
    assert [s.leds for s in sims] == [0x10, 0x20, 0x40, 0x80]
    assert [lk.session.calibration.source for lk in links] == ["eeprom_0x16"] * 4
    assert links[0].session.nunchuk_calibration.zero == tuple(NC_ZERO)
    last = frames[-1]
    assert last.connected.tolist() == [True, True, True, False, True, True, True, False]
    assert last.fresh[[0, 1, 2, 4, 5, 6]].all() and not last.fresh[[3, 7]].any()


def test_absent_controller_still_yields_flagged_frames() -> None:
    buffer = SnapshotBuffer()
    sims = sources.simulated_controllers(3)
    links = sources.simulated_links(sims, buffer)

    def nobody() -> Any:
        raise TransportError("slot 3: no controller")

    links.append(sources.wiimote_link(3, buffer, 6, 7, opener=nobody))
    frames = list(run_timeline(links, buffer, t_end=2.0,
                               device_clocks=[s.clock for s in sims] + [None]))
    assert len(frames) == 120
    assert not any(f.connected[6] or f.connected[7] or f.fresh[6] or f.fresh[7] for f in frames)
    assert frames[-1].connected[:6].all() and frames[-1].fresh[:6].all()
    assert links[3].stats.state == "disconnected"


def test_nunchuk_unplug_and_plug_mid_stream() -> None:
    sims, links, _buf, frames_it = rig(4, 4.0)
    flags: list[tuple[float, bool, bool]] = []
    for f in frames_it:
        if abs(f.t - 1.0) < 1e-9:
            sims[1].unplug_extension()
        if abs(f.t - 2.5) < 1e-9:
            sims[1].plug_extension()
        flags.append((f.t, bool(f.connected[3]), bool(f.fresh[3])))
    during = [c or fr for t, c, fr in flags if 1.2 < t < 2.5]
    after = [c and fr for t, c, fr in flags if t > 3.0]
    assert during and not any(during)  # flagged while unplugged
    assert after and all(after)  # and back after the re-init
    assert links[1].session.mode == 0x35 and links[1].stats.extension == "nunchuk"
    modes = [w[2] for w in sims[1].written if w[0] == 0x12]
    assert 0x31 in modes and modes[-1] == 0x35  # 0x31 while unplugged, 0x35 again


def test_lost_replies_are_retried() -> None:
    sims, links, _buf, frames_it = rig(4, 12.0, profile="ideal", reply_loss=0.4, seed=1)
    frames = list(frames_it)
    retries = sum(lk.session.stats.retries for lk in links)
    assert retries > 0
    assert all(lk.stats.state == "streaming" for lk in links)
    # the retries got the genuine blocks, not defaults
    assert all(lk.session.calibration.source == "eeprom_0x16" for lk in links)
    assert frames[-1].fresh.all()


class _ExtensionFlagLiar(SimulatedWiimote):
    """Reports an extension in 0x20 but none answers on I²C: a loose connector (error 7)."""

    def _status_report(self) -> bytes:
        report = bytearray(super()._status_report())
        report[3] |= 0x02
        return bytes(report)


class _RefusingEeprom:
    """Wraps a simulator and turns the 0x21 reply to the primary calibration read into error 8."""

    def __init__(self, sim: SimulatedWiimote) -> None:
        self.sim, self.info, self.done = sim, sim.info, False

    def read(self, timeout_s: float) -> TimedReport | None:
        r = self.sim.read(timeout_s)
        if r is not None and r.data[0] == 0x21 and r.data[4:6] == b"\x00\x16" and not self.done:
            self.done = True
            return TimedReport(r.t, r.data[:3] + bytes([0xF8]) + r.data[4:])
        return r

    def write(self, data: bytes) -> None:
        self.sim.write(data)

    def close(self) -> None:
        self.sim.close()


def test_error_7_and_8_replies_and_corrupt_primary_block() -> None:
    buffer = SnapshotBuffer()
    liar = _ExtensionFlagLiar(nunchuk=False, index=0)
    refusing = _RefusingEeprom(SimulatedWiimote(index=1))
    eeprom = default_eeprom()
    eeprom[0x16:0x20] = accel_calibration_block((500, 500, 500), (600, 600, 600))[:9] + b"\x00"
    corrupt = SimulatedWiimote(index=2, eeprom=bytes(eeprom))
    transports = [liar, refusing, corrupt]
    links = [sources.wiimote_link(i, buffer, 2 * i, 2 * i + 1, transport=t)
             for i, t in enumerate(transports)]
    clocks = [liar.clock, refusing.sim.clock, corrupt.clock]
    frames = list(run_timeline(links, buffer, t_end=2.0, device_clocks=clocks))
    assert len(frames) == 120
    nack, refused, bad = (lk.session for lk in links)
    # error 7 on the extension init write: no Nunchuk, stream without it
    assert nack.stats.unusable["error_code"] >= 1 and nack.mode == 0x31
    assert nack.extension.value == "none"
    # error 8 on the primary block: the backup at 0x20 is read instead
    assert refused.stats.unusable["error_code"] == 1
    assert refused.calibration.source == "eeprom_0x20" and refused.mode == 0x35
    # a checksum failure at 0x16: backup, whose values the sensor really follows
    assert bad.calibration.source == "eeprom_0x20" and bad.stats.unusable["bad_calibration"] == 1
    assert bad.calibration.zero == tuple(WM_ZERO)
    assert frames[-1].fresh[[0, 2, 3, 4, 5]].all() and not frames[-1].connected[1]


def test_disconnect_and_reconnect_keeps_the_slot_and_the_stream() -> None:
    sims, links, _buf, frames_it = rig(4, 7.0)
    sim, link = sims[2], links[2]
    n_written_before = 0
    frames = []
    for f in frames_it:
        frames.append(f)
        if abs(f.t - 2.0) < 1e-9:
            sim.disconnect()
        if abs(f.t - 4.0) < 1e-9:
            sim.reconnect()  # 2 s of virtual time later, in its power-up state
            n_written_before = len(sim.written)
    assert len(frames) == 7 * 60  # the stream never stopped
    np.testing.assert_allclose(frames[-1].t, 7.0)
    assert link.stats.losses == 1 and link.stats.connects == 2
    assert link.stats.state == "streaming" and link.session.mode == 0x35
    after = sim.written[n_written_before:]
    leds = [w for w in after if w[0] == 0x11]
    assert leds and leds[0][1] & 0xF0 == 0x40 and sim.leds == 0x40  # slot 2's LED again
    gap = [f for f in frames if 2.3 < f.t < 4.0]
    assert not any(f.connected[4] or f.fresh[4] for f in gap)
    back = np.stack([f.fresh[[4, 5]] for f in frames if f.t > 5.0])
    assert back.mean() > 0.8 and all(f.connected[4] and f.connected[5] for f in frames
                                     if f.t > 5.0)
    others = np.stack([f.connected[[0, 1, 2, 3, 6, 7]] for f in frames if f.t > 0.5])
    assert others.all()  # the other controllers never noticed


def test_live_capture_with_threads_on_the_real_clock() -> None:
    clock = MonotonicClock()
    buffer = SnapshotBuffer()
    sims = sources.simulated_controllers(4, clock=clock, profile="realistic")
    links = sources.simulated_links(sims, buffer)
    live = LiveCapture(links, buffer, clock=clock)
    try:
        frames = list(live.frames(1.0))
    finally:
        live.stop()
    assert 40 <= len(frames) <= 61  # generous: a loaded CI machine may drop a few ticks
    assert all(b.t > a.t for a, b in zip(frames, frames[1:]))
    assert frames[-1].fresh.sum() >= 6 and frames[-1].connected.all()
    assert all(lk.stats.state == "streaming" for lk in links)
    assert not live.errors


def test_session_events_reach_the_link_stats() -> None:
    _sims, links, _buf, frames_it = rig(1, 11.0, profile="ideal")
    list(frames_it)
    st = links[0].stats
    assert st.battery == pytest.approx(1.0)  # raw 0xC8: full (status polled every ~10 s)
    assert 95 <= st.reports_per_s <= 105
    assert isinstance(links[0].session, ses.WiimoteSession)
