"""The hidraw transport against a fake cython-hidapi backend that fronts a simulated Wii Remote.

cython-hidapi is the one foreign boundary without a cheap fake, so it is replaced here by an object
with its API (``enumerate``, ``device().open_path/read/write/close``, ``write`` returning -1,
``read`` raising IOError on disconnect); behind it is the simulated Wii Remote.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import structlog

from wiimocapd.capture.snapshot import SnapshotBuffer
from wiimocapd.capture.sources import wiimote_link
from wiimocapd.errors import TransportError
from wiimocapd.transports import hidraw as hr
from wiimocapd.transports.base import BUS_BLUETOOTH, MonotonicClock
from wiimocapd.transports.recording import RecordingWriter
from wiimocapd.transports.simulated import SimulatedWiimote
from wiimocapd.wiimote.identity import is_wii_remote_info

HID_API_BUS_BLUETOOTH = 0x02  # hidapi's hid_bus_type, not the Linux bus number (5)


class FakeBackend:
    """Looks like the ``hidraw`` module: devices keyed by path."""

    def __init__(self) -> None:
        self.devices: dict[bytes, dict] = {}
        self.sims: dict[bytes, SimulatedWiimote] = {}

    def add(self, path: bytes, pid: int, name: str, serial: str, sim=None, vid: int = 0x057E
            ) -> None:
        self.devices[path] = {"path": path, "vendor_id": vid, "product_id": pid,
                              "serial_number": serial, "product_string": name,
                              "bus_type": HID_API_BUS_BLUETOOTH}
        if sim is not None:
            self.sims[path] = sim

    def enumerate(self, vid: int = 0, pid: int = 0) -> list[dict]:
        return [d for d in self.devices.values() if not vid or d["vendor_id"] == vid]

    def device(self) -> FakeDevice:
        return FakeDevice(self)


class FakeDevice:
    def __init__(self, backend: FakeBackend) -> None:
        self.backend, self.sim, self.fail_writes = backend, None, False

    def open_path(self, path: bytes) -> None:
        if path not in self.backend.devices:
            raise OSError("open failed")
        self.sim = self.backend.sims.get(path)

    def read(self, n: int, timeout_ms: int = 0) -> list[int]:
        assert timeout_ms > 0, "timeout_ms=0 would block in hid_read"
        try:
            r = self.sim.read(timeout_ms / 1000)
        except TransportError as err:
            raise OSError("read error") from err
        return [] if r is None else list(r.data[:n])

    def write(self, data: bytes) -> int:
        if self.fail_writes or not self.sim.connected:
            return -1
        self.sim.write(bytes(data))
        return len(data)

    def close(self) -> None:
        pass


@pytest.fixture
def backend(monkeypatch):
    monkeypatch.setattr(hr, "kernel_driver", lambda path: None)
    with structlog.testing.capture_logs():  # opening a device logs its driver
        yield FakeBackend()


def enumerate_wiimotes(backend):
    return hr.enumerate_devices(is_wii_remote_info, backend)


def test_enumerate_keeps_wii_remotes_and_plus_but_not_wii_u_pro(backend):
    backend.add(b"/dev/hidraw1", 0x0306, "Nintendo RVL-CNT-01", "00:1f:32:00:00:01")
    backend.add(b"/dev/hidraw2", 0x0330, "Nintendo RVL-CNT-01-TR", "00:1f:32:00:00:02")
    backend.add(b"/dev/hidraw3", 0x0330, "Nintendo RVL-CNT-01-UC", "00:1f:32:00:00:03")
    backend.add(b"/dev/hidraw4", 0x0306, "Some Gamepad", "00:1f:32:00:00:04", vid=0x054C)
    found = enumerate_wiimotes(backend)
    assert [d.path for d in found] == ["/dev/hidraw1", "/dev/hidraw2"]
    assert found[0].serial == "00:1F:32:00:00:01"  # addresses normalised upper case


def test_enumerated_bus_is_the_linux_bus_number_hid_recorder_writes(backend):
    # hidapi says HID_API_BUS_BLUETOOTH (2); hid-recorder and hid-replay mean BUS_BLUETOOTH (5)
    backend.add(b"/dev/hidraw1", 0x0306, "Nintendo RVL-CNT-01", "00:1f:32:00:00:01")
    (info,) = enumerate_wiimotes(backend)
    assert info.bus == BUS_BLUETOOTH == 5
    buf = io.StringIO()
    with RecordingWriter(buf) as writer:
        writer.write_event(writer.add_device(info), 0.0, b"\x30\x00\x00")
    assert "I: 5 057e 0306" in buf.getvalue().splitlines()


def test_bring_up_and_stream_through_hidraw(backend):
    sim = SimulatedWiimote(lambda t: (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
                           clock=MonotonicClock(), index=0)
    backend.add(b"/dev/hidraw0", 0x0306, "Nintendo RVL-CNT-01", sim.info.serial, sim)
    scanner = hr.HidrawScanner(backend, match=is_wii_remote_info)
    buf = SnapshotBuffer()
    link = wiimote_link(0, buf, 0, 1, opener=scanner.opener(0))
    clock = MonotonicClock()
    with structlog.testing.capture_logs():
        assert link.try_reconnect(clock.now())
        for _ in range(60):
            link.step(clock.now, timeout_s=0.01)
    assert link.stats.state == "streaming"
    f = buf.take(clock.now())
    np.testing.assert_allclose(f.accel_g[0], [0, 0, 1], atol=0.03)
    np.testing.assert_allclose(f.accel_g[1], [0, 1, 0], atol=0.03)
    assert scanner.claimed == {0: sim.info.serial.upper()}


def test_failed_write_and_read_are_disconnects(backend):
    sim = SimulatedWiimote(clock=MonotonicClock())
    backend.add(b"/dev/hidraw0", 0x0306, "Nintendo RVL-CNT-01", "00:1F:32:00:00:09", sim)
    t = hr.HidrawTransport(enumerate_wiimotes(backend)[0], backend)
    t._dev.fail_writes = True
    with pytest.raises(TransportError, match="-1"):
        t.write(b"\x15\x00")
    sim.disconnect()
    with pytest.raises(TransportError, match="read failed"):
        t.read(0.01)


def test_opener_follows_the_address_across_a_new_node(backend):
    backend.add(b"/dev/hidraw4", 0x0306, "Nintendo RVL-CNT-01", "00:1F:32:00:00:0A",
                SimulatedWiimote(clock=MonotonicClock()))
    backend.add(b"/dev/hidraw5", 0x0306, "Nintendo RVL-CNT-01", "00:1F:32:00:00:0B",
                SimulatedWiimote(clock=MonotonicClock()))
    scanner = hr.HidrawScanner(backend, match=is_wii_remote_info)
    first = scanner.opener(0)()
    other = scanner.opener(1)()
    assert {first.info.serial, other.info.serial} == {"00:1F:32:00:00:0A", "00:1F:32:00:00:0B"}
    # the remote reconnects on a new hidraw node: slot 0 gets the same remote back
    serial0 = first.info.serial
    old = next(p for p, d in backend.devices.items() if d["serial_number"] == serial0)
    backend.devices[b"/dev/hidraw9"] = {**backend.devices.pop(old), "path": b"/dev/hidraw9"}
    again = scanner.opener(0)()
    assert again.info.serial == serial0 and again.info.path == "/dev/hidraw9"
    with pytest.raises(TransportError, match="no controller"):
        hr.HidrawScanner(backend, match=is_wii_remote_info).opener(2, "00:1F:32:FF:FF:FF")()


@pytest.mark.parametrize(("driver", "shown"), [("wiimote", "hid-wiimote"),
                                               ("hid-generic", "hid-generic"), (None, "unknown")])
def test_the_driver_holding_each_remote_is_reported_at_open(backend, monkeypatch, driver, shown):
    # hid-wiimote bound is the supported stock setup (blacklisting it removes the hidraw node:
    # hid-generic refuses a device with a special driver), so it is reported, not warned about
    monkeypatch.setattr(hr, "kernel_driver", lambda path: driver)
    backend.add(b"/dev/hidraw0", 0x0306, "Nintendo RVL-CNT-01", "00:1F:32:00:00:09",
                SimulatedWiimote(clock=MonotonicClock()))
    with structlog.testing.capture_logs() as logs:
        transport = hr.HidrawTransport(enumerate_wiimotes(backend)[0], backend)
    (line,) = [e for e in logs if e["event"] == "controller_driver"]
    assert line["log_level"] == "info" and line["driver"] == shown
    assert line["path"] == "/dev/hidraw0" and line["serial"] == "00:1F:32:00:00:09"
    assert not any("blacklist" in str(v) for e in logs for v in e.values())
    assert transport.info.driver == (driver or "unknown")
