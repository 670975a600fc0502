"""The browser viewer inside the daemon: ``[[output]] kind = "viewer"`` serves the page itself.

The same page and server as ``wiimocapd view`` (:mod:`wiimocapd.viewer.server`), fed from the
tick instead of a ZeroMQ subscription: no extra process, no extra hop. Loopback only
(``http = "127.0.0.1:8765"``). The tick only turns the frame into the stream's messages and
queues them per page (bounded, oldest dropped); the pages are written from the server's threads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError
from ..publish import wire
from ..viewer.server import DEFAULT_HTTP, Bridge, ViewerServer, parse_http
from .base import OutputEnv, OutputFailed, PoseFrame, StatusFrame
from .registry import register_output
from .zmq import frame_messages, status_body


@dataclass(frozen=True)
class ViewerSettings:
    """Where to serve the page: a loopback ``HOST:PORT``."""

    http: str = DEFAULT_HTTP


@register_output("viewer")
class ViewerOutput:
    """Serves the live viewer page; every tick's pose goes to the open pages."""

    @staticmethod
    def parse_settings(table: Mapping[str, Any], problem: Callable[[str, str], None],
                       where: str = "output") -> ViewerSettings:
        from ..config import unknown_keys

        unknown_keys(table, ("http",), problem)
        http = table.get("http", DEFAULT_HTTP)
        try:
            parse_http(http)
        except ConfigError as err:
            problem("http", str(err).removeprefix("--http: "))
            http = DEFAULT_HTTP
        return ViewerSettings(str(http))

    def __init__(self, settings: ViewerSettings, env: OutputEnv | None = None) -> None:
        self.settings = settings
        self.bridge = Bridge("daemon")
        self.server: ViewerServer | None = None
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        self.server = ViewerServer(self.settings.http, self.bridge)
        self._thread = threading.Thread(target=self.server.serve, name="viewer-http",
                                        daemon=True)
        self._thread.start()

    @property
    def url(self) -> str | None:
        return None if self.server is None else self.server.url

    def send_skeleton(self, skeleton: Any) -> None:
        self.bridge.publish(wire.TOPIC_SKELETON, wire.skeleton_message_of(skeleton))

    def send_status(self, status: StatusFrame) -> None:
        self.bridge.publish(wire.TOPIC_STATUS, status_body(status))

    def send_pose(self, frame: PoseFrame) -> None:
        if self.bridge.clients:  # nobody looking: nothing to build
            for topic, body in frame_messages(frame):
                self.bridge.publish(topic, body)

    def poll(self) -> None:
        if self._thread is not None and not self._thread.is_alive():
            raise OutputFailed("the viewer's HTTP server stopped")

    def close(self) -> None:
        if self.server is not None:
            self.server.shutdown()
            if self._thread is not None:
                self._thread.join(timeout=5)
            self.server = None
            self._thread = None

    def stats(self) -> dict[str, Any]:
        return {"viewer_pages": len(self.bridge.clients), "viewer_sent": self.bridge.received}
