"""The daemon's threads carry their names into the kernel (top -H, ps -L, bench-daemon)."""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import pytest

from wiimocapd.osthread import name_current_thread

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")


def comm_of(native_id: int) -> str:
    return Path(f"/proc/self/task/{native_id}/comm").read_text().strip()


def test_a_thread_names_itself_in_the_kernel_cut_to_15_bytes() -> None:
    seen: dict[str, str] = {}

    def run() -> None:
        before = comm_of(threading.get_native_id())
        name_current_thread()
        seen["before"], seen["after"] = before, comm_of(threading.get_native_id())

    th = threading.Thread(target=run, name="zmq-peer-guard-and-more")
    th.start()
    th.join()
    assert seen["after"] == "zmq-peer-guard-"
    assert seen["before"] != seen["after"]
