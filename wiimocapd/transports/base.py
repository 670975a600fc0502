"""The one interface every transport (hidraw, replay, simulated) implements."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

VENDOR_NINTENDO = 0x057E
PRODUCT_RVL_CNT_01 = 0x0306  # Wii Remote (Gen 1 / early RVL-036)
PRODUCT_RVL_CNT_01_TR = 0x0330  # Wii Remote Plus; also the Wii U Pro Controller (-UC): filter by name
WIIMOTE_PRODUCTS = (PRODUCT_RVL_CNT_01, PRODUCT_RVL_CNT_01_TR)
BUS_BLUETOOTH = 0x0005


@dataclass(frozen=True)
class DeviceInfo:
    """Identity of one controller. ``serial`` is its Bluetooth address, stable across reconnects."""

    name: str = "Nintendo RVL-CNT-01"
    vendor_id: int = VENDOR_NINTENDO
    product_id: int = PRODUCT_RVL_CNT_01
    bus: int = BUS_BLUETOOTH
    serial: str = ""
    path: str = ""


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
