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
    subscriptions), the tcp peer that has sent the most, but not within
    :data:`EVICT_AFTER_CUT_S` of another cut (the subscriptions of a peer just cut are still
    leaving the socket; an eviction then would take an innocent peer).

The guard keeps a duplicate of each tcp connection's descriptor; a check is two system calls per
peer (is libzmq's descriptor still that connection, and what has it received). A peer is checked

- every :data:`MIN_CHECK_S` for its first :data:`YOUNG_S` (a flood starts on connect);
- within :data:`MIN_CHECK_S` of the publisher reading a message from the socket (subscriptions,
  :meth:`PeerGuard.peers_sent`: then every peer, as XPUB does not say whose it was);
- within :data:`MIN_CHECK_S` of its data waiting unread in the kernel: the duplicates are in an
  edge-triggered epoll set. That is a hint only: epoll re-checks readiness when it reports, so
  data libzmq has already read goes unreported; it catches the floods libzmq cannot keep up with;
- and at the latest every :data:`SWEEP_S` (traffic the publisher never sees, e.g. ZMTP PINGs,
  handled inside libzmq; and a close whose monitor event was lost, so that connection's end is
  delayed by that much at most).

Between these the guard sleeps: old subscribers that only listen cost a sweep 10 times a second.

Unix-socket (``ipc://``) peers are counted against ``max_peers`` but cannot be measured; they
are limited by the directory's permissions (group ``wiimocapd``). Cuts are logged
(``subscriber_dropped``), one line per reason every :data:`LOG_EVERY_S` at most.
"""

from __future__ import annotations

import math
import os
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any, Final, cast

import zmq
from zmq.utils.monitor import parse_monitor_message

from wiimocapd.osthread import name_current_thread, set_timer_slack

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
#: Connections younger than this are checked every MIN_CHECK_S (a flood starts on connect) ...
YOUNG_S: Final = 2.0
#: ... and a sign that peers sent something is acted on within this (checks at most this often).
MIN_CHECK_S: Final = 0.005
#: Every peer is checked at least this often, whatever the signs.
SWEEP_S: Final = 0.1
#: No eviction (too many distinct subscriptions) until this long after the last cut.
EVICT_AFTER_CUT_S: Final = 1.0
#: One log line per this many seconds and reason, with the count of cuts since the last one.
LOG_EVERY_S: Final = 5.0

_TCPI_BYTES_RECEIVED: Final = struct.Struct("=Q")
_TCPI_BYTES_RECEIVED_OFFSET: Final = 128  # struct tcp_info (Linux >= 4.1)
_TCP_INFO_LEN: Final = 232

_EVENTS: Final = zmq.EVENT_ACCEPTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_CLOSED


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


def _taken(request: threading.Event) -> bool:
    """Whether ``request`` was set, clearing it if so (a request set meanwhile is served by the
    pass that follows: it runs after the clear)."""
    if request.is_set():
        request.clear()
        return True
    return False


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
        """Connections shut down so far, by reason (``max_peers``, ``budget``, ``evicted``,
        ``unwatched``: the guard could not watch it)."""
        self._sock = sock
        self._monitor = sock.get_monitor_socket(_EVENTS)
        self._peers: dict[int, _Peer] = {}
        """By libzmq's descriptor."""
        self._by_dup: dict[int, _Peer] = {}
        """The measurable peers by our duplicate's descriptor (the epoll set's key)."""
        self._epoll = select.epoll()
        self._wake = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)
        self._lock = threading.Lock()
        self._evict = threading.Event()
        self._inbound = threading.Event()
        self._stop = threading.Event()
        self._logged: dict[str, tuple[float, int]] = {}
        self._last_cut = -math.inf
        self._thread = threading.Thread(target=self._run, daemon=True, name="zmq-peer-guard")
        self._thread.start()

    @property
    def peers(self) -> int:
        """Live connections the guard knows of."""
        with self._lock:
            return len(self._peers)

    def evict_heaviest(self) -> None:
        """Ask the guard to cut the tcp peer that has sent the most (asynchronous)."""
        if not self._stop.is_set():
            self._evict.set()
            self._kick()

    def peers_sent(self) -> None:
        """Tell the guard that the socket delivered messages from its peers (the owner thread
        read subscriptions): every peer is checked within MIN_CHECK_S (asynchronous)."""
        if not self._inbound.is_set() and not self._stop.is_set():
            self._inbound.set()
            self._kick()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop watching (call from the socket's owner thread, before closing the socket)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._kick()
        try:
            self._sock.disable_monitor()
        except zmq.ZMQError:
            pass
        self._thread.join(timeout_s)
        if not self._thread.is_alive():  # else a late kick could hit a reused number
            os.close(self._wake)

    def _kick(self) -> None:
        try:
            os.eventfd_write(self._wake, 1)
        except OSError:  # counter full (never in practice)
            pass

    # -- the guard thread ------------------------------------------------------------------------
    def _run(self) -> None:
        monitor = self._monitor
        poller = zmq.Poller()  # one for the thread's life (Socket.poll builds one per call)
        poller.register(monitor, zmq.POLLIN)
        poller.register(self._wake, zmq.POLLIN)
        poller.register(self._epoll.fileno(), zmq.POLLIN)
        name_current_thread()
        set_timer_slack(MIN_CHECK_S / 4)
        next_sweep = self.clock() + SWEEP_S
        last_young = -math.inf
        try:
            while not self._stop.is_set():
                now = self.clock()
                young = any(now - p.since < YOUNG_S for p in self._by_dup.values())
                due = min(next_sweep, max(now, last_young + MIN_CHECK_S)) if young else next_sweep
                ready = dict(poller.poll(max(0, math.ceil((due - now) * 1000))))
                if self._wake in ready:
                    try:
                        os.eventfd_read(self._wake)
                    except BlockingIOError:
                        pass
                while cast(int, monitor.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
                    self._event(parse_monitor_message(monitor.recv_multipart()))
                # peers whose data waits unread (a hint: see the module docstring)
                waiting = self._epoll.poll(0, len(self._by_dup) + 1) if self._by_dup else ()
                now = self.clock()
                evict, inbound = _taken(self._evict), _taken(self._inbound)
                if now >= next_sweep or evict or inbound:
                    self._check(list(self._by_dup.values()), evict=evict)
                    self._sweep_unmeasured()
                    next_sweep, last_young = now + SWEEP_S, now
                else:
                    young_due = now - last_young >= MIN_CHECK_S
                    if young_due:
                        last_young = now
                    due_now = {fd: p for fd, p in self._by_dup.items()
                               if young_due and now - p.since < YOUNG_S}
                    due_now.update((fd, p) for fd, _ in waiting
                                   if (p := self._by_dup.get(fd)) is not None)
                    if due_now:
                        self._check(list(due_now.values()))
                if waiting or inbound:  # signs of a flood: act on them at most every MIN_CHECK_S
                    self._stop.wait(MIN_CHECK_S)
        except zmq.ZMQError:  # the context is going away
            pass
        except Exception:  # a bug: say so (the socket keeps serving, unguarded)
            import structlog

            structlog.get_logger("wiimocapd.publish").exception("peer_guard_failed")
        finally:
            self._monitor.close(linger=0)
            with self._lock:
                peers, self._peers = list(self._peers.values()), {}
            for p in peers:
                self._release(p)
            self._epoll.close()

    def _event(self, ev: Any) -> None:
        event, fd = ev["event"], int(ev["value"])
        if event == zmq.EVENT_ACCEPTED:
            self._drop(fd)  # a close we did not hear of: that number is a new connection now
            try:
                dup = os.dup(fd)
            except OSError:
                return
            try:
                sock = socket.socket(fileno=dup)
            except OSError:  # the number is something else already
                os.close(dup)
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
                with self._lock:
                    self._peers[fd] = _Peer(fd, None, ino or 0, self.clock())
                return
            try:
                self._epoll.register(sock.fileno(), select.EPOLLIN | select.EPOLLET)
            except OSError as err:  # e.g. fs.epoll.max_user_watches: refuse what we can't watch
                self._cut(sock, "unwatched", f"cannot watch the connection: {err}")
                sock.close()
                return
            peer = _Peer(fd, sock, ino, self.clock())
            self._by_dup[sock.fileno()] = peer
            with self._lock:
                self._peers[fd] = peer
            self._check([peer])  # what it sent before it was watched
        elif event in (zmq.EVENT_DISCONNECTED, zmq.EVENT_CLOSED):
            self._drop(fd)

    def _drop(self, fd: int) -> None:
        with self._lock:
            peer = self._peers.pop(fd, None)
        if peer is not None:
            self._release(peer)

    def _release(self, peer: _Peer) -> None:
        """Close our duplicate, out of the epoll set first (a set entry outlives its descriptor
        while libzmq's descriptor of the same connection is open)."""
        if peer.sock is not None:
            dup = peer.sock.fileno()
            if self._by_dup.pop(dup, None) is peer:
                try:
                    self._epoll.unregister(dup)
                except (OSError, ValueError):
                    pass
        peer.close()

    def _check(self, peers: list[_Peer], *, evict: bool = False) -> None:
        """Measure ``peers``; cut the ones over budget, and with ``evict`` the one of them that
        has sent the most.

        Each peer costs two system calls: ``fstat`` of libzmq's descriptor (still the same
        connection?) and ``TCP_INFO`` on our duplicate."""
        now = self.clock()
        heaviest: tuple[int, _Peer] | None = None
        cut = False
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
                cut = True
            elif heaviest is None or received > heaviest[0]:
                heaviest = (received, p)
        if cut:
            self._last_cut = now
        # an eviction waits until the subscriptions of the last cut peer have had time to go
        # (libzmq drops them after the ones it had queued): else it would cut innocent peers
        if evict and heaviest is not None and now - self._last_cut >= EVICT_AFTER_CUT_S:
            p = heaviest[1]
            if p.sock is not None and _inode(p.fd) == p.ino:
                self._cut(p.sock, "evicted", f"too many distinct subscriptions; this peer "
                                             f"sent the most ({heaviest[0]} bytes)")
                self._forget(p)
                self._last_cut = now

    def _sweep_unmeasured(self) -> None:
        """Forget the ``ipc://`` peers whose descriptor libzmq closed (a lost close event)."""
        with self._lock:
            gone = [p for p in self._peers.values()
                    if p.sock is None and p.ino and _inode(p.fd) != p.ino]
            for p in gone:
                del self._peers[p.fd]

    def _forget(self, peer: _Peer) -> None:
        with self._lock:
            if self._peers.get(peer.fd) is peer:
                del self._peers[peer.fd]
        self._release(peer)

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
