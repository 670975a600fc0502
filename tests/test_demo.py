"""tools/demo streams on the daemon's default endpoint when it is free, else on a free port."""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

from daemon_support import free_port

ROOT = Path(__file__).resolve().parents[1]


def run_demo(default_endpoint: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, CI="1", WIIMOCAPD_DEMO_ENDPOINT=default_endpoint)
    return subprocess.run([str(ROOT / "tools" / "demo"), "--seconds", "6"], env=env,
                          capture_output=True, text=True, timeout=120)


def test_demo_uses_the_default_endpoint_when_free_and_another_port_when_taken() -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    proc = run_demo(endpoint)
    assert proc.returncode == 0, proc.stderr
    assert f"streaming on the default endpoint {endpoint}" in proc.stderr
    assert f"listening on {endpoint} " in proc.stdout

    with socket.socket() as taken:  # someone else's server on the default port
        taken.bind(("127.0.0.1", int(endpoint.rsplit(":", 1)[1])))
        taken.listen()
        proc = run_demo(endpoint)
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stderr.splitlines() if "is in use" in ln)
    other = line.rsplit("streaming on ", 1)[1].removesuffix(" instead")
    assert line.startswith(f"tools/demo: {endpoint} is in use")
    assert other.startswith("tcp://127.0.0.1:") and other != endpoint
    assert f"listening on {other} " in proc.stdout


def test_the_demos_default_is_the_daemons_default_endpoint() -> None:
    from wiimocapd.config import parse_config
    from wiimocapd.publish.publisher import DEFAULT_ENDPOINT

    assert DEFAULT_ENDPOINT == "tcp://127.0.0.1:5556"
    assert parse_config({}).publish.endpoints == (DEFAULT_ENDPOINT,)
    assert "from wiimocapd.publish.publisher import DEFAULT_ENDPOINT" in (
        ROOT / "tools" / "demo").read_text()
