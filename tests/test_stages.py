"""Processing stages between the snapshot buffer and the model: the selection first, registered
stages after it in order, the same chain live and offline, reloaded between two frames."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from daemon_support import RECORDING, run_simulated

from wiimocapd.capture.snapshot import SensorFrame
from wiimocapd.config import Config, parse_config
from wiimocapd.daemon import load_fitted_model
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.model.runtime import frame_availability
from wiimocapd.signals import daemon_signals, hold_reloads
from wiimocapd.stages import (
    Stage,
    StageContext,
    build_stages,
    model_inputs,
    offline_stages,
    stage_kinds,
)
from wiimocapd.stages import base as stages_base
from wiimocapd.stages.select import SensorSelection

NAMES = parse_config({}).controllers.sensor_names


def frame(t: float = 0.0, ticks: list[int] | None = None) -> SensorFrame:
    n = len(NAMES)
    return SensorFrame(t=t, accel_g=np.arange(3 * n, dtype=float).reshape(n, 3),
                       fresh=np.ones(n, bool),
                       ticks_since_fresh=np.array(ticks or [0] * n, dtype=np.int64),
                       connected=np.array([True] * (n - 1) + [False]),
                       n_samples=np.ones(n, dtype=np.int64))


class Blindfold:
    """A test stage: makes the sensor ``hide`` unavailable; a reload moves it to ``shin_r``
    (or is refused, for ``smoothing.filter = "none"``), recording the thread it ran on."""

    instances: list[Blindfold] = []

    def __init__(self, config: Config, context: StageContext) -> None:
        self.context = context
        self.hide = "forearm_l"
        self.reloads: list[tuple[str, int]] = []
        self.processed = 0
        Blindfold.instances.append(self)

    def process(self, frame: SensorFrame) -> SensorFrame:
        assert frame.available is not None, "runs after the selection"
        self.processed += 1
        available = frame.available.copy()
        available[self.context.sensor_names.index(self.hide)] = False
        return dataclasses.replace(frame, available=available)

    def reload(self, config: Config) -> None:
        self.reloads.append((threading.current_thread().name, self.processed))
        if config.smoothing.filter == "none":
            raise ValueError("no such knob")
        self.hide = "shin_r"


class Broken:
    def __init__(self, config: Config, context: StageContext) -> None:
        pass

    def process(self, frame: SensorFrame) -> SensorFrame:
        if 1.0 <= frame.t < 1.5:
            raise RuntimeError("calibration table corrupt")
        return frame

    def reload(self, config: Config) -> None:
        pass

    def status(self) -> dict[str, Any]:
        raise RuntimeError("no status today")


@pytest.fixture
def registered(monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, Any]]:
    """A registry holding only what the test registers (the package's own stages discovered
    first, then set aside)."""
    stage_kinds()
    registry: dict[str, Any] = {}
    monkeypatch.setattr(stages_base, "_REGISTRY", registry)
    monkeypatch.setattr(stages_base, "_discover", lambda: None)
    Blindfold.instances.clear()
    yield registry


def test_selection_reorders_into_the_models_order_and_sets_availability() -> None:
    model_order = (*NAMES[2:], *NAMES[:2])
    sel = SensorSelection(NAMES, model_order)
    f = frame(ticks=[0, 15, 16, 1 << 30, 0, 0, 0, 0])
    out = sel.process(f)
    perm = [NAMES.index(n) for n in model_order]
    np.testing.assert_array_equal(out.accel_g, f.accel_g[perm])
    np.testing.assert_array_equal(out.ticks_since_fresh, f.ticks_since_fresh[perm])
    np.testing.assert_array_equal(out.available, frame_availability(f.connected,
                                                                    f.ticks_since_fresh)[perm])
    assert f.available is None, "the captured frame is left as it is"
    same = SensorSelection(NAMES, NAMES).process(f)
    assert same.accel_g is f.accel_g and list(same.available) == [True, True, False, False,
                                                                   True, True, True, False]
    with pytest.raises(ValueError, match="the model reads elbow, which the capture lacks"):
        SensorSelection(NAMES, (*NAMES[:7], "elbow"))


def test_registered_stages_follow_the_selection_in_their_order(registered) -> None:
    stages_base.register_stage("late", order=20)(Broken)
    stages_base.register_stage("blindfold", order=10)(Blindfold)
    chain = build_stages(parse_config({}), NAMES, (*NAMES[1:], NAMES[0]))
    assert chain.kinds == ["select", "blindfold", "late"]
    assert isinstance(chain.stages[0], SensorSelection) and isinstance(chain.stages[1], Stage)
    (bf,) = Blindfold.instances
    assert bf.context.sensor_names == (*NAMES[1:], NAMES[0])
    assert bf.context.slots == (0, 1, 1, 2, 2, 3, 3, 0)
    out = chain.process(frame())
    assert chain.unavailable(out) == {"forearm_l", "thigh_r"}


def test_offline_commands_run_the_chain_the_tick_runs(registered) -> None:
    from wiimocapd.synthesis.sync_take import replay_frames
    from wiimocapd.transports.recording import read_recording

    frames = replay_frames(read_recording(RECORDING))
    X, av = model_inputs(frames, offline_stages(DEFAULT_LAYOUT))
    np.testing.assert_array_equal(X, np.stack([f.accel_g for f in frames]).reshape(len(frames),
                                                                                  -1))
    np.testing.assert_array_equal(av, frame_availability(
        np.stack([f.connected for f in frames]), np.stack([f.ticks_since_fresh for f in frames])))
    stages_base.register_stage("blindfold", order=10)(Blindfold)
    _, hidden = model_inputs(frames, offline_stages(DEFAULT_LAYOUT))
    assert not hidden[:, NAMES.index("forearm_l")].any()
    np.testing.assert_array_equal(np.delete(hidden, 0, axis=1), np.delete(av, 0, axis=1))


def reloaded(endpoint: str, smoothing_filter: str, t_hup: float, seconds: float
             ) -> tuple[list[dict], list[dict], Any]:
    """A daemon with the Blindfold stage, SIGHUP at ``t_hup`` to a config whose smoothing
    filter is ``smoothing_filter`` (frames after it wait for the reload thread: virtual time
    would outrun it): the poses, the log, the daemon."""
    stages_base.register_stage("blindfold", order=10)(Blindfold)
    config = parse_config({"publish": {"endpoints": [endpoint]}})
    new = dataclasses.replace(config, smoothing=dataclasses.replace(config.smoothing,
                                                                    filter=smoothing_filter))

    def hup(d: Any, f: SensorFrame) -> None:
        if abs(f.t - t_hup) < 1e-6:
            d.request_reload()
        elif f.t > t_hup and d._reload_thread is not None:
            d._reload_thread.join(60)

    got, logs, d = run_simulated(config, seconds, on_frame=hup, reload=lambda: (
        new, load_fitted_model(new, None, NAMES)))
    return [b for t, b in got if t == "pose"], logs, d


def test_the_tick_runs_the_stages_and_a_sighup_reloads_them_between_frames(registered) -> None:
    poses, _, d = reloaded("inproc://stages-reload", "one_euro", 1.0, 3.0)
    assert [p["seq"] for p in poses] == list(range(180))
    (bf,) = Blindfold.instances
    assert len(bf.reloads) == 1 and d.metrics.reloads == 1
    thread, at = bf.reloads[0]
    assert thread != "reload", "reloaded on the tick thread"
    assert 30 < at < 90
    hidden = [("forearm_l" in p["missing"], "shin_r" in p["missing"]) for p in poses]
    assert all(fl for fl, _ in hidden[:at]) and all(sr for _, sr in hidden[at:])
    assert not any(fl for fl, _ in hidden[at:]), "swapped between two frames"


def test_a_stage_that_refuses_a_reload_keeps_its_settings(registered) -> None:
    poses, logs, d = reloaded("inproc://stages-refuse", "none", 0.5, 1.5)
    assert len(poses) == 90 and all("forearm_l" in p["missing"] for p in poses)
    failed = [e for e in logs if e["event"] == "stage_reload_failed"]
    assert len(failed) == 1 and failed[0]["stage"] == "blindfold"
    assert d.config.smoothing.filter == "none", "the rest of the reload went through"


def test_a_stage_that_raises_holds_the_pose_and_the_stream_goes_on(registered) -> None:
    stages_base.register_stage("broken", order=10)(Broken)
    config = parse_config({"publish": {"endpoints": ["inproc://stages-broken"]}})
    got, logs, d = run_simulated(config, 2.0)
    poses = [b for t, b in got if t == "pose"]
    assert [p["seq"] for p in poses] == list(range(120))
    bad = [p for p in poses if 1.0 <= p["t"] < 1.5]
    assert bad and all("no_model" in p["flags"] and p["quat"] == bad[0]["quat"] for p in bad)
    assert all(set(p["missing"]) == set(NAMES) for p in bad)
    assert not any("no_model" in p["flags"] for p in poses if p["t"] >= 1.5)
    assert [e["event"] for e in logs].count("stage_failed") == 1
    reports = [e for e in logs if e["event"] == "stage_error"]
    assert len(reports) == 1 and reports[0]["call"] == "status", "logged once, then counted"
    assert d.stages.errors == 2, "two status ticks in 2 s"
    assert d.stage_errors == len(bad) and d.model_errors == 0


class Reporter:
    """A test stage with the optional methods: a flag, a status, a close; it notes the
    controllers its context reports."""

    instances: list[Reporter] = []

    def __init__(self, config: Config, context: StageContext) -> None:
        self.context = context
        self.seen: list[Any] = []
        self.closed = False
        self.t = 0.0
        Reporter.instances.append(self)

    def process(self, frame: SensorFrame) -> SensorFrame:
        self.seen = list(self.context.controllers())
        self.t = frame.t
        return frame

    def reload(self, config: Config) -> None:
        pass

    def flags(self) -> list[str]:
        return ["calibrating", "Not A Flag"] if self.t < 0.5 else []

    def status(self) -> dict[str, Any]:
        return {"state": "idle", "t": self.t}

    def close(self) -> None:
        self.closed = True


def test_stage_flags_status_close_and_controllers(registered) -> None:
    Reporter.instances.clear()
    stages_base.register_stage("reporter", order=10)(Reporter)
    config = parse_config({"publish": {"endpoints": ["inproc://stages-reporter"]}})
    got, logs, d = run_simulated(config, 1.0)
    poses = [b for t, b in got if t == "pose"]
    (rep,) = Reporter.instances
    assert rep.context.live, "simulated remotes on the real clock count as live"
    assert [c.slot for c in rep.seen] == [0, 1, 2, 3] and all(c.connected for c in rep.seen)
    assert rep.seen[1].address == "00:1F:32:00:00:01"
    assert all(("calibrating" in p["flags"]) == (p["t"] < 0.5) for p in poses)
    assert [e["flag"] for e in logs if e["event"] == "model_flag_dropped"] == ["Not A Flag"]
    assert d.stages.status() == {"reporter": {"state": "idle", "t": poses[-1]["t"]}}
    assert rep.closed


def test_offline_controllers_are_the_recordings_devices(registered) -> None:
    from wiimocapd.transports.recording import read_recording

    Reporter.instances.clear()
    stages_base.register_stage("reporter", order=10)(Reporter)
    rec = read_recording(RECORDING)
    chain = offline_stages(DEFAULT_LAYOUT, rec)
    (rep,) = Reporter.instances
    assert not rep.context.live
    assert [(c.slot, c.address) for c in rep.context.controllers()] == [
        (i, d.info.serial.upper() or None) for i, d in enumerate(rec.devices)]
    chain.close()
    assert rep.closed


def test_signal_handlers_are_restored_and_an_early_sighup_becomes_a_reload() -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    calls: list[str] = []
    hold_reloads()
    os.kill(os.getpid(), signal.SIGHUP)  # while "starting": only remembered
    try:
        with daemon_signals(calls.append, lambda: calls.append("reload")):
            assert calls == ["reload"]
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGHUP)
            assert calls == ["reload", "SIGTERM", "reload"]
        assert signal.getsignal(signal.SIGTERM) is before[signal.SIGTERM]
        assert signal.getsignal(signal.SIGINT) is before[signal.SIGINT]
        assert signal.getsignal(signal.SIGHUP) is not before[signal.SIGHUP]  # hold_reloads'
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


class BadIndicator:
    """A stage whose LED/rumble wishes raise for a while (a calibration table gone wrong)."""

    def __init__(self, config: Config, context: StageContext) -> None:
        self.t = 0.0

    def process(self, frame: SensorFrame) -> SensorFrame:
        self.t = frame.t
        return frame

    def reload(self, config: Config) -> None:
        pass

    def indications(self) -> dict[int, tuple[int | None, bool]]:
        if 0.5 <= self.t < 1.0:
            raise RuntimeError("no LEDs today")
        return {1: (0b1001, False)}


def test_a_stage_whose_indications_raise_is_logged_and_the_stream_goes_on(registered) -> None:
    stages_base.register_stage("indicator", order=10)(BadIndicator)
    config = parse_config({"publish": {"endpoints": ["inproc://stages-indicator"]}})
    got, logs, d = run_simulated(config, 2.0)
    poses = [b for t, b in got if t == "pose"]
    assert [p["seq"] for p in poses] == list(range(120))
    reports = [e for e in logs if e["event"] == "stage_error"]
    assert len(reports) == 1 and reports[0]["call"] == "indications", "logged once, then counted"
    assert d.stages.errors == 30, "every tick of the half second"
