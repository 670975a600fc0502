"""Shared by the daemon tests: a small trained model, free ports, a daemon subprocess."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import structlog

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT / "fixtures" / "mocap"
RECORDING = ROOT / "fixtures" / "sim-4x-swing.hid"
CLIP = "dataset-1_bow_normal_001.bvh"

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
