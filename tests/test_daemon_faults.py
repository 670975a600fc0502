"""A controller disappears for 2 s mid-stream and comes back: the daemon keeps streaming.

Runs the real :class:`~wiimocapd.daemon.Daemon` tick loop in a thread over simulated controllers
on virtual time (``run_timeline`` with device clocks, as ``capture --simulate --fast``), publishing
over ``inproc://`` to a real SUB socket. Virtual time makes it instant and deterministic.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import structlog
import zmq
from daemon_support import collect_daemon, model_path

from wiimocapd.capture import sources
from wiimocapd.capture.pipeline import run_timeline
from wiimocapd.capture.snapshot import SensorFrame, SnapshotBuffer
from wiimocapd.config import parse_config
from wiimocapd.daemon import Daemon, FrameSource, load_fitted_model
from wiimocapd.sdnotify import Notifier
from wiimocapd.wiimote.commands import set_leds
from wiimocapd.wiimote.reports import ReportId

LOST_AT, BACK_AT, END = 3.0, 5.0, 9.0


def scripted(frames: Iterator[SensorFrame], sim) -> Iterator[SensorFrame]:
    """Unplug ``sim`` at LOST_AT and bring it back at BACK_AT (the remote's power button)."""
    state = "on"
    for frame in frames:
        if state == "on" and frame.t >= LOST_AT:
            sim.disconnect()
            state = "off"
        elif state == "off" and frame.t >= BACK_AT:
            sim.reconnect()
            state = "back"
        yield frame


def test_lost_controller_is_flagged_held_and_returns_to_its_slot() -> None:
    # no first-start calibration prompt: it blinks the LEDs, and this test checks the slot LED
    config = parse_config({"publish": {"endpoints": ["inproc://faults"], "sndhwm": 100_000},
                           "mounting": {"prompt": False}})
    names = config.controllers.sensor_names
    buffer = SnapshotBuffer(names)
    sims = sources.simulated_controllers(4, profile="realistic", seed=3)
    links = sources.simulated_links(sims, buffer, config=config)
    frames = run_timeline(links, buffer, rate_hz=60.0, t_end=END,
                          device_clocks=[s.clock for s in sims], scan_interval_s=0.5)
    source = FrameSource("simulate", links, scripted(frames, sims[1]))
    fitted = load_fitted_model(config, str(model_path("ridge")), names)
    ctx = zmq.Context()
    daemon = Daemon(config, source, fitted, wait_subscriber_s=10.0, context=ctx,
                    notifier=Notifier(None))
    got, logs = collect_daemon(daemon, ctx, "inproc://faults", idle_s=2.0, join_s=5.0)

    poses = [b for t, b in got if t == "pose"]
    n = round(END * 60)
    assert [p["seq"] for p in poses] == list(range(n)), "every tick published, in order"
    t = np.array([p["t"] for p in poses])
    np.testing.assert_allclose(np.diff(t), 1 / 60, atol=1e-9)  # the stream never stopped

    def during(a: float, b: float) -> list[dict]:
        return [p for p in poses if a <= p["t"] < b]

    gone = during(LOST_AT + 0.1, BACK_AT)
    assert gone and all(set(p["missing"]) == {"forearm_r", "upperarm_r"} for p in gone)
    assert all("sensor_missing" in p["flags"] for p in gone)
    # the others keep streaming fresh data
    others = [i for i, n_ in enumerate(names) if n_ not in ("forearm_r", "upperarm_r")]
    fresh = np.array([[p["fresh"][i] for i in others] for p in gone])
    assert fresh.mean() > 0.9
    held = [b for tp, b in got if tp == "sensors" and LOST_AT + 0.1 <= b["t"] < BACK_AT]
    np.testing.assert_array_equal(held[0]["accel_g"][2], held[-1]["accel_g"][2])  # held value
    assert all(not p["missing"] for p in during(BACK_AT + 1.5, END + 1))

    # status: slot 1 streaming -> lost -> streaming again, the others always streaming
    statuses = [b for tp, b in got if tp == "status"]
    slot1 = [(s["t"], s["controllers"][1]["state"], s["controllers"][1]["connected"])
             for s in statuses]
    states = [st for _, st, _ in slot1]
    first_lost = states.index("lost")
    assert "streaming" in states[:first_lost]
    assert "streaming" in states[first_lost:]
    assert all(not c for tt, st, c in slot1 if LOST_AT + 0.1 <= tt < BACK_AT)
    assert all(s["controllers"][k]["state"] == "streaming" for s in statuses[2:] for k in (0, 2, 3))
    assert statuses[-1]["controllers"][1]["serial"] == "00:1F:32:00:00:01"

    # back in its slot: same link, same serial, the slot-1 LED written again
    assert links[1].slot == 1 and links[1].serial == sims[1].info.serial
    assert links[1].stats.connects == 2 and links[1].stats.losses == 1
    leds = [w for w in sims[1].written if w[0] == ReportId.LEDS]
    assert len(leds) >= 2 and all(w == set_leds(slot=1) for w in leds)
    events = [e["event"] for e in logs]
    assert "wiimote_lost" in events and events.count("wiimote_connected") >= 5


def test_status_of_a_looped_replay_restarts_with_each_pass() -> None:
    """``--replay --loop`` builds new links each pass, their counters at zero: the status rows
    must not difference the new link's counters against the old one's (once shown as -44
    reports/s and 1,445 dropped in the demo)."""
    from daemon_support import RECORDING

    from wiimocapd.daemon import SourceSpec, StatusTracker, open_source

    config = parse_config({})
    with structlog.testing.capture_logs():
        source = open_source(SourceSpec(replay=str(RECORDING), fast=True, loop=True), config)
        tracker = StatusTracker(config.controllers.slots)
        rows, links_seen, next_t = [], set(), 1.0
        for frame in source.frames:
            links_seen.update(id(lk) for lk in source.links)
            if frame.t >= next_t:
                rows += [r for r in tracker.rows(frame.t, source.links) if r.state == "streaming"]
                next_t += 0.5
            if len(links_seen) > 2 * len(config.controllers.slots) and frame.t > next_t - 0.2:
                break  # a third pass has begun
            if frame.t > 60.0:  # the replay loops forever: fail below rather than hang
                break
    assert len(links_seen) > 2 * len(config.controllers.slots)
    assert rows and all(r.reports_per_s > 50 for r in rows), [r.reports_per_s for r in rows]
    assert all(r.dropped < 0.2 * 100 * 10 for r in rows), [r.dropped for r in rows]


def test_a_paced_replay_puts_report_arrivals_on_the_monotonic_clock() -> None:
    """Replayed on the real clock, a report recorded at t arrives at the pass's start + t, so
    the daemon can measure a replay's report-to-publish latency as it does live; as fast as
    possible there is no such clock and the frames keep recording time."""
    import time

    from daemon_support import RECORDING

    from wiimocapd.daemon import SourceSpec, open_source

    config = parse_config({})
    with structlog.testing.capture_logs() as logs:
        paced = open_source(SourceSpec(replay=str(RECORDING)), config)
        ages = []
        for i, frame in enumerate(paced.frames):
            if frame.t_newest is not None:
                ages.append(time.monotonic() - frame.t_newest)
            if i == 11:
                break
        fast = open_source(SourceSpec(replay=str(RECORDING), fast=True), config)
        first = next(f for f in fast.frames if f.t_newest is not None)
    assert paced.monotonic and not fast.monotonic
    # the newest report of a tick arrived within the period before it (plus scheduling slack)
    assert ages and all(0.0 <= a < 0.1 for a in ages), ages
    assert 0.0 <= first.t_newest <= first.t  # recording time
    starts = [e for e in logs if e["event"] == "replay_pass_started"]
    assert len(starts) == 1 and starts[0]["t"] == 0.0
