"""The ZeroMQ pose stream (``[publish]``, or ``[[output]] kind = "zmq"``): skeleton, status,
pose and sensors topics, msgpack, on an XPUB socket of its own thread.

The wire format is :mod:`wiimocapd.publish.wire` (docs/wire-format.md); the socket, its peer
guard and its thread are :mod:`wiimocapd.publish`. This module only turns the daemon's frames
into those messages, in the order a client expects within a tick: the skeleton when due (at
start, when it changes, then every second), the status when given, then ``pose`` and
``sensors``.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import structlog

from ..config import check_bool, check_int, check_optional_path
from ..errors import WiimocapError
from ..publish import wire
from ..publish.publisher import (
    DEFAULT_ENDPOINT,
    SkeletonBeacon,
    ZmqPublisher,
    check_endpoint,
    is_remote_endpoint,
    load_curve_public_keys,
    load_curve_secret_key,
)
from ..publish.sender import PublisherThread
from .base import OutputEnv, OutputFailed, PoseFrame, StatusFrame
from .registry import Problem, register_output

if TYPE_CHECKING:
    from ..skeleton.skeleton import Skeleton

log = structlog.get_logger("wiimocapd.daemon")

#: Seconds between two skeleton messages at most (late joiners can read poses within one).
SKELETON_PERIOD_S = 1.0


@dataclass(frozen=True)
class ZmqSettings:
    """ZeroMQ PUB endpoints and their safety switches (see docs/wire-format.md)."""

    endpoints: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    allow_remote: bool = False
    curve_secret_key_file: str | None = None
    curve_client_keys_file: str | None = None
    """Allow-list of client public keys; None accepts any CURVE client (encryption only)."""
    sndhwm: int = 100
    max_subscribers: int = 64
    """Live connections accepted on the tcp/ipc endpoints; more are shut down at once."""


_KEYS = ("endpoints", "allow_remote", "curve_secret_key_file", "curve_client_keys_file",
         "sndhwm", "max_subscribers")


def parse_zmq_settings(raw: Mapping[str, Any], problem: Problem,
                       where: str = "publish") -> ZmqSettings:
    """ZmqSettings from a ``[publish]`` table (or an ``[[output]]`` of kind zmq, at
    ``where``); endpoints are checked against ``allow_remote``."""
    from ..config import unknown_keys

    unknown_keys(raw, _KEYS, problem)
    allow_remote, bad = check_bool(raw.get("allow_remote", False))
    if bad:
        problem("allow_remote", bad)
        allow_remote = False
    endpoints = raw.get("endpoints", [DEFAULT_ENDPOINT])
    if isinstance(endpoints, str):  # a single --endpoint flag
        endpoints = [endpoints]
    if not isinstance(endpoints, list | tuple) or not endpoints:
        problem("endpoints", f"expected a non-empty list of endpoints, got {endpoints!r}")
        endpoints = [DEFAULT_ENDPOINT]
    for i, e in enumerate(endpoints):
        if bad := check_endpoint(e, allow_remote=allow_remote):
            problem(f"endpoints[{i}]", bad)
    if not all(isinstance(e, str) for e in endpoints):
        endpoints = [DEFAULT_ENDPOINT]  # reported above
    elif len(set(endpoints)) != len(endpoints):
        problem("endpoints", "lists an endpoint twice")
    key_file, bad = check_optional_path(raw.get("curve_secret_key_file"))
    if bad:
        problem("curve_secret_key_file", bad)
    clients_file, bad = check_optional_path(raw.get("curve_client_keys_file"))
    if bad:
        problem("curve_client_keys_file", bad)
    if clients_file and not key_file:
        problem("curve_client_keys_file", f"needs {where}.curve_secret_key_file")
    sndhwm, bad = check_int(1, 1_000_000)(raw.get("sndhwm", 100))
    if bad:
        problem("sndhwm", bad)
        sndhwm = 100
    max_subscribers, bad = check_int(1, 1024)(raw.get("max_subscribers", 64))
    if bad:
        problem("max_subscribers", bad)
        max_subscribers = 64
    return ZmqSettings(endpoints=tuple(endpoints), allow_remote=allow_remote,
                       curve_secret_key_file=key_file, curve_client_keys_file=clients_file,
                       sndhwm=sndhwm, max_subscribers=max_subscribers)


def warn_if_open(pc: ZmqSettings, curve: bool) -> None:
    """One warning when the stream is served beyond this host without encryption."""
    remote = [e for e in pc.endpoints if is_remote_endpoint(e)]
    if remote and not curve:
        log.warning("publish_unencrypted_remote", endpoints=remote,
                    keys=["publish.allow_remote", "publish.curve_secret_key_file"],
                    hint="anyone who can reach these interfaces can read the stream; set "
                         "publish.curve_secret_key_file (docs/wire-format.md, CURVE)")


def _curve_keys(pc: ZmqSettings) -> tuple[str | None, list[str] | None]:
    secret = load_curve_secret_key(pc.curve_secret_key_file) \
        if pc.curve_secret_key_file else None
    clients = load_curve_public_keys(pc.curve_client_keys_file) \
        if pc.curve_client_keys_file else None
    return secret, clients


def status_body(status: StatusFrame) -> dict[str, Any]:
    """The ``status`` message of a status frame (the viewer output sends it too)."""
    return wire.status_message(t=status.t, controllers=status.controllers,
                               mounting=status.stages.get("calibration"))


def frame_messages(frame: PoseFrame) -> list[tuple[str, dict[str, Any]]]:
    """A tick's ``pose`` and ``sensors`` messages (the viewer output sends them too)."""
    blend = frame.blend
    return [
        (wire.TOPIC_POSE, wire.pose_message(
            seq=frame.seq, t=frame.t, t_pub=frame.t_pub, joints_version=frame.joints_version,
            quat=frame.quat, fresh=frame.fresh, cluster=frame.cluster,
            blend=None if blend is None else list(blend), missing=frame.missing,
            flags=frame.flags)),
        (wire.TOPIC_SENSORS, wire.sensors_message(
            seq=frame.seq, t=frame.t, names=frame.sensor_names, accel_g=frame.accel_g,
            fresh=frame.fresh, ticks_since_fresh=frame.ticks_since_fresh)),
    ]


#: How long a ``--fast`` replay's socket may take at exit to hand its last messages to slow
#: subscribers (a live daemon drops them: SIGTERM must end it within a second).
REPLAY_LINGER_S: Final = 10.0


@register_output("zmq")
class ZmqOutput:
    """The pose stream on ZeroMQ; :meth:`send_pose` only encodes and queues (never blocks a
    live tick; a ``--fast`` replay waits for room instead of dropping)."""

    parse_settings = staticmethod(parse_zmq_settings)

    def __init__(self, settings: ZmqSettings, env: OutputEnv) -> None:
        self.settings = settings
        self.env = env
        self._wait = not env.realtime
        self._pub: PublisherThread | None = None
        self._curve: tuple[str | None, list[str] | None] = (None, None)
        self._beacon = SkeletonBeacon(SKELETON_PERIOD_S)
        self._skeleton: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._closed = False

    # -- life cycle --------------------------------------------------------------------------
    def open(self) -> None:
        """Bind the endpoints (ConfigError naming the problem) and start the thread."""
        self._pub = self._bind(self.settings)

    def _bind(self, pc: ZmqSettings) -> PublisherThread:
        secret, clients = _curve_keys(pc)
        pub = ZmqPublisher(pc.endpoints, sndhwm=pc.sndhwm, allow_remote=pc.allow_remote,
                           curve_secret_key=secret, curve_client_keys=clients,
                           context=self.env.zmq_context, xpub=True,
                           max_subscribers=pc.max_subscribers,
                           linger_s=0.0 if self.env.realtime else REPLAY_LINGER_S)
        self._curve = (secret, clients)
        log.info("publisher_bound", endpoints=pub.endpoints, sndhwm=pc.sndhwm,
                 curve=secret is not None, max_subscribers=pc.max_subscribers)
        warn_if_open(pc, secret is not None)
        return PublisherThread(pub)

    def reload(self, pc: ZmqSettings) -> None:
        """Apply changed settings (reload thread). Endpoints, ``sndhwm``, ``max_subscribers``
        and ``allow_remote`` change on the running socket, so subscribers of an endpoint that
        stays keep streaming without a gap; other CURVE keys need a new socket (every subscriber
        reconnects). On failure the old settings stay and the error is raised."""
        old = self.settings
        pub = self._pub
        assert pub is not None
        try:
            secret, clients = _curve_keys(pc)
            if (secret, clients) != self._curve:
                log.warning("publisher_rebuilt", reason="CURVE keys changed",
                            effect="every subscriber reconnects")
                with self._lock:
                    pub.close()
                    try:
                        new = self._bind(pc)
                    except WiimocapError:
                        self._pub = self._bind(old)
                        raise
                    if self._closed:  # the daemon stopped meanwhile
                        new.close()
                    self._pub = new
            elif pc != old:
                pub.rebind(pc.endpoints, allow_remote=pc.allow_remote)
                if pc.sndhwm != old.sndhwm:
                    pub.set_sndhwm(pc.sndhwm)
                if pc.max_subscribers != old.max_subscribers:
                    pub.set_max_subscribers(pc.max_subscribers)
                log.info("publisher_rebound", endpoints=pub.endpoints, sndhwm=pc.sndhwm,
                         max_subscribers=pc.max_subscribers)
                warn_if_open(pc, secret is not None)
        except WiimocapError as err:
            log.error("rebind_failed", error=str(err), kept=list(old.endpoints))
            raise
        self.settings = pc

    def close(self) -> None:
        with self._lock:
            self._closed = True
            if self._pub is not None:
                self._pub.close(timeout_s=1.0 if self.env.realtime else REPLAY_LINGER_S + 1.0)

    # -- the tick ----------------------------------------------------------------------------
    def poll(self) -> None:
        pub = self._pub
        if pub is not None and pub.failed is not None:
            raise OutputFailed(f"publisher thread failed: {pub.failed}")

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until a first subscriber (``--wait-subscriber``), ``timeout_s`` or ``stop``."""
        assert self._pub is not None
        return self._pub.wait_for_subscriber(timeout_s, stop)

    def send_skeleton(self, skeleton: Skeleton) -> None:
        """Sent with the next status or pose (the beacon re-sends it every second)."""
        self._skeleton = wire.skeleton_message_of(skeleton)

    def _publish(self, topic: str, body: Mapping[str, Any], kick: bool = True) -> None:
        assert self._pub is not None
        self._pub.publish(topic, body, wait=self._wait, kick=kick)

    def _skeleton_if_due(self, t: float) -> None:
        sk = self._skeleton
        if sk is not None and self._beacon.due(t, int(sk["joints_version"])):
            self._publish(wire.TOPIC_SKELETON, sk)

    def send_status(self, status: StatusFrame) -> None:
        self._skeleton_if_due(status.t)
        self._publish(wire.TOPIC_STATUS, status_body(status))

    def send_pose(self, frame: PoseFrame) -> None:
        self._skeleton_if_due(frame.t)
        messages = frame_messages(frame)
        for i, (topic, body) in enumerate(messages):  # one wake-up of the sender per tick
            self._publish(topic, body, kick=i == len(messages) - 1)

    # -- figures -----------------------------------------------------------------------------
    @property
    def endpoints(self) -> list[str]:
        return [] if self._pub is None else self._pub.endpoints

    def stats(self) -> dict[str, Any]:
        """For ``daemon_stats`` and ``daemon_stopped``."""
        pub = self._pub
        if pub is None:
            return {}
        return {"sent": pub.sent, "send_refused": pub.dropped, "subscribers": pub.subscribers,
                "subscribers_dropped": sum(pub.guard_cuts.values())}
