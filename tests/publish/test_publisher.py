"""Real PUB/SUB over inproc, loopback tcp and ipc: delivery, never blocking, endpoint policy."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zmq

from wiimocapd.errors import ConfigError
from wiimocapd.publish import wire
from wiimocapd.publish.publisher import (
    DEFAULT_ENDPOINT,
    SkeletonBeacon,
    Subscriber,
    ZmqPublisher,
    check_endpoint,
    generate_curve_keypair,
    load_curve_public_keys,
    load_curve_secret_key,
    subscribe,
    wait_for_subscription,
)


@pytest.fixture
def ctx() -> Iterator[zmq.Context]:
    c = zmq.Context()
    yield c
    c.term()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def body(seq: int) -> dict:
    return wire.pose_message(seq=seq, t=seq / 60, t_pub=time.time(), joints_version=1,
                             quat=[[1.0, 0.0, 0.0, 0.0]] * 3, fresh=[True] * 8)


SKELETON = wire.skeleton_message(joints=["hips", "spine"], parents=[-1, 0],
                                 offsets=[[0, 0, 0], [0, 0.1, 0]])


def test_inproc_delivers_topics_by_prefix(ctx: zmq.Context) -> None:
    with ZmqPublisher(["inproc://wire-a"], context=ctx) as pub, \
         Subscriber("inproc://wire-a", ["pose", "skeleton"], context=ctx) as sub:
        wait_for_subscription(pub, sub, "pose", body(0))
        pub.publish("status", wire.status_message(t=0.0, controllers=[]))  # not subscribed
        pub.publish("skeleton", SKELETON)
        for i in range(1, 4):
            pub.publish("pose", body(i))
        got = list(sub.messages(timeout_s=0.2))
    topics = [t for t, _ in got]
    assert "status" not in topics and topics.count("skeleton") == 1
    seqs = [b["seq"] for t, b in got if t == "pose"]
    assert seqs[-3:] == [1, 2, 3]
    assert pub.dropped == 0 and pub.sent >= 5


def test_loopback_tcp_round_trip_and_subscribe_iterator() -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint]) as pub:
        assert pub.endpoints == [endpoint]
        with Subscriber(endpoint, ["pose"]) as sub:
            wait_for_subscription(pub, sub, "pose", body(0))
        it = subscribe(endpoint, ["skeleton"], timeout_s=2.0, max_messages=1)
        got: list = []
        t = threading.Thread(target=lambda: got.extend(it))
        t.start()
        deadline = time.monotonic() + 3
        while t.is_alive() and time.monotonic() < deadline:
            pub.publish("skeleton", SKELETON)
            time.sleep(0.01)
        t.join(10)
    assert got == [("skeleton", SKELETON)]


def test_ephemeral_port_is_reported() -> None:
    with ZmqPublisher(["tcp://127.0.0.1:*"]) as pub:
        assert pub.endpoints[0].startswith("tcp://127.0.0.1:")
        assert int(pub.endpoints[0].rsplit(":", 1)[1]) > 0


def test_stalled_subscriber_never_blocks_publish() -> None:
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], sndhwm=10) as pub, \
         Subscriber(endpoint, [""], rcvhwm=1) as stalled, \
         Subscriber(endpoint, ["pose"]) as fast:
        wait_for_subscription(pub, stalled, "pose", body(0))
        wait_for_subscription(pub, fast, "pose", body(0))
        # `stalled` never reads again; its queues fill up after a few messages
        start = time.monotonic()
        for i in range(1, 10_001):
            pub.publish("pose", body(i))
        elapsed = time.monotonic() - start
        seen = [m[1]["seq"] for m in fast.messages(timeout_s=0.2)]
        pub.publish("pose", body(10_001))  # after the burst, as at a 60 Hz pace
        latest = fast.recv(timeout_s=1.0)
    assert elapsed < 10  # well under 1 s here; a blocking send would hang forever
    assert len(seen) > 10  # the fast client kept receiving during the burst
    # libzmq drops silently per subscriber at the HWM, so `dropped` (whole sends refused with
    # EAGAIN) may stay 0; what matters is that the fast client gets the newest pose
    assert pub.dropped > 0 or (latest is not None and latest[1]["seq"] == 10_001)


def test_publishing_with_no_subscriber_is_fine() -> None:
    with ZmqPublisher(["tcp://127.0.0.1:*"]) as pub:
        assert all(pub.publish("pose", body(i)) for i in range(1000))


def test_ipc_endpoint_in_a_tmp_dir(tmp_path: Path) -> None:
    endpoint = f"ipc://{tmp_path}/wiimocapd.sock"
    with ZmqPublisher([endpoint]) as pub, Subscriber(endpoint, ["pose"]) as sub:
        assert (tmp_path / "wiimocapd.sock").exists()
        topic, got = wait_for_subscription(pub, sub, "pose", body(5))
    assert (topic, got["seq"]) == ("pose", 5)


@pytest.mark.parametrize("endpoint", [
    "tcp://0.0.0.0:5556", "tcp://*:5556", "tcp://eth0:5556", "tcp://192.168.1.2:5556",
    "tcp://[::]:5556", "tcp://example.org:5556",
])
def test_non_loopback_is_refused_unless_allowed(endpoint: str) -> None:
    assert "not a loopback address" in check_endpoint(endpoint)
    assert check_endpoint(endpoint, allow_remote=True) == ""
    with pytest.raises(ConfigError, match="allow_remote"):
        ZmqPublisher([endpoint])


@pytest.mark.parametrize("endpoint", [
    DEFAULT_ENDPOINT, "tcp://127.0.0.2:1", "tcp://localhost:*", "tcp://[::1]:5556", "tcp://lo:9",
    "ipc:///run/wiimocapd/pose.sock", "inproc://x",
])
def test_loopback_ipc_and_inproc_are_allowed(endpoint: str) -> None:
    assert check_endpoint(endpoint) == ""


@pytest.mark.parametrize("endpoint, match", [
    ("127.0.0.1:5556", "not a ZeroMQ endpoint"), ("udp://127.0.0.1:5", "not supported"),
    ("tcp://127.0.0.1", "expected tcp://"), ("tcp://127.0.0.1:70000", "out of range"),
])
def test_malformed_endpoints(endpoint: str, match: str) -> None:
    assert match in check_endpoint(endpoint)


def test_bind_failure_is_a_config_error() -> None:
    with ZmqPublisher(["tcp://127.0.0.1:*"]) as pub:
        with pytest.raises(ConfigError, match="cannot bind"):
            ZmqPublisher([pub.endpoints[0]])


def test_second_thread_is_refused(ctx: zmq.Context) -> None:
    pub = ZmqPublisher(["inproc://owner"], context=ctx)
    pub.publish("pose", body(0))
    errors: list[BaseException] = []
    t = threading.Thread(target=lambda: _catch(errors, lambda: pub.publish("pose", body(1))))
    t.start()
    t.join(10)
    pub.close()
    assert isinstance(errors[0], RuntimeError)


def _catch(errors: list[BaseException], fn: object) -> None:
    try:
        fn()  # type: ignore[operator]
    except BaseException as err:  # noqa: BLE001 - recorded for the main thread
        errors.append(err)


def test_curve_encrypts_and_allows_only_listed_clients(tmp_path: Path, ctx: zmq.Context) -> None:
    server_pub, server_sec = generate_curve_keypair()
    good, bad = generate_curve_keypair(), generate_curve_keypair()
    key_file = tmp_path / "server.key_secret"
    key_file.write_text(server_sec + "\n")
    assert load_curve_secret_key(key_file) == server_sec
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    with ZmqPublisher([endpoint], curve_secret_key=load_curve_secret_key(key_file),
                      curve_client_keys=[good[0]], context=ctx) as pub, \
         Subscriber(endpoint, ["pose"], curve_server_key=server_pub, curve_keypair=good,
                    context=ctx) as ok, \
         Subscriber(endpoint, ["pose"], curve_server_key=server_pub, curve_keypair=bad,
                    context=ctx) as refused, \
         Subscriber(endpoint, ["pose"], context=ctx) as plain:
        wait_for_subscription(pub, ok, "pose", body(1))
        for i in range(20):
            pub.publish("pose", body(i))
        assert refused.recv(timeout_s=0.2) is None
        assert plain.recv(timeout_s=0.05) is None


def test_curve_key_file_in_certificate_format(tmp_path: Path) -> None:
    import zmq.auth

    _, secret_file = zmq.auth.create_certificates(str(tmp_path), "server")
    _, secret = zmq.auth.load_certificate(secret_file)
    assert load_curve_secret_key(secret_file) == secret.decode()
    (tmp_path / "bad").write_text("nope")
    with pytest.raises(ConfigError, match="no 40-character"):
        load_curve_secret_key(tmp_path / "bad")
    with pytest.raises(ConfigError, match="cannot read"):
        load_curve_secret_key(tmp_path / "missing")


def test_skeleton_beacon_fires_at_start_on_change_and_every_second() -> None:
    b = SkeletonBeacon(period_s=1.0)
    ticks = [i / 60 for i in range(181)]
    sent = [t for t in ticks if b.due(t, joints_version=1)]
    assert sent == pytest.approx([0.0, 1.0, 2.0, 3.0])
    assert b.due(3.01, joints_version=2)  # skeleton changed
    assert not b.due(3.02, joints_version=2)
    assert b.due(0.0, joints_version=2)  # clock went back (replay restarted)


def test_client_allow_list_file(tmp_path: Path) -> None:
    a, b = generate_curve_keypair()[0], generate_curve_keypair()[0]
    hashy = "#" + a[1:]  # Z85 uses '#': a key may start with it
    (tmp_path / "clients.keys").write_text(f"# game PC\n{a}\n\n  {b}  laptop\n{hashy}\n")
    assert load_curve_public_keys(tmp_path / "clients.keys") == [a, b, hashy]
    (tmp_path / "bad.keys").write_text("short\n")
    with pytest.raises(ConfigError, match=r"bad.keys:1: not a 40-character"):
        load_curve_public_keys(tmp_path / "bad.keys")
    with pytest.raises(ConfigError, match="needs curve_secret_key"):
        ZmqPublisher(["tcp://127.0.0.1:*"], curve_client_keys=[a])


def test_the_python_client_needs_only_pyzmq_and_msgpack() -> None:
    """A game or tool that only subscribes installs pyzmq and msgpack: the client side of the
    package imports and receives with numpy, scipy, structlog and hidapi unavailable."""
    import subprocess
    import sys

    code = """
import sys
for name in ("numpy", "scipy", "structlog", "hid", "numba"):
    sys.modules[name] = None  # any import of them raises ImportError
import zmq
from wiimocapd.publish import wire
from wiimocapd.publish.publisher import Subscriber, ZmqPublisher, subscribe
pose = wire.pose_message(seq=0, t=0.0, t_pub=0.0, joints_version=1, quat=[[1.0, 0, 0, 0]] * 18,
                         fresh=[True] * 8)
ctx = zmq.Context()
with ZmqPublisher(["inproc://client-only"], context=ctx) as pub, \
        Subscriber("inproc://client-only", ["pose"], context=ctx) as sub:
    assert callable(subscribe)
    for _ in range(50):
        pub.publish("pose", pose)
        got = sub.recv(timeout_s=0.1)
        if got is not None:
            break
    print(got[0], got[1]["seq"])
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["pose", "0"]
