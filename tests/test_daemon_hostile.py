"""The daemon against bad reloads, stalls and early signals: it keeps serving, ``seq`` stays
contiguous, and what happened is flagged and logged.

The tick loop runs in a thread over simulated controllers on virtual time (as in
test_daemon_faults), so each case is quick and deterministic; the timed versions against a real
``wiimocapd run --simulate`` are in tools/bench-hostile.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import structlog
import zmq
from daemon_support import collect_daemon

from wiimocapd import daemon as daemon_mod
from wiimocapd.bundled import bundled_model_path
from wiimocapd.capture import sources
from wiimocapd.capture.pipeline import LiveCapture, run_timeline
from wiimocapd.capture.snapshot import SensorFrame, SnapshotBuffer
from wiimocapd.config import Config, parse_config
from wiimocapd.daemon import core as daemon_core
from wiimocapd.daemon import (
    FLAG_TIME_JUMP,
    Daemon,
    FrameSource,
    Histogram,
    Metrics,
    load_fitted_model,
)
from wiimocapd.errors import ModelError
from wiimocapd.model.io import load_model, save_model
from wiimocapd.model.runtime import load_pose_model
from wiimocapd.outputs.zmq import warn_if_open
from wiimocapd.sdnotify import Notifier

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "wiimocapd" / "data" / "default-model.npz"
RECORDING = ROOT / "fixtures" / "sim-4x-swing.hid"


@pytest.fixture(scope="module")
def lag_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled model asking for a lag of 1,000,000 frames, with a valid content hash: only
    the lag bound stands between it and a 7 TiB window table."""
    path = tmp_path_factory.mktemp("lag") / "lag.npz"
    header, arrays = load_model(MODEL, "wiimocapd.pose_model")
    header["lags"] = [0, 1_000_000]
    header["params"]["lags"] = [0, 1_000_000]
    save_model(path, arrays, header)
    return path


def sim_frames(config: Config, seconds: float, seed: int = 5
               ) -> tuple[list, Iterator[SensorFrame]]:
    buffer = SnapshotBuffer(config.controllers.sensor_names)
    sims = sources.simulated_controllers(4, profile="ideal", seed=seed)
    links = sources.simulated_links(sims, buffer, config=config)
    return links, run_timeline(links, buffer, rate_hz=60.0, t_end=seconds,
                               device_clocks=[s.clock for s in sims])


def hup_at(t_hup: float) -> Callable[[Daemon, SensorFrame], None]:
    """A SIGHUP at frame time ``t_hup``; the frames after it wait for the reload to finish (it
    runs in its own thread, and virtual time would otherwise outrun it)."""

    def hook(d: Daemon, f: SensorFrame) -> None:
        if abs(f.t - t_hup) < 1e-6:
            d.request_reload()
        elif f.t > t_hup:
            th = d._reload_thread
            if th is not None:
                th.join(60)

    return hook


def run_daemon(config: Config, frames: Iterator[SensorFrame], links: list, endpoint: str,
               reload: Callable[[], tuple] | None = None,
               on_frame: Callable[[Daemon, SensorFrame], None] | None = None,
               ) -> tuple[list[dict], list[dict], Daemon]:
    """Run the tick loop over ``frames``; every pose a subscriber saw, the log, the daemon."""
    fitted = load_fitted_model(config, str(MODEL), config.controllers.sensor_names)
    box: dict[str, Daemon] = {}

    def scripted() -> Iterator[SensorFrame]:
        for f in frames:
            if on_frame is not None:
                on_frame(box["d"], f)
            yield f

    ctx = zmq.Context()
    d = Daemon(config, FrameSource("simulate", links, scripted()), fitted,
               wait_subscriber_s=10.0, reload=reload, context=ctx, notifier=Notifier(None))
    box["d"] = d
    got, logs = collect_daemon(d, ctx, endpoint, ("pose",), rcvhwm=1_000_000)
    return [body for _, body in got], logs, d


def test_the_lag_model_is_refused_at_load(lag_model: Path) -> None:
    with pytest.raises(ModelError, match=r"lags: expected 1\.\.64 frame offsets in 0\.\.600"):
        load_pose_model(lag_model)


def test_run_refuses_the_lag_model_with_one_line(lag_model: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from wiimocapd.cli import main

    rc = main(["run", "--replay", str(RECORDING), "--fast", "--seconds", "0.1", "--model",
               str(lag_model), "--pub", "inproc://never"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "lags" in err[0] and str(lag_model) in err[0]


def test_a_reload_to_the_lag_model_keeps_the_old_one_serving(lag_model: Path) -> None:
    config = parse_config({"publish": {"endpoints": ["inproc://hostile-lag"]}})
    names = config.controllers.sensor_names
    links, frames = sim_frames(config, 4.0)

    poses, logs, d = run_daemon(config, frames, links, "inproc://hostile-lag",
                                reload=lambda: (config, load_fitted_model(config, str(lag_model),
                                                                          names)),
                                on_frame=hup_at(1.0))
    assert [p["seq"] for p in poses] == list(range(240)), "every tick, in order"
    failed = [e for e in logs if e["event"] == "reload_failed"]
    assert len(failed) == 1 and "lags" in failed[0]["error"]
    assert d.fitted.path == MODEL and d.metrics.reloads == 0
    assert len({p["joints_version"] for p in poses}) == 1


def test_an_error_while_swapping_in_a_reload_is_not_fatal(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    config = parse_config({"publish": {"endpoints": ["inproc://hostile-apply"]}})
    names = config.controllers.sensor_names
    new = dataclasses.replace(config, logging=dataclasses.replace(config.logging, level="debug"))
    links, frames = sim_frames(config, 3.0)

    def broken(**_: object) -> None:
        raise RuntimeError("renderer went away")

    monkeypatch.setattr(daemon_core, "configure_logging", broken)

    poses, logs, _ = run_daemon(config, frames, links, "inproc://hostile-apply",
                                reload=lambda: (new, load_fitted_model(new, str(MODEL), names)),
                                on_frame=hup_at(1.0))
    assert [p["seq"] for p in poses] == list(range(180))
    assert any(e["event"] == "reload_failed" and "renderer" in e["error"] for e in logs)


def test_a_publish_reload_keeps_the_unchanged_endpoint_gapless(tmp_path: Path) -> None:
    a = f"ipc://{tmp_path}/a.sock"
    b = f"ipc://{tmp_path}/b.sock"
    config = parse_config({"publish": {"endpoints": [a], "sndhwm": 100_000}})
    new = parse_config({"publish": {"endpoints": [a, b], "sndhwm": 100_000,
                                    "max_subscribers": 8}})
    names = config.controllers.sensor_names
    links, frames = sim_frames(config, 4.0)

    poses, logs, d = run_daemon(config, frames, links, a,
                                reload=lambda: (new, load_fitted_model(new, str(MODEL), names)),
                                on_frame=hup_at(1.0))
    assert [p["seq"] for p in poses] == list(range(240)), "the subscriber of a saw every pose"
    assert d.config.publish.endpoints == (a, b) and d.metrics.reloads == 1
    assert any(e["event"] == "publisher_rebound" for e in logs)
    assert [e["event"] for e in logs].count("publisher_bound") == 1, "the socket was kept"


def test_a_jump_in_time_is_flagged_once_and_logged() -> None:
    config = parse_config({"publish": {"endpoints": ["inproc://hostile-jump"]}})
    links, frames = sim_frames(config, 3.0)

    def paused(frames: Iterator[SensorFrame]) -> Iterator[SensorFrame]:
        for f in frames:  # as if the process stopped for 2 s after 1 s
            yield f if f.t <= 1.0 + 1e-9 else dataclasses.replace(f, t=f.t + 2.0)

    poses, logs, d = run_daemon(config, paused(frames), links, "inproc://hostile-jump")
    assert [p["seq"] for p in poses] == list(range(180)), "seq does not jump"
    flagged = [p["seq"] for p in poses if FLAG_TIME_JUMP in p["flags"]]
    assert flagged == [60]
    jumps = [e for e in logs if e["event"] == "time_jump"]
    assert len(jumps) == 1 and jumps[0]["jump_s"] == pytest.approx(2.0 + 1 / 60, abs=1e-3)
    assert d.metrics.time_jumps == 1


def test_a_pause_is_logged_even_right_after_a_starved_tick() -> None:
    """A tick starved of CPU (50 ms late) starts the log's rate limit; a 2 s pause soon after
    still gets its own line (it was only counted, and the one line said 0.05 s)."""
    config = parse_config({"publish": {"endpoints": ["inproc://hostile-jump2"]}})
    links, frames = sim_frames(config, 3.0)

    def starved_then_paused(frames: Iterator[SensorFrame]) -> Iterator[SensorFrame]:
        for f in frames:
            shift = (0.05 if f.t > 0.5 + 1e-9 else 0.0) + (2.0 if f.t > 1.0 + 1e-9 else 0.0)
            yield dataclasses.replace(f, t=f.t + shift)

    poses, logs, d = run_daemon(config, starved_then_paused(frames), links,
                                "inproc://hostile-jump2")
    assert [p["seq"] for p in poses] == list(range(180))
    jumps = [e["jump_s"] for e in logs if e["event"] == "time_jump"]
    assert jumps == [pytest.approx(0.05 + 1 / 60, abs=1e-3), pytest.approx(2 + 1 / 60, abs=1e-3)]
    assert d.metrics.time_jumps == 2


class JumpingClock:
    """A clock whose sleep advances it exactly, except once: a 2 s pause (SIGSTOP)."""

    def __init__(self, pause_at: float) -> None:
        self.t = 100.0
        self.pause_at = pause_at

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds) + 0.0002
        if self.pause_at is not None and self.t >= self.pause_at:
            self.t += 2.0
            self.pause_at = None


def test_live_capture_resumes_on_the_current_tick_after_a_pause() -> None:
    clock = JumpingClock(pause_at=101.0)
    live = LiveCapture([], SnapshotBuffer(), clock=clock)
    t = [f.t for f, _ in zip(live.frames(), range(300), strict=False)]
    live.stop()
    d = np.diff(t)
    assert d.min() >= 0.5 / 60, "no burst: ticks stay at least half a period apart"
    assert d.max() == pytest.approx(2.0, abs=0.05), "one jump, over the pause"
    assert live.skipped_ticks in range(119, 123)


def test_metrics_take_fixed_memory_and_agree_with_numpy() -> None:
    m = Metrics()
    rng = np.random.default_rng(1)
    xs = rng.lognormal(np.log(0.003), 0.6, 200_000)
    for x in xs[:10_000]:
        m.latency_s.add(float(x))
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for x in xs[10_000:]:
        m.latency_s.add(float(x))
        m.jitter_s.add(float(x) / 3)
        m.step_s.add(float(x) / 7)
    grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(before, "filename"))
    tracemalloc.stop()
    assert grown < 64 * 1024, f"{grown} bytes for 570,000 samples"
    for q in (50, 99, 99.9):
        assert m.latency_s.percentile(q) == pytest.approx(np.percentile(xs, q), rel=0.025)
    assert m.summary()["latency_p99_ms"] == pytest.approx(np.percentile(xs, 99) * 1000,
                                                          rel=0.025)
    h = Histogram()
    assert h.percentile(50) is None
    h.add(-1.0)
    h.add(float("nan"))
    h.add(1e9)
    assert h.n == 3 and h.percentile(100) == pytest.approx(1e2, rel=0.03)


def test_a_sighup_during_start_up_is_held_and_becomes_a_reload(tmp_path: Path) -> None:
    """SIGHUP while ``main`` still builds its parser (seconds of imports on a real start):
    the process survives it and reloads once running. In a subprocess: today's code dies."""
    script = textwrap.dedent(f"""
        import os, signal, sys
        from wiimocapd import cli
        real = cli.build_parser
        def parser_after_a_sighup():
            os.kill(os.getpid(), signal.SIGHUP)
            return real()
        cli.build_parser = parser_after_a_sighup
        sys.exit(cli.main(["--log-json", "run", "--replay", {str(RECORDING)!r}, "--fast",
                           "--seconds", "1", "--model", {str(MODEL)!r},
                           "--pub", "ipc://{tmp_path}/p.sock"]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert proc.returncode != -signal.SIGHUP, "killed by the SIGHUP"
    assert proc.returncode == 0, proc.stderr[-2000:]
    events = [json.loads(line[line.index("{"):])["event"]
              for line in proc.stderr.splitlines() if "{" in line]
    assert events.count("reload_requested_during_start") == 1
    assert "daemon_stopped" in events


def test_a_mistyped_model_path_is_an_error_naming_the_key(tmp_path: Path) -> None:
    (tmp_path / "model.npz").write_bytes(MODEL.read_bytes())
    config = parse_config({"model": {"path": str(tmp_path / "modle.npz")}})
    with pytest.raises(ModelError, match=r"model.path = .*modle.npz.: model file not found; did "
                                         r"you mean .*/model\.npz"):
        daemon_mod.resolve_model_path(config, None)
    # a path with nothing like it beside it (a model still to be trained): the bundled one,
    # with a warning naming the key; left at its default, as before, an info line
    with structlog.testing.capture_logs() as logs:
        other = parse_config({"model": {"path": str(tmp_path / "later" / "mine.npz")}})
        assert daemon_mod.resolve_model_path(other, None) == bundled_model_path()
        assert daemon_mod.resolve_model_path(parse_config({}), None) == \
            bundled_model_path()
    assert [(e["event"], e["log_level"]) for e in logs] == [("model_fallback", "warning"),
                                                          ("model_fallback", "info")]
    assert logs[0]["key"] == "model.path"


def test_serving_beyond_loopback_without_curve_is_warned() -> None:
    config = parse_config({"publish": {"endpoints": ["tcp://0.0.0.0:5599"], "allow_remote": True}})
    with structlog.testing.capture_logs() as logs:
        warn_if_open(config.publish, curve=False)
        warn_if_open(config.publish, curve=True)
        warn_if_open(parse_config({}).publish, curve=False)
    warned = [e for e in logs if e["event"] == "publish_unencrypted_remote"]
    assert len(warned) == 1 and warned[0]["endpoints"] == ["tcp://0.0.0.0:5599"]
