"""sd_notify client against a real AF_UNIX datagram socket, as systemd would listen."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from wiimocapd import sdnotify
from wiimocapd.sdnotify import Notifier, watchdog_interval_s


@pytest.fixture
def listener(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(1.0)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    yield sock
    sock.close()


def recv(sock: socket.socket) -> list[str]:
    return sock.recv(4096).decode().split("\n")


def test_module_functions_send_the_protocol_lines(listener: socket.socket) -> None:
    assert sdnotify.ready()
    assert recv(listener) == ["READY=1"]
    assert sdnotify.ready("streaming 4/4")
    assert recv(listener) == ["READY=1", "STATUS=streaming 4/4"]
    assert sdnotify.status("3 of 4 remotes\nconnected")
    assert recv(listener) == ["STATUS=3 of 4 remotes connected"]
    assert sdnotify.watchdog()
    assert recv(listener) == ["WATCHDOG=1"]
    assert sdnotify.stopping()
    assert recv(listener) == ["STOPPING=1"]
    before = time.monotonic_ns() // 1000
    assert sdnotify.reloading()
    reloading, mono = recv(listener)
    assert reloading == "RELOADING=1"
    assert before <= int(mono.removeprefix("MONOTONIC_USEC=")) <= time.monotonic_ns() // 1000


def test_abstract_namespace_address() -> None:
    name = f"wiimocapd-test-{os.getpid()}-{time.monotonic_ns()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(1.0)
        assert Notifier("@" + name).watchdog()
        assert sock.recv(100) == b"WATCHDOG=1"


def test_no_op_outside_systemd(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert not Notifier.from_env().enabled
    assert sdnotify.ready() is False and sdnotify.watchdog() is False


def test_send_failures_are_reported_not_raised(tmp_path: Path) -> None:
    assert Notifier(str(tmp_path / "gone")).ready() is False
    assert Notifier("vsock:2:1234").ready() is False
    assert Notifier("").enabled is False


def test_watchdog_interval() -> None:
    pid = str(os.getpid())
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000"}) == 5.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": pid}) == 5.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "5000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "soon"}) is None
    assert watchdog_interval_s({}) is None
