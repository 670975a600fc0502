"""tools/demo streams on the daemon's default endpoint when it is free, else on a free port."""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

from daemon_support import free_port

ROOT = Path(__file__).resolve().parents[1]


def start_demo(default_endpoint: str) -> subprocess.Popen[str]:
    env = dict(os.environ, CI="1", WIIMOCAPD_DEMO_ENDPOINT=default_endpoint,
               WIIMOCAPD_DEMO_HTTP="127.0.0.1:0")
    return subprocess.Popen([str(ROOT / "tools" / "demo"), "--seconds", "6"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_demo_uses_the_default_endpoint_when_free_and_another_port_when_taken() -> None:
    free, taken_endpoint = (f"tcp://127.0.0.1:{free_port()}" for _ in range(2))
    with socket.socket() as taken:  # someone else's server on the second default
        taken.bind(("127.0.0.1", int(taken_endpoint.rsplit(":", 1)[1])))
        taken.listen()
        demos = [start_demo(free), start_demo(taken_endpoint)]  # side by side: half the time
        (out_free, err_free), (out_taken, err_taken) = (d.communicate(timeout=600) for d in demos)
    assert [d.returncode for d in demos] == [0, 0], err_free + err_taken
    # listen exits 0 only once poses arrived: the stream is on the endpoint that was printed
    assert f"streaming on the default endpoint {free}" in err_free
    assert f"listening on {free} " in out_free
    line = next(ln for ln in err_taken.splitlines() if "is in use" in ln)
    other = line.rsplit("streaming on ", 1)[1].removesuffix(" instead")
    assert line.startswith(f"tools/demo: {taken_endpoint} is in use")
    assert other.startswith("tcp://127.0.0.1:") and other not in (taken_endpoint, free)
    assert f"listening on {other} " in out_taken
    for err in (err_free, err_taken):  # the viewer served the same stream, at a printed URL
        assert "viewer: http://127.0.0.1:" in err, err


def test_the_demos_default_is_the_daemons_default_endpoint() -> None:
    from wiimocapd.config import parse_config
    from wiimocapd.publish.publisher import DEFAULT_ENDPOINT

    assert DEFAULT_ENDPOINT == "tcp://127.0.0.1:5556"
    assert parse_config({}).publish.endpoints == (DEFAULT_ENDPOINT,)
    assert "from wiimocapd.publish.publisher import DEFAULT_ENDPOINT" in (
        ROOT / "tools" / "demo").read_text()
