"""``wiimocapd run --vmc/--vrchat``: the daemon's datagrams read back with python-osc."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

from pythonosc.osc_bundle import OscBundle

from tests.daemon_support import ROOT, free_port, start_daemon, stop


def _listen() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def _drain(sockets: list[socket.socket], seconds: float) -> list[list[bytes]]:
    got: list[list[bytes]] = [[] for _ in sockets]
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for i, s in enumerate(sockets):
            try:
                while True:
                    got[i].append(s.recvfrom(65536)[0])
            except (TimeoutError, BlockingIOError):
                pass
    return got


def test_run_sends_vmc_and_vrchat_to_their_targets(tmp_path: Path) -> None:
    vmc, vrc = _listen(), _listen()
    config = tmp_path / "body.toml"
    config.write_text("[body]\nheight_m = 1.70\n")
    proc = start_daemon("--config", str(config), "--replay", str(ROOT / "fixtures" / "demo.hid"),
                        "--pub", f"tcp://127.0.0.1:{free_port()}", "--seconds", "2",
                        "--vmc", f"127.0.0.1:{vmc.getsockname()[1]}",
                        "--vrchat", f"127.0.0.1:{vrc.getsockname()[1]}",
                        stderr_path=tmp_path / "daemon.log")
    try:
        vmc_packets, vrc_packets = _drain([vmc, vrc], 12.0)
        assert proc.wait(timeout=20) == 0
    finally:
        stop(proc)
        vmc.close()
        vrc.close()
    log = (tmp_path / "daemon.log").read_text()
    assert vmc_packets and vrc_packets, log[-2000:]
    assert all(len(p) <= 1400 for p in vmc_packets + vrc_packets)
    msgs = [m for p in vmc_packets for m in OscBundle(p)]
    frames = sum(m.address == "/VMC/Ext/T" for m in msgs)
    assert frames >= 100  # 2 s of 60 Hz poses (a datagram or two lost on a busy host is fine)
    bones = {m.params[0] for m in msgs if m.address == "/VMC/Ext/Bone/Pos"}
    assert len(bones) >= 15 and {"Hips", "LeftUpperLeg", "RightLowerArm"} <= bones
    for m in msgs:
        if m.address == "/VMC/Ext/Bone/Pos":
            assert abs(math.sqrt(sum(c * c for c in m.params[4:8])) - 1.0) < 1e-5
    assert sum(m.address == "/VMC/Ext/Root/Pos" for m in msgs) == frames
    assert sum(m.address == "/VMC/Ext/OK" for m in msgs) == frames
    tracked = [m for p in vrc_packets for m in OscBundle(p)]
    addresses = {m.address for m in tracked}
    assert addresses == {f"/tracking/trackers/{n}/{k}" for n in range(1, 9)
                         for k in ("position", "rotation")}
    hips = [m.params[1] for m in tracked if m.address == "/tracking/trackers/1/position"]
    assert 0.8 <= sum(hips) / len(hips) <= 1.1


def test_a_missing_receiver_does_not_stop_the_stream(tmp_path: Path) -> None:
    """Nothing listens on the VMC port: the daemon runs its frames and exits 0."""
    port = free_port()
    proc = start_daemon("--replay", str(ROOT / "fixtures" / "demo.hid"), "--fast",
                        "--pub", f"tcp://127.0.0.1:{free_port()}", "--seconds", "1",
                        "--vmc", f"127.0.0.1:{port}", stderr_path=tmp_path / "daemon.log")
    try:
        assert proc.wait(timeout=30) == 0
    finally:
        stop(proc)
    assert '"daemon_stopped"' in (tmp_path / "daemon.log").read_text()
