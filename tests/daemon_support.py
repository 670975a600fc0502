"""Shared by the daemon tests: a small trained model, free ports, a daemon subprocess."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import structlog

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT / "fixtures" / "mocap"
RECORDING = ROOT / "fixtures" / "sim-4x-swing.hid"
CLIP = "dataset-1_bow_normal_001.bvh"
BUNDLED_MODEL = ROOT / "wiimocapd" / "data" / "default-model.npz"

_models: dict[str, Path] = {}
_tmp = Path(tempfile.mkdtemp(prefix="wiimocapd-test-models-"))


def model_path(method: str = "ridge") -> Path:
    """A model trained on one synthesised clip (~2.5 s the first time in a process)."""
    if method not in _models:
        from wiimocapd.training.dataset import build_from_bvh
        from wiimocapd.training.fit import train_model

        with structlog.testing.capture_logs():
            db = build_from_bvh([MOCAP / CLIP])
        path = _tmp / f"{method}.npz"
        train_model(db, method=method).save(path)
        _models[method] = path
    return _models[method]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def daemon_env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop("NOTIFY_SOCKET", None)
    env.pop("WATCHDOG_USEC", None)
    return env


def start_daemon(*args: str, stderr_path: Path) -> subprocess.Popen[bytes]:
    """``python -m wiimocapd --log-json run ARGS`` with stderr to a file (JSON log lines)."""
    err = open(stderr_path, "wb")  # noqa: SIM115 - closed with the process by the caller
    return subprocess.Popen([sys.executable, "-m", "wiimocapd", "--log-json", "run", *args],
                            cwd=ROOT, env=daemon_env(), stdout=subprocess.DEVNULL, stderr=err)


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> float:
    """SIGTERM and wait; returns the seconds it took (kills after ``timeout_s``)."""
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return time.monotonic() - t0


def replay_stream(recording: Path, model: Path, log_path: Path,
                  topics: tuple[str, ...] = ("",)) -> list[tuple[str, dict[str, Any]]]:
    """Every message ``run --replay RECORDING --fast`` publishes, subscribed before it starts
    (``--wait-subscriber``) and collected until it has exited and gone quiet."""
    from wiimocapd.publish.publisher import Subscriber

    endpoint = f"tcp://127.0.0.1:{free_port()}"
    got: list[tuple[str, dict[str, Any]]] = []
    with Subscriber(endpoint, list(topics), rcvhwm=100_000) as sub:
        proc = start_daemon("--replay", str(recording), "--fast", "--model", str(model), "--pub",
                            endpoint, "--sndhwm", "100000", "--wait-subscriber", "20",
                            stderr_path=log_path)
        try:
            while True:
                msg = sub.recv(timeout_s=1.5)
                if msg is None:
                    if proc.poll() is not None:
                        break
                    continue
                got.append(msg)
        finally:
            stop(proc)
    assert proc.returncode == 0, log_path.read_text()[-2000:]
    return got


def run_simulated(config: Any, seconds: float = 2.0, *,
                  on_frame: Callable[[Any, Any], None] | None = None,
                  reload: Callable[[], tuple[Any, Any]] | None = None,
                  ) -> tuple[list[tuple[str, dict[str, Any]]], list[dict[str, Any]], Any]:
    """The real tick loop in a thread over ``seconds`` of four simulated controllers on virtual
    time, with the bundled model, publishing on ``config.publish.endpoints[0]`` (``inproc://``):
    every message the stream carried, the log, the daemon. ``on_frame(daemon, frame)`` runs
    before each frame is handed over; ``reload`` is the daemon's SIGHUP source."""

    import zmq

    from wiimocapd.capture import sources
    from wiimocapd.capture.pipeline import run_timeline
    from wiimocapd.capture.snapshot import SnapshotBuffer
    from wiimocapd.daemon import Daemon, FrameSource, load_fitted_model
    from wiimocapd.sdnotify import Notifier

    buffer = SnapshotBuffer(config.controllers.sensor_names)
    sims = sources.simulated_controllers(4, profile="ideal", seed=5)
    links = sources.simulated_links(sims, buffer, config=config)
    frames = run_timeline(links, buffer, rate_hz=60.0, t_end=seconds,
                          device_clocks=[s.clock for s in sims])
    fitted = load_fitted_model(config, str(BUNDLED_MODEL), config.controllers.sensor_names)
    box: dict[str, Any] = {}

    def scripted() -> Iterator[Any]:
        for frame in frames:
            if on_frame is not None:
                on_frame(box["d"], frame)
            yield frame

    ctx = zmq.Context()
    d = box["d"] = Daemon(config, FrameSource("simulate", links, scripted()), fitted,
                          wait_subscriber_s=10.0, reload=reload, context=ctx,
                          notifier=Notifier(None))
    got, logs = collect_daemon(d, ctx, config.publish.endpoints[0])
    return got, logs, d


def open_sockets(ctx: Any, wait_s: float = 3.0) -> list[str]:
    """The sockets of ``ctx`` still open after ``wait_s`` (closing happens in other threads)."""
    import zmq

    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        left = [s for s in list(ctx._sockets) if not s.closed]
        if not left:
            return []
        time.sleep(0.05)
    return [f"{s.type!r} {s.getsockopt_string(zmq.LAST_ENDPOINT)!r}" for s in left]


def collect_daemon(daemon: Any, ctx: Any, endpoint: str, topics: tuple[str, ...] = ("",),
                   idle_s: float = 3.0, join_s: float = 10.0, rcvhwm: int = 100_000
                   ) -> tuple[list[tuple[str, dict[str, Any]]], list[dict[str, Any]]]:
    """Run ``daemon``'s tick loop in a thread, subscribed to ``topics`` on ``endpoint`` in
    ``ctx``: every message until ``idle_s`` without one, and the log. Then the context is
    destroyed; the test fails if the loop did not end (it is stopped, so the test ends either
    way), raised, or left a socket open."""
    import threading

    from wiimocapd.publish.publisher import Subscriber

    got: list[tuple[str, dict[str, Any]]] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            daemon.run()
        except BaseException as err:  # noqa: BLE001 - handed to the test
            errors.append(err)

    with Subscriber(endpoint, list(topics), rcvhwm=rcvhwm, context=ctx) as sub, \
            structlog.testing.capture_logs() as logs:
        th = threading.Thread(target=run, daemon=True)
        th.start()
        while (msg := sub.recv(timeout_s=idle_s)) is not None:
            got.append(msg)
        th.join(join_s)
        stuck = th.is_alive()
        if stuck:
            daemon.request_stop("test")
            th.join(10)
    leaked = open_sockets(ctx)
    ctx.destroy(linger=0)
    assert not stuck, "the tick loop did not end"
    if errors:
        raise errors[0]
    assert not leaked, f"sockets the daemon left open: {leaked}"
    return got, logs
