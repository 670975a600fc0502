"""ZeroMQ PUB side of the stream: one socket, one owner thread, never blocks the 60 Hz tick.

A PUB socket keeps one queue per subscriber, bounded by SNDHWM; when a slow or stalled
subscriber's queue is full, libzmq drops that subscriber's messages and the others carry on
(zmq_socket(3), "ZMQ_PUB ... Action in mute state: Drop"). We also send with ``NOBLOCK`` and
count ``zmq.Again``, so nothing a client does can stall the pipeline.

Nothing a peer sends is held without a bound (:mod:`wiimocapd.publish.guard`): frames over
``ZMQ_MAXMSGSIZE`` drop the peer, a :class:`~wiimocapd.publish.guard.PeerGuard` caps connections
and what each may send, and the subscriptions read here are bounded per call and in number.

pyzmq sockets are not thread-safe: the thread that first publishes owns the socket, and
``close()`` must come from it too (:class:`~wiimocapd.publish.sender.PublisherThread` runs one
in a thread of its own). Wire format: :mod:`wiimocapd.publish.wire`.
"""

from __future__ import annotations

import ipaddress
import re
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Final, cast

import zmq

from wiimocapd.errors import ConfigError
from wiimocapd.publish import wire
from wiimocapd.publish.guard import DEFAULT_MAX_PEERS, MAX_INBOUND_MESSAGE, PeerGuard

DEFAULT_ENDPOINT: Final = "tcp://127.0.0.1:5556"
_LOCAL_NAMES: Final = frozenset({"localhost", "lo"})
_TCP_RE: Final = re.compile(r"tcp://(?P<host>\[[^\]]*\]|[^:/\[\]]+):(?P<port>\*|!|\d{1,5})")
#: Subscription messages read per :meth:`ZmqPublisher.poll_subscriptions` call (the rest wait
#: for the next call: a flood never holds the caller).
MAX_SUBSCRIPTIONS_PER_POLL: Final = 256
#: Distinct subscriptions the socket may hold. Every useful one is a prefix of a topic (24 of
#: them); past this many the guard cuts the peer that has sent the most.
MAX_TOPICS: Final = 1024
#: Inbound queue of an XPUB socket (subscription messages waiting to enter libzmq's trie).
XPUB_RCVHWM: Final = 64


def check_endpoint(endpoint: str, *, allow_remote: bool = False) -> str:
    """Return a problem with a bind endpoint as text ("" when fine), without touching a socket.

    Allowed: ``tcp://<loopback>:<port>`` (127.0.0.0/8, ``[::1]``, ``localhost``, ``lo``),
    ``ipc://<path>``, ``inproc://<name>``; any other tcp interface only with ``allow_remote``.
    Port ``*`` binds an ephemeral port (see :attr:`ZmqPublisher.endpoints`).
    """
    if not isinstance(endpoint, str):
        return f"expected a str endpoint, got {type(endpoint).__name__}"
    scheme, sep, rest = endpoint.partition("://")
    if not sep or not rest:
        return f"not a ZeroMQ endpoint: {endpoint!r} (expected e.g. {DEFAULT_ENDPOINT!r})"
    if scheme in ("ipc", "inproc"):
        return ""
    if scheme != "tcp":
        return f"transport {scheme!r} not supported (use tcp://, ipc:// or inproc://)"
    m = _TCP_RE.fullmatch(endpoint)
    if m is None:
        return f"expected tcp://<interface>:<port>, got {endpoint!r}"
    port = m["port"]
    if port.isdigit() and not 0 < int(port) < 65536:
        return f"port out of range in {endpoint!r}"
    if _is_loopback(m["host"]) or allow_remote:
        return ""
    return (
        f"{endpoint!r} is not a loopback address; set publish.allow_remote = true "
        "(and consider CURVE, docs/wire-format.md) to serve other hosts"
    )


def is_remote_endpoint(endpoint: str) -> bool:
    """True for a tcp endpoint on an interface other hosts can reach (``*``, ``0.0.0.0``, a LAN
    address or name)."""
    m = _TCP_RE.fullmatch(endpoint) if isinstance(endpoint, str) else None
    return m is not None and not _is_loopback(m["host"])


def _is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and the names that can only mean loopback."""
    if host.lower() in _LOCAL_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # '*', an interface name like 'eth0', or a hostname
        return False


def generate_curve_keypair() -> tuple[str, str]:
    """A new CURVE key pair ``(public, secret)`` as Z85 text (``wiimocapd keygen``)."""
    if not zmq.has("curve"):
        raise ConfigError("this libzmq was built without CURVE support")
    public, secret = zmq.curve_keypair()
    return public.decode("ascii"), secret.decode("ascii")


def load_curve_secret_key(path: str | Path) -> str:
    """Read a Z85 CURVE secret key from a file holding just the key or a ZeroMQ certificate.

    The certificate form is what ``zmq.auth.create_certificates`` writes (``*.key_secret``).
    """
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(
            f"publish.curve_secret_key_file: cannot read {str(path)!r}: {err}"
        ) from err
    m = re.search(r'secret-key\s*=\s*"([^"]{40})"', text)
    key = m[1] if m else text.strip()
    if len(key) != 40:
        raise ConfigError(
            f"publish.curve_secret_key_file: {str(path)!r} holds no 40-character Z85 secret key"
        )
    return key


def load_curve_public_keys(path: str | Path) -> list[str]:
    """Read the CURVE client allow-list: a Z85 key (plus a label) per line; ``# ...`` lines skip.

    Z85 itself uses ``#``, so a first word of exactly 40 characters is always a key.
    """
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(
            f"publish.curve_client_keys_file: cannot read {str(path)!r}: {err}"
        ) from err
    keys = []
    for n, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words or (words[0].startswith("#") and len(words[0]) != 40):
            continue
        key = words[0]
        if len(key) != 40:
            raise ConfigError(
                f"publish.curve_client_keys_file: {str(path)}:{n}: not a 40-character Z85 key"
            )
        keys.append(key)
    return keys


class ZmqPublisher:
    """Owns one PUB socket bound to every endpoint; ``publish`` never blocks.

    Parameters
    ----------
    endpoints : sequence of str
        Where to bind, default ``tcp://127.0.0.1:5556`` only (see :func:`check_endpoint`).
    sndhwm : int
        Messages queued per subscriber before that subscriber starts losing them (100 ~ 1 s of
        poses plus side topics): a stalled game never delays the others or the tick.
    linger_s : float
        How long ``close()`` keeps trying to deliver queued messages; 0 drops them.
    curve_secret_key : str or bytes, optional
        Z85 server secret key: every endpoint of the socket then requires CURVE.
    curve_client_keys : iterable of str, optional
        Z85 public keys allowed to connect (with CURVE); None lets any client that knows the
        server's public key in (encryption without client authentication).
    allow_remote : bool
        Permit tcp endpoints on non-loopback interfaces.
    context : zmq.Context, optional
        Shared context (needed for ``inproc://``); otherwise a private one, terminated on close.
    xpub : bool
        Use an XPUB socket (same delivery as PUB) so that subscriptions can be seen: the daemon
        uses it to wait for a first subscriber (:meth:`wait_for_subscriber`) and to count
        subscription events. Subscription messages are read by :meth:`poll_subscriptions`.
    max_subscribers : int
        Live tcp/ipc connections accepted; more are shut down at once (``publish.max_subscribers``).
    """

    def __init__(
        self,
        endpoints: Sequence[str] = (DEFAULT_ENDPOINT,),
        *,
        sndhwm: int = 100,
        linger_s: float = 0.0,
        curve_secret_key: str | bytes | None = None,
        curve_client_keys: Iterable[str | bytes] | None = None,
        allow_remote: bool = False,
        context: zmq.Context[Any] | None = None,
        xpub: bool = False,
        max_subscribers: int = DEFAULT_MAX_PEERS,
    ) -> None:
        if isinstance(endpoints, str):
            endpoints = [endpoints]
        problems = [p for e in endpoints if (p := check_endpoint(e, allow_remote=allow_remote))]
        if not endpoints:
            problems.append("no endpoints given")
        if sndhwm < 1:
            problems.append(f"sndhwm: expected >= 1, got {sndhwm}")
        if max_subscribers < 1:
            problems.append(f"max_subscribers: expected >= 1, got {max_subscribers}")
        if curve_client_keys is not None and curve_secret_key is None:
            problems.append("curve_client_keys needs curve_secret_key")
        if problems:
            raise ConfigError("; ".join(problems))
        self.sent = 0
        self.dropped = 0
        self.subscribes = 0
        """Subscribe events seen by :meth:`poll_subscriptions` (XPUB only; first per topic)."""
        self.topics: set[bytes] = set()
        """Distinct subscriptions the socket holds (XPUB only), at most ``4 * MAX_TOPICS`` kept."""
        self.allow_remote = allow_remote
        self.max_subscribers = max_subscribers
        self._owner: int | None = None
        self._own_context = context is None
        self._context = zmq.Context() if context is None else context
        self._auth: Any = None
        self._guard: PeerGuard | None = None
        self._xpub = xpub
        self._socket = self._context.socket(zmq.XPUB if xpub else zmq.PUB)
        self._bound: dict[str, str] = {}
        try:
            self._socket.setsockopt(zmq.LINGER, int(linger_s * 1000))
            self._socket.setsockopt(zmq.SNDHWM, sndhwm)
            self._socket.setsockopt(zmq.MAXMSGSIZE, MAX_INBOUND_MESSAGE)
            if xpub:
                self._socket.setsockopt(zmq.RCVHWM, XPUB_RCVHWM)
            if any("[" in e for e in endpoints):
                self._socket.setsockopt(zmq.IPV6, 1)
            if curve_secret_key is not None:
                self._setup_curve(curve_secret_key, curve_client_keys)
            for e in endpoints:
                self._bind(e)
        except zmq.ZMQError as err:
            self._teardown()
            raise ConfigError(f"publish: cannot bind {list(endpoints)}: {err}") from err

    @property
    def endpoints(self) -> list[str]:
        """Endpoints actually bound, with ephemeral ports resolved."""
        return list(self._bound.values())

    @property
    def configured_endpoints(self) -> list[str]:
        """The endpoints as given (``tcp://127.0.0.1:*`` stays so), in bind order."""
        return list(self._bound)

    def _bind(self, endpoint: str) -> None:
        """Bind one endpoint; a guard starts with the first tcp or ipc one."""
        if self._guard is None and not endpoint.startswith("inproc://"):
            self._guard = PeerGuard(self._socket, max_peers=self.max_subscribers)
        self._socket.bind(endpoint)
        self._bound[endpoint] = self._socket.getsockopt_string(zmq.LAST_ENDPOINT)

    def rebind(self, endpoints: Sequence[str], *, allow_remote: bool | None = None) -> None:
        """Bind the endpoints that are new and unbind the ones no longer listed; the others, and
        their subscribers, are untouched (no gap). ConfigError if a new one fails (then nothing
        has changed)."""
        self._claim()
        allow = self.allow_remote if allow_remote is None else allow_remote
        wanted = list(dict.fromkeys(endpoints))
        problems = [p for e in wanted if (p := check_endpoint(e, allow_remote=allow))]
        if not wanted:
            problems.append("no endpoints given")
        if problems:
            raise ConfigError("; ".join(problems))
        added = [e for e in wanted if e not in self._bound]
        removed = [e for e in self._bound if e not in wanted]
        done: list[str] = []
        try:
            if any("[" in e for e in added):
                self._socket.setsockopt(zmq.IPV6, 1)
            for e in added:
                self._bind(e)
                done.append(e)
        except zmq.ZMQError as err:
            for e in done:
                self._socket.unbind(self._bound.pop(e))
            raise ConfigError(f"publish: cannot bind {added}: {err}") from err
        for e in removed:
            try:
                self._socket.unbind(self._bound.pop(e))
            except zmq.ZMQError:
                pass
        self._bound = {e: self._bound[e] for e in wanted}
        self.allow_remote = allow

    def set_sndhwm(self, sndhwm: int) -> None:
        """Change the per-subscriber queue; libzmq applies it to the connected pipes as well."""
        self._claim()
        if sndhwm < 1:
            raise ConfigError(f"sndhwm: expected >= 1, got {sndhwm}")
        self._socket.setsockopt(zmq.SNDHWM, sndhwm)

    def set_max_subscribers(self, n: int) -> None:
        """Change the connection cap (connections over it are not cut; new ones are refused)."""
        self._claim()
        if n < 1:
            raise ConfigError(f"max_subscribers: expected >= 1, got {n}")
        self.max_subscribers = n
        if self._guard is not None:
            self._guard.max_peers = n

    @property
    def subscribers(self) -> int:
        """Live tcp/ipc connections (0 without a guard, e.g. inproc only)."""
        return 0 if self._guard is None else self._guard.peers

    @property
    def guard_cuts(self) -> dict[str, int]:
        """Connections the guard shut down, by reason."""
        return {} if self._guard is None else dict(self._guard.cuts)

    def _setup_curve(
        self, secret: str | bytes, client_keys: Iterable[str | bytes] | None
    ) -> None:
        """Make the socket a CURVE server; with ``client_keys`` also start a ZAP allow-list."""
        secret_b = secret.encode("ascii") if isinstance(secret, str) else secret
        if len(secret_b) != 40:
            raise ConfigError("curve_secret_key: expected 40 characters of Z85")
        if client_keys is not None:
            from zmq.auth.thread import ThreadAuthenticator  # starts a thread: only when asked

            allowed = {k.encode("ascii") if isinstance(k, str) else k for k in client_keys}
            self._auth = ThreadAuthenticator(self._context)
            self._auth.start()
            self._auth.configure_curve_callback("*", credentials_provider=_KeyAllowList(allowed))
        self._socket.curve_secretkey = secret_b
        self._socket.curve_publickey = zmq.curve_public(secret_b)
        self._socket.curve_server = True

    def _claim(self) -> None:
        """Enforce pyzmq's one-thread-per-socket rule: the first caller owns the socket."""
        me = threading.get_ident()
        if self._owner is None:
            self._owner = me
        elif self._owner != me:
            raise RuntimeError("ZmqPublisher used from a second thread; pyzmq sockets are not")

    @property
    def xpub(self) -> bool:
        """True for an XPUB socket (subscriptions visible)."""
        return self._xpub

    @property
    def socket(self) -> zmq.Socket[Any]:
        """The socket itself (for a poller in the owner thread)."""
        return self._socket

    def publish(self, topic: str, body: Mapping[str, Any]) -> bool:
        """Encode and send one message without blocking; False (and ``dropped += 1``) if refused."""
        return self.send_frames(wire.encode(topic, body))

    def send_frames(self, frames: list[bytes]) -> bool:
        """Send frames made by :func:`wire.encode` without blocking; False if refused."""
        self._claim()
        try:
            self._socket.send_multipart(frames, flags=zmq.NOBLOCK, copy=True)
        except zmq.Again:
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def poll_subscriptions(self, timeout_s: float = 0.0,
                           max_messages: int = MAX_SUBSCRIPTIONS_PER_POLL) -> int:
        """Read up to ``max_messages`` pending XPUB subscription messages (waiting up to
        ``timeout_s`` for the first); return how many were subscribes. Always 0 on a plain PUB
        socket. Past :data:`MAX_TOPICS` distinct subscriptions the guard evicts a peer."""
        if not self._xpub:
            return 0
        self._claim()
        n = read = 0
        wait_ms = int(timeout_s * 1000)
        for _ in range(max_messages):
            if wait_ms:
                if not self._socket.poll(wait_ms, zmq.POLLIN):
                    break
                wait_ms = 0
            elif not cast(int, self._socket.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
                break  # the same question as poll(0), without building a poller (every tick)
            msg = self._socket.recv(zmq.NOBLOCK)
            read += 1
            if msg[:1] == b"\x01":
                n += 1
                if len(self.topics) < 4 * MAX_TOPICS:
                    self.topics.add(msg[1:])
            elif msg[:1] == b"\x00":
                self.topics.discard(msg[1:])
        if self._guard is not None:
            if read:  # whose they were, XPUB does not say: the guard checks every peer
                self._guard.peers_sent()
            if len(self.topics) > MAX_TOPICS:
                self._guard.evict_heaviest()
        self.subscribes += n
        return n

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until a first subscription arrives (XPUB only), ``timeout_s`` passes or ``stop``
        is set; True when subscribed. Once this returns True, later messages reach that
        subscriber (no slow-joiner loss)."""
        if not self._xpub:
            raise RuntimeError("wait_for_subscriber needs ZmqPublisher(xpub=True)")
        deadline = time.monotonic() + timeout_s
        while self.subscribes == 0:
            left = deadline - time.monotonic()
            if left <= 0 or (stop is not None and stop.is_set()):
                return False
            self.poll_subscriptions(min(left, 0.05))
        return True

    def close(self) -> None:
        """Close the socket (queued messages wait at most ``linger_s``) and a private context."""
        if self._socket.closed:
            return
        self._claim()
        self._teardown()

    def _teardown(self) -> None:
        """Release guard, socket, authenticator and (if ours) the context."""
        if self._guard is not None:
            self._guard.stop()
        self._socket.close()
        if self._auth is not None:
            self._auth.stop()
        if self._own_context:
            self._context.term()

    def __enter__(self) -> ZmqPublisher:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class _KeyAllowList:
    """ZAP credentials provider: accept a CURVE client only if its public key is listed."""

    def __init__(self, allowed: set[bytes]) -> None:
        self.allowed = allowed

    def callback(self, domain: str, key: bytes) -> bool:
        """Called by pyzmq's authenticator with the client's Z85 public key."""
        return key in self.allowed


class SkeletonBeacon:
    """Decides when to re-send the skeleton: at start, when it changes, and every ``period_s``.

    Late joiners subscribe mid-stream; with a 1 s beacon they can interpret poses within a
    second. Pure: the caller passes its clock reading.
    """

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last_t: float | None = None
        self._last_version: int | None = None

    def due(self, t: float, joints_version: int) -> bool:
        """True if a skeleton message should go out at time ``t``; records it as sent."""
        if (
            self._last_t is None
            or joints_version != self._last_version
            or t - self._last_t >= self.period_s
            or t < self._last_t  # clock went back (replay restarted): resend, then track anew
        ):
            self._last_t, self._last_version = t, joints_version
            return True
        return False


class Subscriber:
    """SUB socket that yields decoded messages: for tests, tools and Python game clients.

    Parameters
    ----------
    endpoint : str
        Where the daemon publishes, e.g. ``tcp://127.0.0.1:5556``.
    topics : iterable of str
        Topic prefixes to receive (``"pose"``, ``"skeleton"`` ...); ``[""]`` means everything.
    rcvhwm : int
        Messages queued locally before new ones are dropped.
    curve_server_key : str, optional
        The daemon's Z85 public key, when it serves CURVE.
    curve_keypair : (str, str), optional
        This client's Z85 ``(public, secret)``; generated when CURVE is used without one.
    context : zmq.Context, optional
        Shared context (needed for ``inproc://``).
    """

    def __init__(
        self,
        endpoint: str,
        topics: Iterable[str] = ("",),
        *,
        rcvhwm: int = 1000,
        curve_server_key: str | bytes | None = None,
        curve_keypair: tuple[str | bytes, str | bytes] | None = None,
        context: zmq.Context[Any] | None = None,
    ) -> None:
        self._own_context = context is None
        self._context = zmq.Context() if context is None else context
        self._socket = self._context.socket(zmq.SUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVHWM, rcvhwm)
        if endpoint.startswith("tcp://["):
            self._socket.setsockopt(zmq.IPV6, 1)
        if curve_server_key is not None:
            pub, sec = curve_keypair or generate_curve_keypair()
            self._socket.curve_serverkey = _b(curve_server_key)
            self._socket.curve_publickey = _b(pub)
            self._socket.curve_secretkey = _b(sec)
        for topic in topics:
            self._socket.setsockopt(zmq.SUBSCRIBE, topic.encode("ascii"))
        self._socket.connect(endpoint)

    def recv(self, timeout_s: float = 1.0) -> tuple[str, dict[str, Any]] | None:
        """The next decoded message, or None if none arrived within ``timeout_s``."""
        if not self._socket.poll(int(timeout_s * 1000), zmq.POLLIN):
            return None
        return wire.decode(self._socket.recv_multipart())

    def messages(
        self, timeout_s: float = 1.0, max_messages: int | None = None
    ) -> Iterator[tuple[str, dict[str, Any]]]:
        """Yield messages until one takes longer than ``timeout_s`` or ``max_messages`` arrived."""
        n = 0
        while max_messages is None or n < max_messages:
            msg = self.recv(timeout_s)
            if msg is None:
                return
            n += 1
            yield msg

    def close(self) -> None:
        """Close the socket and a private context."""
        if not self._socket.closed:
            self._socket.close()
            if self._own_context:
                self._context.term()

    def __enter__(self) -> Subscriber:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _b(key: str | bytes) -> bytes:
    """Z85 key as bytes."""
    return key.encode("ascii") if isinstance(key, str) else key


def subscribe(
    endpoint: str,
    topics: Iterable[str] = ("",),
    *,
    rcvhwm: int = 1000,
    timeout_s: float = 1.0,
    max_messages: int | None = None,
    context: zmq.Context[Any] | None = None,
    **curve: Any,
) -> Iterator[tuple[str, dict[str, Any]]]:
    """Iterate decoded ``(topic, body)`` messages; stops after ``timeout_s`` of silence.

    The socket is closed when the iterator is exhausted or garbage-collected (use
    :class:`Subscriber` directly to control that). Frames that fail to decode raise WireError.
    """
    with Subscriber(endpoint, topics, rcvhwm=rcvhwm, context=context, **curve) as sub:
        yield from sub.messages(timeout_s, max_messages)


def wait_for_subscription(
    publisher: ZmqPublisher,
    subscriber: Subscriber,
    topic: str,
    body: Mapping[str, Any],
    timeout_s: float = 2.0,
) -> tuple[str, dict[str, Any]]:
    """Publish ``body`` until ``subscriber`` receives something (ZeroMQ's slow-joiner gap).

    Subscriptions travel to the PUB socket asynchronously, so the first messages after
    ``connect`` are lost; tests and tools call this before counting anything.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        publisher.publish(topic, body)
        msg = subscriber.recv(timeout_s=0.02)
        if msg is not None:
            return msg
    raise TimeoutError(f"no message reached the subscriber within {timeout_s} s")
