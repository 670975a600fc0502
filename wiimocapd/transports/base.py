"""The one interface every transport (hidraw, replay, simulated) implements; controller-neutral.

Which devices are Wii Remotes is :mod:`wiimocapd.wiimote.identity`'s business, not a transport's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

# Linux bus numbers (include/uapi/linux/input.h), as hid-recorder's ``I:`` line and hid-replay
# use them; hidapi's own ``bus_type`` enum numbers the same buses differently.
BUS_USB = 0x03
BUS_BLUETOOTH = 0x05
BUS_I2C = 0x18
BUS_SPI = 0x1C


@dataclass(frozen=True)
class DeviceInfo:
    """Identity of one controller. ``serial`` is its Bluetooth address, stable across reconnects.

    ``bus`` is the Linux bus number (5 = Bluetooth); ``driver`` the kernel HID driver bound to
    the device when known (``wiimote`` = hid-wiimote, ``hid-generic``), else "".
    """

    name: str = ""
    vendor_id: int = 0
    product_id: int = 0
    bus: int = BUS_BLUETOOTH
    serial: str = ""
    path: str = ""
    driver: str = ""


@dataclass(frozen=True)
class TimedReport:
    """One input report as read from a device, with its arrival time.

    ``t`` is seconds on the transport's clock: ``time.monotonic()`` for hidraw, recording time for
    replay, simulated time for the simulator. ``data`` is ``[report_id, payload...]``.
    """

    t: float
    data: bytes


@runtime_checkable
class Transport(Protocol):
    """Reads and writes raw reports of one controller.

    ``read`` returns None only when nothing arrived before the timeout, and raises
    :class:`~wiimocapd.errors.TransportError` when the device is gone. ``write`` raises
    TransportError on failure (hidapi's ``-1``).
    """

    info: DeviceInfo

    def read(self, timeout_s: float) -> TimedReport | None: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class Clock(Protocol):
    """Time source injected everywhere a clock is needed (tests use a virtual one)."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    """The real clock: ``time.monotonic`` and ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock:
    """A clock that only moves when slept on: deterministic, instant tests and offline synthesis."""

    def __init__(self, t0: float = 0.0) -> None:
        self.t = float(t0)

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.t += seconds

    def advance_to(self, t: float) -> None:
        """Move forward to ``t`` (never backwards)."""
        self.t = max(self.t, t)
