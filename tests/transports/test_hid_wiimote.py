"""The simulated kernel driver (hid-wiimote) beside the host, and the simulator's harsher faults.

Sequences are checked against hid-wiimote-core.c (wiimote_init_detect, wiimote_init_hotplug,
wiimote_init_poll_mp, handler_status_K) as PROTOCOL §2.2 and issue 18 describe them; bytes are
literals, no host decoder is involved.
"""

from __future__ import annotations

import random

from wiimocapd.transports.base import TimedReport, VirtualClock
from wiimocapd.transports.hid_wiimote import CMD_TIMEOUT_S, HidWiimoteDriver
from wiimocapd.transports.simulated import SimulatedWiimote

INIT_EXT = [bytes([0x16, 0x04, 0xA4, 0x00, 0xF0, 0x01, 0x55]) + bytes(15),
            bytes([0x16, 0x04, 0xA4, 0x00, 0xFB, 0x01, 0x00]) + bytes(15)]
INIT_MP = bytes([0x16, 0x04, 0xA6, 0x00, 0xF0, 0x01, 0x55]) + bytes(15)
READ_MP_ID = bytes([0x17, 0x04, 0xA6, 0x00, 0xFA, 0x00, 0x06])
READ_EXT_ID = bytes([0x17, 0x04, 0xA4, 0x00, 0xFA, 0x00, 0x06])
STATUS = bytes([0x15, 0x00])
LED1 = bytes([0x11, 0x10])
HOTPLUG = [*INIT_EXT, INIT_MP, READ_MP_ID, READ_EXT_ID, STATUS]  # no M+: A600FB never written
MP_WRITE_NACK = bytes.fromhex("2200001607")
MP_READ_NACK = bytes.fromhex("210000f700fa") + bytes(16)


def bound(**kw: object) -> tuple[SimulatedWiimote, VirtualClock]:
    clock = VirtualClock(100.0)
    return SimulatedWiimote(clock=clock, kernel="hid-wiimote", **kw), clock  # type: ignore[arg-type]


def collect(sim: SimulatedWiimote, clock: VirtualClock, seconds: float) -> list[TimedReport]:
    end, out = clock.now() + seconds, []
    while clock.now() < end:
        r = sim.read(end - clock.now())
        if r is not None:
            out.append(r)
    return out


def requests(written: list[bytes]) -> list[bytes]:
    """Everything but the 0x12 it sends after each 0x20."""
    return [w for w in written if w[0] != 0x12]


def test_probe_detects_then_hot_plugs_the_nunchuk() -> None:
    sim, clock = bound(nunchuk=True)
    got = collect(sim, clock, 1.0)
    assert sim.info.driver == "wiimote"
    # wiimote_init_detect: 0x15, then init + id read; LED1; then (detected) the hot-plug
    assert requests(sim.kernel_written)[:11] == [STATUS, *INIT_EXT, READ_EXT_ID, LED1, *HOTPLUG]
    assert sim.extension_initialised and sim.leds == 0x10
    # every status report it saw was followed by its own, non-continuous, 0x12 0x30 [K]
    n_status = sum(r.data[0] == 0x20 for r in got)
    drm = [w for w in sim.kernel_written if w[0] == 0x12]
    assert n_status >= 2 and len(drm) == n_status and set(drm) == {bytes([0x12, 0x00, 0x30])}
    # the replies reach the host too: its error 7s on 0xA600F0 / 0xA600FA
    assert MP_WRITE_NACK in [r.data for r in got] and MP_READ_NACK in [r.data for r in got]


def test_every_status_report_it_did_not_ask_for_runs_its_hot_plug() -> None:
    sim, clock = bound(nunchuk=True)
    collect(sim, clock, 1.0)
    n = len(sim.kernel_written)
    sim.write(STATUS)  # the host's periodic status request
    collect(sim, clock, 0.5)
    after = sim.kernel_written[n:]
    assert after[0] == bytes([0x12, 0x00, 0x30])
    assert requests(after) == HOTPLUG  # ending with its own 0x15, which runs nothing more


def test_the_kernels_own_rule_runs_it_only_when_the_flag_flips() -> None:
    clock = VirtualClock(100.0)
    driver = HidWiimoteDriver(random.Random(1), hotplug_on="change", evdev_rate_hz=0)
    sim = SimulatedWiimote(clock=clock, kernel=driver)
    collect(sim, clock, 1.0)
    n = len(sim.kernel_written)
    sim.write(STATUS)
    collect(sim, clock, 0.5)
    assert sim.kernel_written[n:] == [bytes([0x12, 0x00, 0x30])]
    sim.unplug_extension()
    collect(sim, clock, 0.5)
    # wiimote_init_check finds no Nunchuk: hot-plug (its 0xA400F0 write refused: no 0xFB one)
    assert requests(sim.kernel_written[n:])[:3] == [READ_EXT_ID, INIT_EXT[0], INIT_MP]


def test_motionplus_poll_every_4_s_on_first_generation_remotes_only() -> None:
    sim, clock = bound(nunchuk=True)
    collect(sim, clock, 2.0)
    got = collect(sim, clock, 20.0)
    nack_t = [r.t for r in got if r.data == MP_READ_NACK]
    assert len(nack_t) == 5 and all(3.9 < b - a < 4.2 for a, b in zip(nack_t, nack_t[1:]))
    assert sum(r.data == MP_WRITE_NACK for r in got) == 5
    # wiimote_init_check reads the extension id first, then wiimote_init_poll_mp
    polls = requests(sim.kernel_written)[-3:]
    assert polls == [READ_EXT_ID, INIT_MP, READ_MP_ID]
    plus, clock2 = bound(nunchuk=True, plus=True)  # WIIMOD_BUILTIN_MP: no timer
    collect(plus, clock2, 2.0)
    n = len(plus.kernel_written)
    collect(plus, clock2, 20.0)
    assert not [w for w in plus.kernel_written[n:] if w[0] in (0x16, 0x17)]


def test_input_nodes_opened_and_closed_change_its_mode() -> None:
    clock = VirtualClock(0.0)
    driver = HidWiimoteDriver(random.Random(3), evdev_rate_hz=1.0, battery_poll_s=None)
    sim = SimulatedWiimote(clock=clock, kernel=driver)
    got = collect(sim, clock, 60.0)
    modes = {w[2] for w in sim.kernel_written if w[0] == 0x12}
    assert {0x30, 0x31, 0x34, 0x35} <= modes  # select_drm over accel / Nunchuk nodes
    assert all(w[1] == 0x00 for w in sim.kernel_written if w[0] == 0x12)  # never continuous
    # nobody else sets a mode here, so the remote reports in the kernel's: mostly only changes
    assert {r.data[0] for r in got if r.data[0] >= 0x30} <= {0x30, 0x31, 0x34, 0x35}


def test_power_supply_reads_send_a_status_request() -> None:
    clock = VirtualClock(0.0)
    driver = HidWiimoteDriver(random.Random(4), evdev_rate_hz=0, battery_poll_s=30.0)
    sim = SimulatedWiimote(clock=clock, kernel=driver, nunchuk=False)
    collect(sim, clock, 95.0)
    assert requests(sim.kernel_written).count(STATUS) == 2 + 3  # probe + hot-plug, 3 polls


def test_its_commands_wait_for_replies_it_would_take() -> None:
    d = HidWiimoteDriver(random.Random(0), evdev_rate_hz=0, battery_poll_s=None,
                         reaction_s=(0.001, 0.001))
    d.probe(0.0)
    d.advance(0.001)
    assert [b for _t, b in d.outgoing()] == [STATUS]
    d.receive(bytes([0x20, 0, 0, 0x02, 0, 0, 0xC8]), 0.01)  # any 0x20 answers its 0x15
    d.advance(d.next_time())
    assert [b for _t, b in d.outgoing()] == [bytes([0x12, 0x00, 0x30]), INIT_EXT[0]]
    d.receive(bytes.fromhex("2200001600"), 0.02)  # anybody's write ack completes its write
    d.advance(d.next_time())
    assert [b for _t, b in d.outgoing()] == [INIT_EXT[1]]
    d.receive(bytes.fromhex("2200001600"), 0.03)
    d.advance(d.next_time())
    assert [b for _t, b in d.outgoing()] == [READ_EXT_ID]
    d.receive(bytes.fromhex("2200001704"), 0.04)  # busy: no read completes on a 0x22 [K]
    assert d.warnings == ["Remote error 4 on req 23"]
    d.advance(0.5)
    assert d.outgoing() == []
    t = d.next_time()
    assert 1.0 < t <= 0.033 + CMD_TIMEOUT_S + 1e-9  # it gives the read up after 1 s
    d.advance(t)
    assert [b for _t, b in d.outgoing()] == [LED1]


def test_same_seed_same_kernel_traffic() -> None:
    runs = []
    for _ in range(2):
        sim, clock = bound(nunchuk=True, random_state=5, loss=0.1, jitter_s=0.002)
        got = collect(sim, clock, 30.0)
        runs.append(([(r.t, r.data) for r in got], list(sim.kernel_written)))
    assert runs[0] == runs[1]


def test_binding_the_kernel_leaves_the_remotes_own_draws_alone() -> None:
    # its generator is its own: data reports sampled before it acts are the same bytes
    plain = SimulatedWiimote(clock=VirtualClock(0.0), random_state=9, noise_raw=2.0, loss=0.1)
    withk = SimulatedWiimote(clock=VirtualClock(0.0), random_state=9, noise_raw=2.0, loss=0.1,
                             kernel="hid-wiimote")
    assert plain._grid_t0 == withk._grid_t0


# --- faults of the remote itself --------------------------------------------------------------


def test_extension_writes_can_be_nacked() -> None:
    sim = SimulatedWiimote(clock=VirtualClock(0.0), ext_nack_rate=1.0)
    sim.write(INIT_EXT[0])
    got = collect(sim, sim.clock, 0.05)  # type: ignore[arg-type]
    assert [r.data for r in got if r.data[0] == 0x22] == [MP_WRITE_NACK]
    assert not sim.extension_initialised


def test_a_half_inserted_nunchuk_reads_ff_and_loses_writes_until_it_settles() -> None:
    clock = VirtualClock(0.0)
    sim = SimulatedWiimote(clock=clock, ext_settle_s=1.0)
    for w in INIT_EXT:
        sim.write(w)
        collect(sim, clock, 0.02)
    sim.write(READ_EXT_ID)
    (reply,) = [r.data for r in collect(sim, clock, 0.05) if r.data[0] == 0x21]
    assert reply[6:12] == b"\xff" * 6 and not sim.extension_initialised
    collect(sim, clock, 1.0)  # settled, but the lost init must be done again
    sim.write(READ_EXT_ID)
    (reply,) = [r.data for r in collect(sim, clock, 0.05) if r.data[0] == 0x21]
    assert reply[6:12] == b"\xff" * 6
    for w in INIT_EXT:
        sim.write(w)
        collect(sim, clock, 0.02)
    sim.write(READ_EXT_ID)
    (reply,) = [r.data for r in collect(sim, clock, 0.05) if r.data[0] == 0x21]
    assert reply[6:12] == bytes.fromhex("0000a4200000")


def test_a_clone_pads_every_report() -> None:
    sim = SimulatedWiimote(clock=VirtualClock(0.0), pad_reports_to=22)
    sim.write(bytes([0x12, 0x04, 0x31]))
    sim.write(STATUS)
    got = collect(sim, sim.clock, 0.2)  # type: ignore[arg-type]
    assert {len(r.data) for r in got} == {22}
    assert {r.data[0] for r in got} == {0x20, 0x31}
    assert all(r.data[6:] == bytes(16) for r in got if r.data[0] == 0x31)
