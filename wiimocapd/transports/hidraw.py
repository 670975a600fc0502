"""Real controllers through cython-hidapi's ``hidraw`` backend (the only module that imports it).

PROTOCOL.md section 0.1: the PyPI ``hidapi`` wheel's ``hid`` module is the libusb backend, which
cannot see Bluetooth devices; the hidraw backend ships as a second module, ``hidraw``. We fall back
to ``hid`` only when ``hidraw`` is missing (a source build with HIDAPI_WITH_HIDRAW=1).
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import structlog

from ..errors import TransportError
from .base import BUS_BLUETOOTH, BUS_I2C, BUS_SPI, BUS_USB, DeviceInfo, TimedReport

MAX_INPUT_LEN = 22  # report id + the longest input payload (21 bytes) [XE rdesc]
# hidapi's hid_bus_type (HID_API_BUS_USB = 1, _BLUETOOTH = 2, _I2C = 3, _SPI = 4) -> the Linux bus
# numbers DeviceInfo (and hid-recorder's "I:" line) use [HA hidapi.h, linux/input.h]
HIDAPI_BUS_TO_LINUX = {1: BUS_USB, 2: BUS_BLUETOOTH, 3: BUS_I2C, 4: BUS_SPI}
HID_WIIMOTE = "wiimote"  # hid-wiimote's driver name under /sys/bus/hid/drivers
log = structlog.get_logger("wiimocapd.hidraw")

#: ``match(info) -> bool``: whether an enumerated device is a controller this caller drives.
DeviceMatcher = Callable[[DeviceInfo], bool]


def load_backend() -> ModuleType:
    """Import the Bluetooth-capable hidapi backend, or raise TransportError with a hint."""
    try:
        import hidraw

        return hidraw
    except ImportError:
        pass
    try:
        import hid
    except ImportError as err:
        raise TransportError("hidapi is not installed: pip install hidapi") from err
    log.warning("hidraw_backend_missing",
                hint="the 'hid' module may be the libusb backend, which cannot see Bluetooth")
    return hid


def kernel_driver(path: str) -> str | None:
    """Name of the kernel HID driver bound to a ``/dev/hidrawN`` node, if it can be read."""
    node = Path(path).name
    link = Path("/sys/class/hidraw") / node / "device" / "driver"
    try:
        return Path(os.readlink(link)).name
    except OSError:
        return None


def report_kernel_driver(info: DeviceInfo) -> str:
    """Log which kernel driver holds the device (``controller_driver``) and return its name.

    hid-wiimote bound is the normal case on a stock kernel: it is the only driver that gives a
    Wii Remote a hidraw node (hid-generic refuses devices with a special driver), and wiimocapd
    tolerates its traffic. Its input nodes (evdev) stay unused by wiimocapd.
    """
    driver = info.driver or kernel_driver(info.path) or "unknown"
    if driver == HID_WIIMOTE:
        log.info("controller_driver", path=info.path, serial=info.serial, driver="hid-wiimote",
                 note="kernel driver bound beside wiimocapd (supported): its requests and "
                      "report-mode changes are tolerated")
    else:
        log.info("controller_driver", path=info.path, serial=info.serial, driver=driver)
    return driver


def linux_bus(hidapi_bus_type: Any) -> int:
    """hidapi's ``bus_type`` as a Linux bus number; missing (old hidapi) means Bluetooth."""
    if hidapi_bus_type is None:
        return BUS_BLUETOOTH
    return HIDAPI_BUS_TO_LINUX.get(int(hidapi_bus_type), 0)


def enumerate_devices(match: DeviceMatcher, backend: ModuleType | None = None,
                      vendor_id: int = 0) -> list[DeviceInfo]:
    """Every device hidapi can see right now (of ``vendor_id``, 0 = any) that ``match`` takes."""
    backend = backend or load_backend()
    found = []
    for d in backend.enumerate(vendor_id, 0):
        path = d.get("path", b"")
        path = path.decode(errors="replace") if isinstance(path, bytes) else str(path)
        info = DeviceInfo(name=d.get("product_string") or "",
                          vendor_id=int(d.get("vendor_id", 0) or 0),
                          product_id=int(d.get("product_id", 0) or 0),
                          bus=linux_bus(d.get("bus_type")),
                          serial=(d.get("serial_number") or "").upper(), path=path)
        if match(info):
            found.append(info)
    return found


class HidrawTransport:
    """One open controller. Reads block in hidapi with a timeout (GIL released); writes are
    serialised by a lock because hidapi allows only one writer beside the reader [HA #532]."""

    def __init__(self, info: DeviceInfo, backend: ModuleType | None = None) -> None:
        self.info = info
        self._backend = backend or load_backend()
        self._lock = threading.Lock()
        self._dev: Any = self._backend.device()
        self.info = dataclasses.replace(info, driver=report_kernel_driver(info))
        try:
            self._dev.open_path(info.path.encode())
        except PermissionError as err:
            raise TransportError(f"{info.path}: permission denied (install the udev rule "
                                 f"systemd/70-wiimocapd.rules and join its group)") from err
        except (OSError, RuntimeError) as err:
            raise TransportError(f"{info.path}: open failed: {err}") from err

    def read(self, timeout_s: float) -> TimedReport | None:
        # timeout_ms=0 would call the blocking hid_read: always pass >= 1 ms
        timeout_ms = max(1, int(round(timeout_s * 1000)))
        try:
            data = self._dev.read(MAX_INPUT_LEN, timeout_ms)
        except (OSError, ValueError) as err:
            raise TransportError(f"{self.info.path}: read failed: {err}") from err
        t = time.monotonic()
        if not data:
            return None
        return TimedReport(t, bytes(data))

    def write(self, data: bytes) -> None:
        with self._lock:
            try:
                n = self._dev.write(bytes(data))
            except (OSError, ValueError) as err:
                raise TransportError(f"{self.info.path}: write failed: {err}") from err
        if n < 0:  # cython-hidapi returns -1 instead of raising [CH]
            raise TransportError(f"{self.info.path}: write failed (-1)")

    def close(self) -> None:
        with self._lock:
            try:
                self._dev.close()
            except Exception:
                pass


class HidrawScanner:
    """Finds controllers and hands out openers that follow one controller across reconnects.

    A controller is identified by its serial (Bluetooth address): the hidraw path changes on
    every reconnect (PROTOCOL.md section 2.5). Slots configured without an address take the
    first controller nobody else has claimed.
    """

    def __init__(self, backend: ModuleType | None = None,
                 enumerate_fn: Callable[[], list[DeviceInfo]] | None = None, *,
                 match: DeviceMatcher | None = None) -> None:
        self._backend = backend
        self._enumerate: Callable[[], list[DeviceInfo]]
        if enumerate_fn is not None:
            self._enumerate = enumerate_fn
        elif match is not None:
            wanted = match
            self._enumerate = lambda: enumerate_devices(wanted, self._backend)
        else:
            raise ValueError("HidrawScanner needs match= (which devices to take) or enumerate_fn")
        self.claimed: dict[int, str] = {}
        self._lock = threading.Lock()

    def opener(self, slot: int, address: str | None = None) -> Callable[[], HidrawTransport]:
        """An opener for ``slot``: reopens the same controller after the first connect."""
        want = address.upper() if address else None

        def open_slot() -> HidrawTransport:
            with self._lock:
                serial = want or self.claimed.get(slot)
                others = {s for k, s in self.claimed.items() if k != slot}
                for info in self._enumerate():
                    if serial is not None and info.serial != serial:
                        continue
                    if serial is None and info.serial in others:
                        continue
                    transport = HidrawTransport(info, self._backend)
                    self.claimed[slot] = info.serial
                    return transport
            raise TransportError(f"slot {slot}: no controller"
                                 + (f" with address {serial}" if serial else ""))

        return open_slot
