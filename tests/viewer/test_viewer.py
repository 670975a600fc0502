"""``wiimocapd view``: the HTTP server and bridge, and the page in a real headless Chromium."""

from __future__ import annotations

import http.client
import os
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zmq

from tests.browser import Browser, find_chromium
from tests.daemon_support import ROOT, free_port, start_daemon, stop
from wiimocapd.errors import ConfigError
from wiimocapd.publish import wire
from wiimocapd.publish.publisher import ZmqPublisher
from wiimocapd.viewer.server import ViewerServer, parse_http


def _get(port: int, path: str, host: str | None = None) -> tuple[int, dict[str, str], bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", path, headers={"Host": host or f"127.0.0.1:{port}"})
    r = conn.getresponse()
    body = r.read() if path != "/events" else r.read(2000)
    conn.close()
    return r.status, dict(r.getheaders()), body


@pytest.fixture
def served() -> Iterator[tuple[ViewerServer, ZmqPublisher]]:
    ctx: zmq.Context[Any] = zmq.Context()
    pub = ZmqPublisher(["inproc://viewer-test"], context=ctx)
    server = ViewerServer("127.0.0.1:0", "inproc://viewer-test", context=ctx)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield server, pub
    finally:
        server.shutdown()
        thread.join(5)
        pub.close()
        ctx.term()


@pytest.mark.parametrize("text", ["0.0.0.0:8765", "192.168.1.2:80", "example.org:80", "x"])
def test_the_page_is_served_on_loopback_only(text: str) -> None:
    with pytest.raises(ConfigError, match="--http"):
        parse_http(text)


def test_the_page_and_its_script_ship_in_the_package(served: Any) -> None:
    server, _ = served
    port = server.server_address[1]
    status, headers, body = _get(port, "/")
    assert status == 200 and b"viewer.js" in body
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    assert b"http" not in body.replace(b"http-equiv", b"")  # nothing from elsewhere
    status, _, js = _get(port, "/viewer.js")
    assert status == 200 and b"EventSource" in js and b"http" not in js
    status, _, mjs = _get(port, "/skeleton.mjs")
    assert status == 200 and b"export class StreamSkeleton" in mjs
    assert _get(port, "/../pyproject.toml")[0] == 404
    assert _get(port, "/etc/passwd")[0] == 404


def test_a_foreign_host_header_is_refused(served: Any) -> None:
    server, _ = served
    assert _get(server.server_address[1], "/", host="evil.example:8765")[0] == 403


def test_events_carry_the_stream_and_a_late_page_gets_the_skeleton_first(served: Any) -> None:
    server, pub = served
    port = server.server_address[1]
    skeleton = wire.skeleton_message(joints=["Hips"], parents=[-1], offsets=[[0.0, 1.0, 0.0]])
    deadline = time.monotonic() + 5
    while server.bridge.received == 0 and time.monotonic() < deadline:
        pub.publish("skeleton", skeleton)
        time.sleep(0.05)
    assert server.bridge.received > 0
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", "/events", headers={"Host": f"127.0.0.1:{port}"})
    r = conn.getresponse()
    assert r.getheader("Content-Type") == "text/event-stream"
    first = r.fp.readline() + r.fp.readline()
    assert first.startswith(b"retry:")
    head = r.fp.readline()
    assert head == b"event: skeleton\n"
    assert b'"joints":["Hips"]' in r.fp.readline()
    conn.close()


# --------------------------------------------------------------------------- in a browser

CHROMIUM = find_chromium()
needs_browser = pytest.mark.skipif(
    CHROMIUM is None and not os.environ.get("WIIMOCAPD_REQUIRE_BROWSER"),
    reason="no Chromium to test the viewer in (apt-get install chromium; .ci/run installs it)")


@needs_browser
@pytest.mark.slow
def test_the_page_draws_the_live_skeleton_and_it_moves(tmp_path: Path) -> None:
    assert CHROMIUM is not None, "WIIMOCAPD_REQUIRE_BROWSER is set but no Chromium was found"
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    daemon = start_daemon("--replay", str(ROOT / "fixtures" / "demo.hid"), "--loop",
                          "--pub", endpoint, "--seconds", "40",
                          stderr_path=tmp_path / "daemon.log")
    server = ViewerServer("127.0.0.1:0", endpoint)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    state = ("JSON.stringify({frames: wiimocapdViewer.frames, poses: wiimocapdViewer.poses,"
             " screen: wiimocapdViewer.screen, gaps: wiimocapdViewer.gaps,"
             " sensors: document.querySelectorAll('#sensors li').length,"
             " plots: document.querySelectorAll('#plots canvas').length})")
    try:
        with Browser(CHROMIUM) as browser:
            browser.goto(server.url)
            deadline = time.monotonic() + 30
            first: dict[str, Any] = {}
            while time.monotonic() < deadline:
                browser.pump(0.5)
                first = __import__("json").loads(browser.evaluate(state))
                if first["frames"] > 10:
                    break
            shot1 = browser.screenshot()
            browser.pump(1.0)
            second = __import__("json").loads(browser.evaluate(state))
            shot2 = browser.screenshot()
            problems = list(browser.problems)
    finally:
        server.shutdown()
        thread.join(5)
        stop(daemon)
    out = Path(os.environ.get("WIIMOCAPD_VIEWER_SHOT", tmp_path / "viewer.png"))
    out.write_bytes(shot2)
    assert problems == []
    assert first["frames"] > 10, first  # the scene was drawn from live poses
    assert len(first["screen"]) == 18  # every joint projected on the canvas
    assert second["poses"] > first["poses"] + 30  # ~60 poses a second kept arriving
    assert second["screen"] != first["screen"]  # the skeleton moved
    assert shot1 != shot2 and shot1[:8] == b"\x89PNG\r\n\x1a\n"
    assert first["sensors"] == 8 and first["plots"] == 8
    assert shutil.which(CHROMIUM) is not None


@needs_browser
@pytest.mark.slow
def test_the_page_shows_missing_and_stale_sensors_and_seq_gaps(
        model_skeleton_msg: dict[str, Any]) -> None:
    """Messages pushed straight into the bridge: a never-seen sensor, a held one, a lost pose."""
    assert CHROMIUM is not None
    from wiimocapd.viewer.server import Bridge

    bridge = Bridge("test")
    server = ViewerServer("127.0.0.1:0", bridge)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    names = ["forearm_l", "upperarm_l", "forearm_r", "upperarm_r", "shin_l", "thigh_l", "shin_r",
             "thigh_r"]
    n = len(model_skeleton_msg["joints"])
    try:
        with Browser(CHROMIUM) as browser:
            browser.goto(server.url)
            deadline = time.monotonic() + 20
            while not bridge.clients and time.monotonic() < deadline:
                browser.pump(0.1)
            bridge.publish("skeleton", model_skeleton_msg)
            for seq in (0, 1, 2, 5, 6):  # 3 and 4 lost
                bridge.publish("pose", wire.pose_message(
                    seq=seq, t=seq / 60, t_pub=time.time(),
                    joints_version=model_skeleton_msg["joints_version"],
                    quat=[[1.0, 0.0, 0.0, 0.0]] * n, fresh=[True] * 6 + [False, False],
                    cluster=-1, blend=None, missing=["shin_r"], flags=["sensor_missing", "stale"]))
                bridge.publish("sensors", wire.sensors_message(
                    seq=seq, t=seq / 60, names=names, accel_g=[[0.0, -1.0, 0.0]] * 8,
                    fresh=[True] * 6 + [False, False],
                    ticks_since_fresh=[0] * 6 + [2**30, 3]))
                browser.pump(0.05)
            browser.pump(0.5)
            got = __import__("json").loads(browser.evaluate(
                "JSON.stringify({classes: [...document.querySelectorAll('#sensors li')]"
                ".map(li => li.className + ' ' + li.textContent),"
                " gaps: document.getElementById('gaps').textContent,"
                " lost: document.getElementById('lost').textContent,"
                " flags: document.getElementById('flags').textContent,"
                " frames: wiimocapdViewer.frames})"))
            problems = list(browser.problems)
    finally:
        server.shutdown()
        thread.join(5)
    assert problems == []
    assert got["frames"] > 0
    assert got["classes"][6].startswith("missing shin_r") and "missing" in got["classes"][6]
    assert got["classes"][7] == "stale thigh_r: stale 3 ticks"
    assert all(c.startswith("fresh ") for c in got["classes"][:6])
    assert (got["gaps"], got["lost"]) == ("1", "2")
    assert got["flags"] == "sensor_missing, stale"
