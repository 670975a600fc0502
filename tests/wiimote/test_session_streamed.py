"""Reports in the mode the session set are decoded inline (``WiimoteSession._on_streamed``):
on the same streams, that path must give the general path's events and state, report by report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from wiimocapd.capture import sources
from wiimocapd.wiimote.session import WiimoteSession

DEMO = Path(__file__).resolve().parents[2] / "fixtures" / "demo.hid"


def _trace(monkeypatch: pytest.MonkeyPatch, inline: bool, run_it: Any) -> list[tuple[Any, ...]]:
    """Every report a session received, its events and the state they left, for one run."""
    seen: list[tuple[Any, ...]] = []
    receive = WiimoteSession.receive

    def traced(self: WiimoteSession, data: bytes, t: float) -> list[Any]:
        events = receive(self, data, t)
        seen.append((self.slot, t, bytes(data), list(events), self.buttons, self.nunchuk,
                     self._last_data_t, self._last_report_t, self._stale, self.state,
                     dict(self.stats.reports_by_id), list(self._out)))
        return events

    with monkeypatch.context() as m:
        m.setattr(WiimoteSession, "inline_streamed", inline)
        m.setattr(WiimoteSession, "receive", traced)
        run = run_it()
        for _ in run.frames:
            pass
    return seen


@pytest.mark.parametrize("make", [
    lambda: sources.simulated_run(6.0, profile="harsh", seed=3, loss=0.05),
    lambda: sources.simulated_run(6.0, profile="clone", seed=4),
    lambda: sources.simulated_run(6.0, profile="realistic", seed=5, kernel="hid-wiimote"),
    lambda: sources.replay_run(DEMO, fast=True),
], ids=["harsh", "clone", "beside-hid-wiimote", "demo-recording"])
def test_inline_streamed_decoding_is_the_general_path(monkeypatch: pytest.MonkeyPatch,
                                                      make: Any) -> None:
    general = _trace(monkeypatch, False, make)
    inline = _trace(monkeypatch, True, make)
    assert len(general) > 1000
    streamed = sum(1 for r in general if r[2][:1] in (b"\x31", b"\x35"))
    assert streamed > 0.8 * len(general)
    assert len(inline) == len(general)
    for i, (a, b) in enumerate(zip(general, inline, strict=True)):
        assert a == b, f"report {i} (0x{a[2][0]:02x}, slot {a[0]}) differs"


def test_inline_streamed_decoding_of_random_bytes_is_the_general_path() -> None:
    """Every bit of random reports (buttons pressed, any accel and Nunchuk bytes, padding,
    short ones, other ids) on a session streaming in 0x35 with a Nunchuk."""
    import copy
    import random

    run = sources.replay_run(DEMO, fast=True)
    for _, _frame in zip(range(120), run.frames):
        pass
    ready = run.links[0].session
    assert ready is not None and ready.mode == 0x35 and ready.nunchuk_calibration is not None
    general, inline = copy.deepcopy(ready), copy.deepcopy(ready)
    general.inline_streamed = False
    rng = random.Random(11)
    t = 100.0
    for i in range(4000):
        rid = rng.choice([0x35] * 8 + [0x31, 0x30, 0x20, 0x37])
        n = rng.choice([22] * 6 + [23, 21, 6, 7, 1])
        data = bytes([rid]) + rng.randbytes(n - 1)
        if i % 7 == 0:
            data = data[:6] + b"\xff" * (len(data) - 6)  # a blank Nunchuk block
        t += rng.choice([0.0, 0.01, 0.2])
        a, b = general.receive(data, t), inline.receive(data, t)
        assert a == b, f"report {i}: {data.hex()}"
        assert (general.buttons, general.nunchuk, general.mode, general.state) == \
               (inline.buttons, inline.nunchuk, inline.mode, inline.state), data.hex()
        assert general.poll(t) == inline.poll(t)
        assert general.outgoing() == inline.outgoing()
