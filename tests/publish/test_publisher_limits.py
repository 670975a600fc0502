"""What a peer can make the publisher hold: frame size, what each peer sends, how many peers,
how much is read per call; and rebinding that leaves an unchanged endpoint's subscribers be."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zmq

from wiimocapd.errors import ConfigError
from wiimocapd.publish import guard as guard_module
from wiimocapd.publish import publisher as publisher_module
from wiimocapd.publish import wire
from wiimocapd.publish.guard import MAX_INBOUND_MESSAGE
from wiimocapd.publish.publisher import (
    MAX_SUBSCRIPTIONS_PER_POLL,
    Subscriber,
    ZmqPublisher,
)
from wiimocapd.publish.sender import PublisherThread


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def status(i: int) -> dict:
    return wire.status_message(t=float(i), controllers=[])


@pytest.fixture
def ctx() -> Iterator[zmq.Context]:
    c = zmq.Context()
    yield c
    c.destroy(linger=0)  # closes what a failed test left open


def raw_sub(ctx: zmq.Context, endpoint: str, *topics: bytes) -> zmq.Socket:
    s = ctx.socket(zmq.SUB)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.SNDHWM, 0)
    s.setsockopt(zmq.RECONNECT_IVL, 10_000)  # a cut peer stays cut for the test's length
    for t in topics:
        s.setsockopt(zmq.SUBSCRIBE, t)
    s.connect(endpoint)
    return s


def pump(pub: ZmqPublisher, seconds: float) -> None:
    """Publish and read subscriptions for a while, as the daemon's publisher thread does."""
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        pub.publish("status", status(i))
        pub.poll_subscriptions(0.005)
        i += 1


def drain(sock: zmq.Socket) -> int:
    n = 0
    while sock.poll(0):
        sock.recv_multipart()
        n += 1
    return n


def pump_until(pub: ZmqPublisher, done: Callable[[], bool], seconds: float,
               step: float = 0.05) -> None:
    """Pump until ``done()`` or ``seconds`` (the caller asserts what it waited for)."""
    deadline = time.monotonic() + seconds
    while not done() and time.monotonic() < deadline:
        pump(pub, step)


def streams_on(pub: ZmqPublisher, sub: zmq.Socket) -> bool:
    """Past what it had queued, ``sub`` still gets what the publisher sends."""
    drain(sub)
    pump(pub, 0.3)
    return drain(sub) > 5


def test_a_frame_over_the_size_limit_drops_only_that_peer(ctx: zmq.Context) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        good = raw_sub(ctx, endpoint, b"status")
        bad = raw_sub(ctx, endpoint, b"", b"s" * (2 * MAX_INBOUND_MESSAGE))
        pump(pub, 1.0)
        assert drain(good) > 10
        assert drain(bad) == 0, "libzmq drops the peer in its decoder, before the frame is read"
        assert not any(len(t) > MAX_INBOUND_MESSAGE for t in pub.topics)
        good.close()
        bad.close()


def test_a_peer_that_sends_more_than_a_subscriber_needs_is_cut(ctx: zmq.Context) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        good = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.3)
        flood = raw_sub(ctx, endpoint)
        for _ in range(20_000):  # 660 kB of distinct subscriptions
            flood.setsockopt(zmq.SUBSCRIBE, os.urandom(32))
        pump(pub, 1.5)
        assert pub.guard_cuts.get("budget", 0) >= 1
        assert len(pub.topics) < 2_000, "the cut peer's subscriptions left with it"
        assert streams_on(pub, good), "the others keep streaming"
        good.close()
        flood.close()


def test_connections_beyond_max_subscribers_are_shut_down(ctx: zmq.Context) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True, max_subscribers=3) as pub:
        subs = [raw_sub(ctx, endpoint, b"status") for _ in range(8)]
        pump(pub, 1.5)
        for s in subs:  # a cut peer may have had a message or two before the cut
            drain(s)
        pump(pub, 0.5)
        served = sum(drain(s) > 0 for s in subs)
        assert served == 3 and pub.subscribers == 3
        assert pub.guard_cuts.get("max_peers", 0) >= 5
        for s in subs:
            s.close()


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_a_subscriber_that_leaves_takes_its_descriptors_with_it(ctx: zmq.Context) -> None:
    """The guard holds a duplicate of each connection: it must close it when libzmq's goes
    (on the monitor event, or at its next check when the event is missed)."""
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        warm = raw_sub(ctx, endpoint, b"status")  # the context's own threads and descriptors
        pump(pub, 0.2)
        warm.close()
        pump(pub, 0.3)
        before = open_fds()
        subs = [raw_sub(ctx, endpoint, b"status") for _ in range(5)]
        pump(pub, 0.5)
        assert pub.subscribers == 5
        assert open_fds() >= before + 5 * 3, "each: the client's, libzmq's and the guard's"
        for s in subs:
            s.close()
        pump_until(pub, lambda: not pub.subscribers and open_fds() <= before, 3.0)
        assert pub.subscribers == 0
        assert open_fds() <= before

        guard = pub._guard
        assert guard is not None
        late = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.3)
        assert pub.subscribers == 1
        (peer,) = guard._peers.values()
        hear = guard._event
        # as if the disconnect events were lost: only the check can notice
        guard._event = lambda ev: None if ev["event"] != zmq.EVENT_ACCEPTED else hear(ev)
        late.close()
        pump_until(pub, lambda: not pub.subscribers and open_fds() <= before, 3.0)
        assert peer.sock is None and pub.subscribers == 0
        assert open_fds() <= before


@pytest.fixture
def guard_timers(monkeypatch: pytest.MonkeyPatch) -> None:
    """Connections old after 0.2 s, the sweep of every peer out of a test's reach, and no
    eviction for the number of distinct subscriptions: only the signs of data remain."""
    monkeypatch.setattr(guard_module, "YOUNG_S", 0.2)
    monkeypatch.setattr(guard_module, "SWEEP_S", 600.0)
    monkeypatch.setattr(publisher_module, "MAX_TOPICS", 10**6)


def counting_checks(pub: ZmqPublisher) -> list[int]:
    """How many peers each of the guard's checks looks at, from now on."""
    guard = pub._guard
    assert guard is not None
    checked: list[int] = []
    measure = guard._check

    def counted(peers: list, **kw: bool) -> None:
        checked.append(len(peers))
        measure(peers, **kw)

    guard._check = counted  # type: ignore[method-assign]
    return checked


def test_the_guard_sleeps_while_old_peers_only_listen(ctx: zmq.Context,
                                                      guard_timers: None) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        subs = [raw_sub(ctx, endpoint, b"status") for _ in range(6)]
        pump(pub, 0.5)
        assert pub.subscribers == 6
        checked = counting_checks(pub)
        pump(pub, 0.3)  # a slow machine may read the last subscriptions only now
        checked.clear()
        pump(pub, 1.0)
        assert checked == [], "six old peers that send nothing: no check at all"
        late = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.3)
        assert len(checked) >= 10 and 1 in checked, "a young peer is checked on a timer"
        for s in [*subs, late]:
            s.close()


def test_a_flood_waiting_in_the_kernel_is_cut_on_the_epoll_hint(ctx: zmq.Context,
                                                                guard_timers: None) -> None:
    """Nobody reads the socket meanwhile, so libzmq's pipe fills and the flood waits in the
    kernel: the guard measures that one peer and cuts it."""
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        quiet = [raw_sub(ctx, endpoint, b"status") for _ in range(3)]
        flood = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.5)
        checked = counting_checks(pub)
        for _ in range(20_000):  # 660 kB of distinct subscriptions
            flood.setsockopt(zmq.SUBSCRIBE, os.urandom(32))
        deadline = time.monotonic() + 5.0
        while not pub.guard_cuts.get("budget") and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pub.guard_cuts == {"budget": 1}
        assert checked and set(checked) == {1}, "only the peer whose data waited was measured"
        for s in [*quiet, flood]:
            s.close()


class _NoHint:
    """The guard's epoll set with its hint taken away: what it reports is consumed, not told
    (as when libzmq reads a peer's data before the guard looks)."""

    def __init__(self, epoll: Any) -> None:
        self.epoll = epoll

    def poll(self, timeout: float = -1, maxevents: int = -1) -> list:
        self.epoll.poll(timeout, maxevents)
        return []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.epoll, name)


def test_an_old_peer_that_floods_slowly_is_cut(ctx: zmq.Context, guard_timers: None) -> None:
    """A flood that libzmq reads as it comes leaves nothing waiting in the kernel for the
    epoll hint: the publisher's reading of its subscriptions is what wakes the guard."""
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        assert pub._guard is not None
        pub._guard._epoll = _NoHint(pub._guard._epoll)  # type: ignore[assignment]
        good = raw_sub(ctx, endpoint, b"status")
        flood = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.5)  # both old now
        deadline = time.monotonic() + 5.0
        while not pub.guard_cuts.get("budget") and time.monotonic() < deadline:
            for _ in range(50):  # 1.7 kB at a time, read between the bursts
                flood.setsockopt(zmq.SUBSCRIBE, os.urandom(32))
            pump(pub, 0.02)
        assert pub.guard_cuts == {"budget": 1}
        assert streams_on(pub, good), "the other keeps streaming"
        good.close()
        flood.close()


def test_a_burst_over_the_topic_limit_cuts_only_its_sender(ctx: zmq.Context,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """More distinct subscriptions than MAX_TOPICS and more bytes than the budget at once: the
    budget cut is the remedy; the eviction it also asks for must not take an innocent peer
    while the cut peer's subscriptions are still on their way out."""
    monkeypatch.setattr(guard_module, "YOUNG_S", 0.2)
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        good = raw_sub(ctx, endpoint, b"status")
        burst = raw_sub(ctx, endpoint, b"status")
        pump(pub, 0.5)
        guard = pub._guard
        assert guard is not None
        slow = threading.Event()  # a guard held up (a loaded host) while the burst is read
        slow.set()
        measure = guard._check
        guard._check = lambda peers, **kw: None if slow.is_set() else measure(peers, **kw)
        for i in range(1_100):  # distinct two-byte topics, ~5 kB
            burst.setsockopt(zmq.SUBSCRIBE, i.to_bytes(2, "big"))
        pump_until(pub, lambda: len(pub.topics) > publisher_module.MAX_TOPICS, 5.0, step=0.02)
        assert len(pub.topics) > publisher_module.MAX_TOPICS  # the publisher asks to evict
        slow.clear()
        pump(pub, 2.0)
        assert pub.guard_cuts == {"budget": 1}
        assert streams_on(pub, good), "the innocent peer keeps streaming"
        good.close()
        burst.close()


def test_evict_heaviest_cuts_the_peer_that_sent_the_most(ctx: zmq.Context,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(guard_module, "SWEEP_S", 600.0)  # the request itself wakes the guard
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], xpub=True) as pub:
        light = raw_sub(ctx, endpoint, b"status")
        heavy = raw_sub(ctx, endpoint, b"status",
                        *(b"t%02d" % i for i in range(40)))  # within the budget
        pump(pub, 0.5)
        assert pub.subscribers == 2 and not pub.guard_cuts
        guard = pub._guard
        assert guard is not None
        guard.evict_heaviest()
        pump_until(pub, lambda: pub.subscribers <= 1, 3.0)
        assert pub.guard_cuts == {"evicted": 1}
        drain(light)
        drain(heavy)  # what it had before the cut
        pump(pub, 0.3)
        assert drain(light) > 5 and drain(heavy) == 0
        light.close()
        heavy.close()


def test_subscriptions_are_read_in_bounded_batches(ctx: zmq.Context) -> None:
    with ZmqPublisher(["inproc://batches"], context=ctx, xpub=True) as pub:
        sub = ctx.socket(zmq.SUB)
        sub.connect("inproc://batches")
        for i in range(1_000):
            sub.setsockopt(zmq.SUBSCRIBE, f"t{i}".encode())
        time.sleep(0.2)
        first = pub.poll_subscriptions(0.5)
        assert 0 < first <= MAX_SUBSCRIPTIONS_PER_POLL
        total = first
        while (n := pub.poll_subscriptions(0.1)) > 0:
            assert n <= MAX_SUBSCRIPTIONS_PER_POLL
            total += n
        assert total == 1_000 and len(pub.topics) == 1_000
        sub.close()


def test_rebind_leaves_the_unchanged_endpoint_alone(ctx: zmq.Context) -> None:
    a, b = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([a], xpub=True, sndhwm=10_000) as pub, \
            Subscriber(a, ["status"], rcvhwm=10_000) as sa:
        assert pub.wait_for_subscriber(5.0)
        for i in range(50):
            pub.publish("status", status(i))
        pub.rebind([a, b])
        assert pub.configured_endpoints == [a, b]
        for i in range(50, 100):
            pub.publish("status", status(i))
        with Subscriber(b, ["status"]) as sb:
            pub.rebind([b])  # a goes away; its subscriber just stops hearing
            got_b = None
            for i in range(100, 400):
                pub.publish("status", status(i))
                got_b = got_b or sb.recv(0.005)
            assert got_b is not None
        got = [m["t"] for _, m in sa.messages(timeout_s=0.5)]
        assert got[:100] == [float(i) for i in range(100)], "no gap while a was kept"
        with pytest.raises(ConfigError, match="loopback"):
            pub.rebind(["tcp://0.0.0.0:1"])
        assert pub.configured_endpoints == [b], "a refused rebind changes nothing"


def test_publisher_thread_delivers_in_order_and_closes_fast(ctx: zmq.Context) -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    pt = PublisherThread(ZmqPublisher([endpoint], xpub=True, sndhwm=10_000), queue_max=5_000)
    with Subscriber(endpoint, ["status"], rcvhwm=10_000) as sub:
        assert pt.wait_for_subscriber(5.0)
        t0 = time.monotonic()
        for i in range(2_000):
            assert pt.publish("status", status(i))
        handoff = time.monotonic() - t0
        got = [m["t"] for _, m in sub.messages(timeout_s=0.5)]
    assert got == [float(i) for i in range(2_000)]
    assert handoff < 1.0
    t0 = time.monotonic()
    pt.close()
    assert time.monotonic() - t0 < 1.0
    assert pt.publish("status", status(0)) is False and pt.dropped >= 1


def test_publisher_thread_full_queue_refuses_instead_of_blocking() -> None:
    pt = PublisherThread(ZmqPublisher([f"tcp://127.0.0.1:{free_port()}"]), queue_max=0)
    assert pt.publish("status", status(0)) is False and pt.queue_refused == 1
    pt.close()
