"""ZmqPublisher(xpub=True): same delivery as PUB, plus seeing the first subscription."""

from __future__ import annotations

import threading

import zmq

from wiimocapd.publish import wire
from wiimocapd.publish.publisher import Subscriber, ZmqPublisher


def test_wait_for_subscriber_then_nothing_is_lost() -> None:
    ctx = zmq.Context()
    with ZmqPublisher(["inproc://xpub-a"], context=ctx, xpub=True, sndhwm=1000) as pub:
        assert pub.wait_for_subscriber(0.05) is False  # nobody yet: times out
        with Subscriber("inproc://xpub-a", ["status"], context=ctx) as sub:
            assert pub.wait_for_subscriber(2.0) is True
            for i in range(50):  # published right after the wait: every one arrives
                pub.publish("status", wire.status_message(t=float(i), controllers=[]))
            got = [b["t"] for _, b in sub.messages(timeout_s=0.5)]
    ctx.term()
    assert got == [float(i) for i in range(50)]
    assert pub.subscribes >= 1


def test_wait_for_subscriber_honours_the_stop_event() -> None:
    stop = threading.Event()
    stop.set()
    ctx = zmq.Context()
    with ZmqPublisher(["inproc://xpub-b"], context=ctx, xpub=True) as pub:
        assert pub.wait_for_subscriber(10.0, stop) is False
        assert pub.poll_subscriptions() == 0
    ctx.term()


def test_plain_pub_has_no_subscriptions_to_poll() -> None:
    ctx = zmq.Context()
    with ZmqPublisher(["inproc://xpub-c"], context=ctx) as pub:
        assert pub.poll_subscriptions(0.01) == 0
    ctx.term()
