"""A :class:`~wiimocapd.publish.publisher.ZmqPublisher` driven by a thread of its own.

libzmq does a socket's bookkeeping (attaching new peers, entering their subscriptions into its
trie) inside whatever call the owner thread makes next, and a flood of subscriptions can keep
such a call busy for a long time (200,000 of them held a send 0.5 s). With the socket owned by
this thread the 60 Hz tick only encodes a message and appends it to a queue: it never enters
libzmq, so no peer can delay a tick; the guard (:mod:`wiimocapd.publish.guard`) bounds how long
a peer can keep this thread busy.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any, Final, TypeVar

import structlog
import zmq

from wiimocapd.errors import ConfigError
from wiimocapd.osthread import name_current_thread
from wiimocapd.publish import wire
from wiimocapd.publish.publisher import ZmqPublisher

log = structlog.get_logger("wiimocapd.publish")

#: Messages waiting for the thread before new ones are refused (~2.5 s of the daemon's output).
DEFAULT_QUEUE_MAX: Final = 600
_T = TypeVar("_T")


class PublisherThread:
    """Publishes through ``publisher`` from a background thread; :meth:`publish` never blocks.

    The publisher must be freshly built (bound) and not used by the caller afterwards: this
    thread owns it from now on and closes it in :meth:`close`.
    """

    def __init__(self, publisher: ZmqPublisher, *, queue_max: int = DEFAULT_QUEUE_MAX) -> None:
        self._pub = publisher
        publisher._owner = None  # claimed by the thread below
        self.queue_max = queue_max
        self.queue_refused = 0
        """Messages refused because the queue was full (the thread could not keep up)."""
        self.failed: BaseException | None = None
        """Set when the thread died of an unexpected error (nothing is published after it)."""
        self._out: deque[list[bytes]] = deque()
        self._calls: deque[tuple[Callable[[], Any], Future[Any]]] = deque()
        self._wake = os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)
        self._stop = threading.Event()
        self._subscribed = threading.Event()
        self._sent_some = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="publisher")
        self._thread.start()

    # -- any thread ----------------------------------------------------------------------------
    @property
    def endpoints(self) -> list[str]:
        return self._pub.endpoints

    @property
    def sent(self) -> int:
        return self._pub.sent

    @property
    def dropped(self) -> int:
        """Messages not sent: refused by the socket or by a full queue."""
        return self._pub.dropped + self.queue_refused

    @property
    def subscribes(self) -> int:
        return self._pub.subscribes

    @property
    def subscribers(self) -> int:
        return self._pub.subscribers

    @property
    def guard_cuts(self) -> dict[str, int]:
        return self._pub.guard_cuts

    def publish(self, topic: str, body: Mapping[str, Any], *, wait: bool = False,
                kick: bool = True) -> bool:
        """Encode (here; WireError for a bad body) and queue one message; False if refused.

        A full queue refuses the message, unless ``wait`` (replays, whose ticks have no
        deadline): then the caller waits for room, and gets False only if the thread stops.
        ``kick=False`` queues it without waking the thread: a tick's messages wake it once, with
        the last of them (each wake-up is a thread switch and a hand-over of the GIL)."""
        frames = wire.encode(topic, body)
        while len(self._out) >= self.queue_max and wait and not self._stop.is_set() and \
                self.failed is None:
            self._sent_some.wait(0.05)
            self._sent_some.clear()
        if self._stop.is_set() or len(self._out) >= self.queue_max:
            self.queue_refused += 1
            return False
        self._out.append(frames)
        if kick:
            self._kick()
        return True

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until a first subscription arrived (XPUB), ``timeout_s`` or ``stop``."""
        deadline = time.monotonic() + timeout_s
        while not self._subscribed.is_set():
            left = deadline - time.monotonic()
            if left <= 0 or (stop is not None and stop.is_set()) or self.failed is not None:
                return False
            self._subscribed.wait(min(left, 0.05))
        return True

    def rebind(self, endpoints: Sequence[str], *, allow_remote: bool | None = None,
               timeout_s: float = 2.0) -> None:
        """:meth:`ZmqPublisher.rebind` in the thread; waits for it (ConfigError on failure)."""
        self._call(lambda: self._pub.rebind(endpoints, allow_remote=allow_remote), timeout_s)

    def set_sndhwm(self, sndhwm: int, timeout_s: float = 2.0) -> None:
        """:meth:`ZmqPublisher.set_sndhwm` in the thread."""
        self._call(lambda: self._pub.set_sndhwm(sndhwm), timeout_s)

    def set_max_subscribers(self, n: int, timeout_s: float = 2.0) -> None:
        """:meth:`ZmqPublisher.set_max_subscribers` in the thread."""
        self._call(lambda: self._pub.set_max_subscribers(n), timeout_s)

    def close(self, timeout_s: float = 1.0) -> None:
        """Send what is queued, close the socket in the thread, and wait up to ``timeout_s``."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._kick()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("publisher_thread_stuck", waited_s=timeout_s,
                        effect="exiting without closing the socket")
            return
        os.close(self._wake)

    def __enter__(self) -> PublisherThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _kick(self) -> None:
        try:
            os.eventfd_write(self._wake, 1)
        except (BlockingIOError, OSError):  # counter full (never in practice) or closed
            pass

    def _call(self, fn: Callable[[], _T], timeout_s: float) -> _T:
        if self._stop.is_set() or self.failed is not None:
            raise ConfigError("publisher: closed")
        fut: Future[_T] = Future()
        self._calls.append((fn, fut))
        self._kick()
        try:
            return fut.result(timeout_s)
        except FutureTimeout:
            raise ConfigError(f"publisher: busy for more than {timeout_s:g} s, "
                              f"change not applied") from None

    # -- the thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        name_current_thread()
        pub = self._pub
        poller = zmq.Poller()
        poller.register(self._wake, zmq.POLLIN)
        if pub.xpub:
            poller.register(pub.socket, zmq.POLLIN)
        try:
            while True:
                ready = dict(poller.poll(100))
                if self._wake in ready:
                    try:
                        os.eventfd_read(self._wake)
                    except BlockingIOError:
                        pass
                while self._calls:
                    fn, fut = self._calls.popleft()
                    if fut.set_running_or_notify_cancel():
                        try:
                            fut.set_result(fn())
                        except BaseException as err:  # handed to the waiting caller
                            fut.set_exception(err)
                while self._out:
                    pub.send_frames(self._out.popleft())
                    if not self._sent_some.is_set():  # a waiting replay clears it
                        self._sent_some.set()
                if pub.xpub and pub.poll_subscriptions():
                    self._subscribed.set()
                if self._stop.is_set() and not self._out:
                    break
        except Exception as err:  # a bug: say so; the daemon stops on ``failed``
            log.exception("publisher_thread_failed")
            self.failed = err
        finally:
            for _, fut in self._calls:
                fut.cancel()
            pub.close()
