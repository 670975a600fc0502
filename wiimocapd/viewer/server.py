"""HTTP server of the viewer: the page, its script, and the stream as server-sent events.

A bridge hands each stream message (``pose``, ``skeleton``, ``sensors``, ``status``: a thread
reading the daemon's ZeroMQ stream, or the daemon itself), as JSON, to every connected page
(``GET /events``,
``text/event-stream``). A page that falls behind loses the oldest events of its own bounded queue,
never the others' (the bridge counts them: ``bridge`` events, once a second). A new page gets the
last skeleton and status at once. Only loopback addresses are served (and only ``Host`` headers
naming loopback, against DNS rebinding); the files served are the package's, by a fixed list.
"""

from __future__ import annotations

import ipaddress
import json
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any, Final

import structlog

from wiimocapd.errors import ConfigError, WiimocapError
from wiimocapd.publish.publisher import Subscriber

log = structlog.get_logger("wiimocapd.viewer")

DEFAULT_HTTP: Final = "127.0.0.1:8765"
MAX_CLIENTS: Final = 16
"""More pages than this get 503: each holds a thread and a queue."""
QUEUE_EVENTS: Final = 240
"""Events a page may lag behind (~1 s of poses and sensors) before its oldest are dropped."""
TOPICS: Final = ("pose", "skeleton", "sensors", "status")
KEEPALIVE_S: Final = 5.0

_FILES: Final = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/viewer.js": ("viewer.js", "text/javascript; charset=utf-8"),
    "/viewer.css": ("viewer.css", "text/css; charset=utf-8"),
    "/skeleton.mjs": ("skeleton.mjs", "text/javascript; charset=utf-8"),
}


def parse_http(text: str) -> tuple[str, int]:
    """``HOST:PORT`` of the page; ConfigError unless the host is a loopback address."""
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ConfigError(f"--http: expected HOST:PORT such as {DEFAULT_HTTP}, got {text!r}")
    if host != "localhost":
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise ConfigError(f"--http: {host!r} is not a loopback address; the viewer serves "
                              f"this machine only (use an SSH tunnel to look from elsewhere)")
    return host, int(port)


def _loopback_host_header(value: str | None) -> bool:
    """The request's ``Host`` names this machine (a page on another site cannot rebind to us)."""
    if not value:
        return False
    host = value.rsplit(":", 1)[0] if not value.startswith("[") else value[1:].split("]")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Client:
    """One page's bounded event queue."""

    def __init__(self) -> None:
        self.queue: deque[bytes] = deque(maxlen=QUEUE_EVENTS)
        self.cond = threading.Condition()
        self.dropped = 0
        self.closed = False

    def push(self, event: bytes) -> None:
        with self.cond:
            if len(self.queue) == self.queue.maxlen:
                self.dropped += 1
            self.queue.append(event)
            self.cond.notify()

    def take(self, timeout_s: float) -> list[bytes]:
        with self.cond:
            if not self.queue and not self.closed:
                self.cond.wait(timeout_s)
            out = list(self.queue)
            self.queue.clear()
            return out


def sse(event: str, data: Any) -> bytes:
    """One server-sent event (``event:`` line, one ``data:`` line of compact JSON)."""
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return f"event: {event}\ndata: {payload}\n\n".encode()


class Bridge:
    """Messages -> every page's queue; keeps the last skeleton and status for new pages.

    :meth:`publish` is called with each decoded stream message (by :class:`ZmqBridge`'s
    thread, or by a daemon output directly); it never blocks on a page.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.clients: set[_Client] = set()
        self.lock = threading.Lock()
        self.latest: dict[str, bytes] = {}
        self.received = 0
        self.bad = 0
        self._next_report = time.monotonic() + 1.0

    def start(self) -> None:
        """Nothing to start: messages are pushed."""

    def stop(self) -> None:
        """Nothing to stop."""

    def add(self) -> _Client | None:
        with self.lock:
            if len(self.clients) >= MAX_CLIENTS:
                return None
            client = _Client()
            self.clients.add(client)
            for topic in ("skeleton", "status"):
                if topic in self.latest:
                    client.push(self.latest[topic])
            return client

    def remove(self, client: _Client) -> None:
        with self.lock:
            self.clients.discard(client)
        with client.cond:
            client.closed = True
            client.cond.notify()

    def broadcast(self, event: bytes, keep_as: str | None = None) -> None:
        with self.lock:
            if keep_as is not None:
                self.latest[keep_as] = event
            clients = list(self.clients)
        for c in clients:
            c.push(event)

    def publish(self, topic: str, body: Any) -> None:
        """One stream message (``pose``, ``skeleton`` ...) to every page."""
        self.received += 1
        try:
            event = sse(topic, body)
        except (TypeError, ValueError):  # NaN or a non-JSON value: the wire refuses them too
            self.bad += 1
            return
        self.broadcast(event, topic if topic in ("skeleton", "status") else None)
        self.tick()

    def tick(self) -> None:
        """Once a second, a ``bridge`` event: what the pages were sent and lost."""
        now = time.monotonic()
        if now < self._next_report:
            return
        self._next_report = now + 1.0
        with self.lock:
            dropped = sum(c.dropped for c in self.clients)
        self.broadcast(sse("bridge", {"endpoint": self.source, "received": self.received,
                                      "dropped": dropped, "bad": self.bad}))


class ZmqBridge(Bridge):
    """A daemon's ZeroMQ stream (SUB, in a thread) -> the pages."""

    def __init__(self, endpoint: str, context: Any = None) -> None:
        super().__init__(endpoint)
        self.context = context
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._run, name="viewer-bridge", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self.stop_event.set()
        self.thread.join(timeout=2.0)

    def _run(self) -> None:
        with Subscriber(self.source, TOPICS, rcvhwm=200, context=self.context) as sub:
            while not self.stop_event.is_set():
                try:
                    msg = sub.recv(timeout_s=0.2)
                except WiimocapError as err:  # a malformed message: count, keep going
                    self.bad += 1
                    if self.bad == 1 or self.bad % 1000 == 0:
                        log.warning("viewer_bad_message", error=str(err), count=self.bad)
                    continue
                if msg is not None:
                    self.publish(*msg)
                else:
                    self.tick()


class _Handler(BaseHTTPRequestHandler):
    server: ViewerServer
    server_version = "wiimocapd-viewer"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        log.debug("viewer_request", line=format % args)

    def _refuse(self, status: HTTPStatus, text: str) -> None:
        body = (text + "\n").encode()
        self.send_response(status)
        self.send_header("Content-Type", "text/plain; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        if not _loopback_host_header(self.headers.get("Host")):
            self._refuse(HTTPStatus.FORBIDDEN, "the viewer answers to a loopback Host only")
            return
        path = self.path.split("?", 1)[0]
        if path == "/events":
            self._events()
            return
        if path not in _FILES:
            self._refuse(HTTPStatus.NOT_FOUND, "not found")
            return
        name, ctype = _FILES[path]
        body = self.server.static(name)
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-cache")
        self.send_header("Content-Security-Policy",
                         "default-src 'self'; img-src 'self' data:; style-src 'self'")
        self.end_headers()
        self.wfile.write(body)

    def _events(self) -> None:
        client = self.server.bridge.add()
        if client is None:
            self._refuse(HTTPStatus.SERVICE_UNAVAILABLE, f"more than {MAX_CLIENTS} pages open")
            return
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-cache")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        try:
            self.wfile.write(b"retry: 1000\n\n")
            self.wfile.flush()
            while not self.server.stopping.is_set():
                events = client.take(KEEPALIVE_S)
                self.wfile.write(b"".join(events) if events else b": keepalive\n\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass
        finally:
            self.server.bridge.remove(client)


class ViewerServer(ThreadingHTTPServer):
    """The viewer's HTTP server; :meth:`serve` until stopped."""

    daemon_threads = True

    def __init__(self, http: str, endpoint: str | Bridge, context: Any = None) -> None:
        host, port = parse_http(http)
        self.stopping = threading.Event()
        self.bridge = endpoint if isinstance(endpoint, Bridge) else ZmqBridge(endpoint, context)
        self._static: dict[str, bytes] = {}
        try:
            super().__init__((host, port), _Handler)
        except OSError as err:
            raise WiimocapError(f"--http {http}: cannot listen: {err}") from err

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        host = str(host)
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    def static(self, name: str) -> bytes:
        if name not in self._static:
            self._static[name] = resources.files("wiimocapd.viewer").joinpath(
                "static", name).read_bytes()
        return self._static[name]

    def serve(self, seconds: float | None = None) -> None:
        """Run until ``seconds`` passed (None: until interrupted); closes everything after."""
        self.bridge.start()
        stopper = None
        if seconds is not None:
            stopper = threading.Timer(seconds, self.shutdown)
            stopper.daemon = True
            stopper.start()
        try:
            self.serve_forever(poll_interval=0.2)
        finally:
            if stopper is not None:
                stopper.cancel()
            self.stopping.set()
            with self.bridge.lock:
                clients = list(self.bridge.clients)
            for c in clients:
                self.bridge.remove(c)
            self.bridge.stop()
            self.server_close()
