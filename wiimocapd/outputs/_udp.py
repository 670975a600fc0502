"""What the OSC outputs (VMC, VRChat) share: a UDP sender and the output's life cycle.

A VMC or VRChat receiver that is not running yet is the normal case (the user starts the app
after the daemon), so a refused or failed datagram is counted and logged once a minute, not
fatal, and the next frame tries again. Sends are non-blocking; targets are loopback by default.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import structlog

from wiimocapd.client import StreamSkeleton
from wiimocapd.errors import ConfigError

log = structlog.get_logger("wiimocapd.outputs")

LOG_EVERY_S = 60.0


def parse_target(text: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) -> (host, port); ConfigError naming ``what``."""
    host, sep, port = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"{what}: expected HOST:PORT such as 127.0.0.1:39539, got {text!r}")
    return host, int(port)


class UdpSender:
    """Sends datagrams to one ``(host, port)``; ``sent``/``failed`` count them."""

    def __init__(self, host: str, port: int, name: str) -> None:
        self.host, self.port, self.name = host, port, name
        self._sock: socket.socket | None = None
        self._addr: Any = None
        self.sent = 0
        self.failed = 0
        self._last_log = -LOG_EVERY_S

    def open(self) -> None:
        """Resolve the target and open the socket (ConfigError when the host does not resolve)."""
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(
                self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as err:
            raise ConfigError(f"{self.name}: cannot resolve {self.host!r}: {err}") from err
        self._sock = socket.socket(family, kind, proto)
        self._sock.setblocking(False)
        self._addr = addr
        log.info("output_opened", output=self.name, target=f"{self.host}:{self.port}")

    def send(self, packets: list[bytes]) -> None:
        """Send each packet; a full buffer or an absent receiver drops it (counted)."""
        if self._sock is None:
            return
        for p in packets:
            try:
                self._sock.sendto(p, self._addr)
                self.sent += 1
            except OSError as err:
                self.failed += 1
                now = time.monotonic()
                if now - self._last_log >= LOG_EVERY_S:
                    self._last_log = now
                    log.warning("output_send_failed", output=self.name,
                                target=f"{self.host}:{self.port}", error=str(err),
                                failed=self.failed)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            log.info("output_closed", output=self.name, sent=self.sent, failed=self.failed)


DEFAULT_HEIGHT_M = 1.70
"""``[body] height_m`` when not configured."""


class Encoder(Protocol):
    def packets(self, quat: Sequence[Sequence[float]], t: float,
                tracking: bool = True) -> list[bytes]: ...


def stream_skeleton(skeleton: Any) -> StreamSkeleton:
    """The daemon's skeleton (a Skeleton, or its ``skeleton`` message) as a client reads it:
    the outputs use the same message and maths as every subscriber."""
    from wiimocapd.publish.wire import skeleton_message_of

    return StreamSkeleton.from_message(
        skeleton if isinstance(skeleton, Mapping) else skeleton_message_of(skeleton))


def pose_parts(frame: Any) -> tuple[Any, float, bool]:
    """(rotations, time, tracking ok) of a pose frame or a decoded ``pose`` message."""
    if isinstance(frame, Mapping):
        quat, t, flags = frame["quat"], frame["t"], frame.get("flags", ())
        missing = frame.get("missing", ())
    else:
        quat, t = frame.quat, frame.t
        flags, missing = getattr(frame, "flags", ()), getattr(frame, "missing", ())
    quat = quat.tolist() if hasattr(quat, "tolist") else quat
    return quat, float(t), not missing and "no_sensors" not in flags


@dataclass(frozen=True)
class OscSettings:
    """An ``[[output]]`` table of an OSC output: where to send (``HOST:PORT``)."""

    target: str


class OscOutput:
    """An output that sends each pose as OSC datagrams to one ``HOST:PORT``; a subclass names
    its ``kind``, ``default_target`` and how a skeleton becomes an :class:`Encoder`.
    ``[body] height_m`` of the configuration scales the positions."""

    kind: ClassVar[str]
    default_target: ClassVar[str]

    @classmethod
    def parse_settings(cls, table: Mapping[str, Any], problem: Callable[[str, str], None],
                       where: str = "output") -> OscSettings:
        """``target = "HOST:PORT"`` (default :attr:`default_target`), nothing else."""
        from wiimocapd.config import unknown_keys

        unknown_keys(table, ("target",), problem)
        target = table.get("target", cls.default_target)
        try:
            parse_target(target, f"{where}.target")
        except ConfigError:
            problem("target", f"expected HOST:PORT such as {cls.default_target}, got {target!r}")
            target = cls.default_target
        return OscSettings(str(target))

    def __init__(self, settings: OscSettings | str | None = None, env: Any = None) -> None:
        target = settings.target if isinstance(settings, OscSettings) else settings
        host, port = parse_target(target or self.default_target, f"{self.kind} target")
        config = getattr(env, "config", None)
        self.height_m = config.body.height_m if config is not None else DEFAULT_HEIGHT_M
        self.sender = UdpSender(host, port, self.kind)
        self.encoder: Encoder | None = None
        self._version: int | None = None

    def encoder_for(self, skeleton: StreamSkeleton) -> Encoder:
        raise NotImplementedError

    def open(self) -> None:
        self.sender.open()

    def send_skeleton(self, skeleton: Any) -> None:
        """A new encoder when the skeleton changed; poses wait for the first one."""
        sk = stream_skeleton(skeleton)
        if sk.joints_version != self._version:
            self.encoder = self.encoder_for(sk)
            self._version = sk.joints_version

    def send_pose(self, frame: Any) -> None:
        if self.encoder is not None:
            self.sender.send(self.encoder.packets(*pose_parts(frame)))

    def send_status(self, status: Any) -> None:
        """Neither protocol has a status message (VMC's ``/VMC/Ext/OK`` goes with each pose)."""

    def poll(self) -> None:
        """Nothing to read: both protocols are one-way here."""

    def close(self) -> None:
        self.sender.close()

    def stats(self) -> dict[str, Any]:
        """For the daemon's ``daemon_stats`` / ``daemon_stopped`` lines."""
        return {f"{self.kind}_sent": self.sender.sent, f"{self.kind}_failed": self.sender.failed}
