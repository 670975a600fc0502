"""Limits on what the peers of a PUB/XPUB socket can make the daemon hold.

A subscriber sends very little: the ZMTP greeting and handshake (~100 bytes, ~600 with CURVE),
a few subscriptions (our topics are at most 8 characters) and perhaps heartbeats. libzmq itself
bounds none of it: every subscription goes into the socket's prefix trie (a 50 MB topic took
2.5 GB; 200,000 random ones ~370 MB) and every connection costs ~56 KB of pipes and buffers. So:

* ``ZMQ_MAXMSGSIZE`` (set by the publisher) drops a peer whose frame is larger than
  :data:`MAX_INBOUND_MESSAGE` in libzmq's decoder, before the frame is read;
* :class:`PeerGuard` watches the socket's connections from its own thread (libzmq's monitor
  events give each accepted connection's file descriptor) and shuts down (``shutdown(2)``, so
  libzmq sees an ordinary disconnect and frees the peer's pipe and subscriptions) a connection

  - beyond ``max_peers`` live connections,
  - that has sent more than ``budget_bytes`` plus ``budget_rate`` bytes per second of its age
    (the kernel's ``tcpi_bytes_received``; tcp only),
  - or, on request (:meth:`PeerGuard.evict_heaviest`, when the socket holds too many distinct
    subscriptions), the tcp peer that has sent the most.

The guard keeps a duplicate of each tcp connection's descriptor, so a check is two system calls
per peer (is libzmq's descriptor still that connection, and what has it received); when libzmq
closes a connection the duplicate is closed on its event, or at the next check if the event is
missed, so the connection's end is delayed by about :data:`OLD_CHECK_S` at most.

Unix-socket (``ipc://``) peers are counted against ``max_peers`` but cannot be measured; they
are limited by the directory's permissions (group ``wiimocapd``). Cuts are logged
(``subscriber_dropped``), one line per reason every :data:`LOG_EVERY_S` at most.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any, Final, cast

import zmq
from zmq.utils.monitor import parse_monitor_message

#: ``ZMQ_MAXMSGSIZE`` of the publishing socket: a subscription is 1 byte plus the topic prefix,
#: and CURVE's INITIATE command (~300 bytes with metadata, checked against the same limit) must
#: fit; 512 was the smallest size that still let a CURVE client in (libzmq 4.3.5).
MAX_INBOUND_MESSAGE: Final = 1024
#: Live connections a publishing socket accepts (``publish.max_subscribers``).
DEFAULT_MAX_PEERS: Final = 64
#: What a peer may send: this much at once (handshake, subscriptions) ...
DEFAULT_BUDGET_BYTES: Final = 4096
#: ... plus this much per second it stays connected (CURVE heartbeats every 0.25 s fit).
DEFAULT_BUDGET_RATE: Final = 256.0
#: Connections younger than this are checked every YOUNG_CHECK_S (a flood starts on connect).
YOUNG_S: Final = 2.0
YOUNG_CHECK_S: Final = 0.005
OLD_CHECK_S: Final = 0.02
#: One log line per this many seconds and reason, with the count of cuts since the last one.
LOG_EVERY_S: Final = 5.0

_TCPI_BYTES_RECEIVED: Final = struct.Struct("=Q")
_TCPI_BYTES_RECEIVED_OFFSET: Final = 128  # struct tcp_info (Linux >= 4.1)
_TCP_INFO_LEN: Final = 232

_EVENTS: Final = zmq.EVENT_ACCEPTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_CLOSED
_PR_SET_TIMERSLACK: Final = 29


def _set_timer_slack(seconds: float) -> None:
    """Let the kernel fire this thread's timers up to ``seconds`` late, so that its wake-ups can
    share one with another timer's (on a VM, each wake of an idle CPU costs ~0.1 ms of CPU
    time). Linux only; elsewhere nothing."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_TIMERSLACK, max(1, int(seconds * 1e9)), 0, 0, 0)
    except (OSError, AttributeError):
        pass


@dataclass
class _Peer:
    """One accepted connection: libzmq's descriptor, our duplicate of it (``sock``: measured and
    cut without a ``dup`` per check), the socket's inode (``ino``: is ``fd`` still this
    connection, or a reused number?) and when it came."""

    fd: int
    sock: socket.socket | None
    ino: int
    since: float
    received: int = 0

    @property
    def measurable(self) -> bool:
        return self.sock is not None

    def close(self) -> None:
        """Drop our duplicate (the connection closes once libzmq's descriptor is closed too)."""
        if self.sock is not None:
            self.sock.close()
            self.sock = None


def bytes_received(sock: socket.socket) -> int | None:
    """Bytes the kernel has received on a tcp socket so far (None: not tcp, or an old kernel)."""
    try:
        info = sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, _TCP_INFO_LEN)
    except OSError:
        return None
    if len(info) < _TCPI_BYTES_RECEIVED_OFFSET + 8:
        return None
    return int(_TCPI_BYTES_RECEIVED.unpack_from(info, _TCPI_BYTES_RECEIVED_OFFSET)[0])


def _peername(sock: socket.socket) -> Any:
    try:
        return sock.getpeername()
    except OSError:
        return None


def _inode(fd: int) -> int | None:
    """The inode of what ``fd`` refers to now (None: closed)."""
    try:
        return os.fstat(fd).st_ino
    except OSError:
        return None


class PeerGuard:
    """Enforces the connection limits of one socket (see the module docstring).

    Start it after binding with the socket's owner thread; :meth:`stop` before closing the
    socket (it disables the monitor and closes the monitor socket in the guard's thread, so the
    context can terminate).
    """

    def __init__(self, sock: zmq.Socket[Any], *, max_peers: int = DEFAULT_MAX_PEERS,
                 budget_bytes: int = DEFAULT_BUDGET_BYTES,
                 budget_rate: float = DEFAULT_BUDGET_RATE,
                 clock: Any = time.monotonic) -> None:
        if max_peers < 1:
            raise ValueError(f"max_peers: expected >= 1, got {max_peers}")
        self.max_peers = max_peers
        self.budget_bytes = budget_bytes
        self.budget_rate = budget_rate
        self.clock = clock
        self.cuts: dict[str, int] = {}
        """Connections shut down so far, by reason (``max_peers``, ``budget``, ``evicted``)."""
        self._sock = sock
        self._monitor = sock.get_monitor_socket(_EVENTS)
        self._peers: dict[int, _Peer] = {}
        self._lock = threading.Lock()
        self._evict = threading.Event()
        self._stop = threading.Event()
        self._logged: dict[str, tuple[float, int]] = {}
        self._thread = threading.Thread(target=self._run, daemon=True, name="zmq-peer-guard")
        self._thread.start()

    @property
    def peers(self) -> int:
        """Live connections the guard knows of."""
        with self._lock:
            return len(self._peers)

    def evict_heaviest(self) -> None:
        """Ask the guard to cut the tcp peer that has sent the most (asynchronous)."""
        self._evict.set()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop watching (call from the socket's owner thread, before closing the socket)."""
        if self._stop.is_set():
            return
        self._stop.set()
        try:
            self._sock.disable_monitor()
        except zmq.ZMQError:
            pass
        self._thread.join(timeout_s)

    # -- the guard thread ------------------------------------------------------------------------
    def _run(self) -> None:
        monitor = self._monitor
        poller = zmq.Poller()  # one for the thread's life (Socket.poll builds one per call)
        poller.register(monitor, zmq.POLLIN)
        slack = None
        try:
            while not self._stop.is_set():
                with self._lock:
                    now = self.clock()
                    young = any(now - p.since < YOUNG_S for p in self._peers.values())
                wait = YOUNG_CHECK_S if young else OLD_CHECK_S
                if wait != slack:  # checks every `wait` to 1.25 `wait`
                    _set_timer_slack(wait / 4)
                    slack = wait
                if poller.poll(int(wait * 1000)):
                    while cast(int, monitor.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
                        self._event(parse_monitor_message(monitor.recv_multipart()))
                self._check()
        except zmq.ZMQError:  # the context is going away
            pass
        finally:
            self._monitor.close(linger=0)
            with self._lock:
                peers, self._peers = list(self._peers.values()), {}
            for p in peers:
                p.close()

    def _event(self, ev: Any) -> None:
        event, fd = ev["event"], int(ev["value"])
        if event == zmq.EVENT_ACCEPTED:
            self._drop(fd)  # a close we did not hear of: that number is a new connection now
            try:
                sock = socket.socket(fileno=os.dup(fd))
            except OSError:
                return
            with self._lock:
                full = len(self._peers) >= self.max_peers
            if full:
                self._cut(sock, "max_peers", f"more than {self.max_peers} connections")
                sock.close()
                return
            ino = _inode(sock.fileno())
            if ino is None or bytes_received(sock) is None:  # not tcp: counted, not measured
                sock.close()
                peer = _Peer(fd, None, ino or 0, self.clock())
            else:
                peer = _Peer(fd, sock, ino, self.clock())
            with self._lock:
                self._peers[fd] = peer
        elif event in (zmq.EVENT_DISCONNECTED, zmq.EVENT_CLOSED):
            self._drop(fd)

    def _drop(self, fd: int) -> None:
        with self._lock:
            peer = self._peers.pop(fd, None)
        if peer is not None:
            peer.close()

    def _check(self) -> None:
        """Measure every tcp peer; cut the ones over budget (and the heaviest, if asked).

        Each peer costs two system calls: ``fstat`` of libzmq's descriptor (still the same
        connection?) and ``TCP_INFO`` on our duplicate."""
        now = self.clock()
        evict = self._evict.is_set()
        self._evict.clear()
        with self._lock:
            peers = list(self._peers.values())
        heaviest: tuple[int, _Peer] | None = None
        for p in peers:
            sock = p.sock
            if sock is None:
                continue
            if _inode(p.fd) != p.ino:  # libzmq closed it (and the number may be reused)
                self._forget(p)
                continue
            received = bytes_received(sock)
            if received is None:
                continue
            p.received = received
            allowed = self.budget_bytes + self.budget_rate * (now - p.since)
            if received > allowed:
                self._cut(sock, "budget", f"sent {received} bytes, more than a subscriber "
                                          f"needs ({int(allowed)})")
                self._forget(p)
            elif heaviest is None or received > heaviest[0]:
                heaviest = (received, p)
        if evict and heaviest is not None:
            p = heaviest[1]
            if p.sock is not None and _inode(p.fd) == p.ino:
                self._cut(p.sock, "evicted", f"too many distinct subscriptions; this peer "
                                             f"sent the most ({heaviest[0]} bytes)")
                self._forget(p)

    def _forget(self, peer: _Peer) -> None:
        with self._lock:
            if self._peers.get(peer.fd) is peer:
                del self._peers[peer.fd]
        peer.close()

    def _cut(self, sock: socket.socket, reason: str, why: str) -> None:
        """Shut the connection down (libzmq then sees the peer go) and log, rate-limited."""
        peer = _peername(sock)
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            return
        self.cuts[reason] = self.cuts.get(reason, 0) + 1
        now = self.clock()
        last, since = self._logged.get(reason, (-LOG_EVERY_S, 0))
        if now - last >= LOG_EVERY_S:
            import structlog  # here: a client importing the publisher module needs only pyzmq

            structlog.get_logger("wiimocapd.publish").warning(
                "subscriber_dropped", reason=reason, detail=why, peer=str(peer),
                dropped_since_last_line=since + 1)
            self._logged[reason] = (now, 0)
        else:
            self._logged[reason] = (last, since + 1)
