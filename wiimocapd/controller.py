"""What the capture pipeline needs from a controller driver, whatever the controller is.

A session is sans-I/O: the link feeds it input reports and the time (``receive``, ``poll``) and
writes what ``outgoing`` returns. It answers with the controller-neutral events below; a driver
may subclass them to carry its own detail (the Wii Remote's extension kind, its calibration
blocks), the link only reads the attributes documented here.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

__all__ = [
    "AccelSample",
    "BatteryStatus",
    "ButtonState",
    "ControllerSession",
    "LinkRecovered",
    "LinkStale",
    "Notice",
    "ReconnectNeeded",
    "SensorPresence",
    "SessionEvent",
    "SessionFactory",
    "Streaming",
]


class SessionEvent:
    """Base of everything a session reports."""

    __slots__ = ()


@dataclass(frozen=True)
class AccelSample(SessionEvent):
    """One calibrated accelerometer reading of ``sensor`` (the controller's own name for it,
    e.g. ``"remote"``, ``"nunchuk"``), timestamped with the report's arrival time."""

    t: float
    sensor: str
    raw: tuple[int, ...]
    accel_g: tuple[float, float, float]


@dataclass(frozen=True)
class ButtonState(SessionEvent):
    """The buttons of ``sensor``'s device half changed; ``mask`` is the controller's own bit
    word (a Wii Remote's ``BB BB``), so a replay sees the presses the live capture saw."""

    t: float
    sensor: str
    mask: int


@dataclass(frozen=True)
class BatteryStatus(SessionEvent):
    """Battery level 0..1 (``raw`` is the controller's own reading) and its low flag."""

    raw: int
    fraction: float
    low: bool


@dataclass(frozen=True)
class Streaming(SessionEvent):
    """Continuous reporting was (re)configured; ``mode`` is the controller's own mode id."""

    mode: int


@dataclass(frozen=True)
class LinkStale(SessionEvent):
    """No input report for more than the session's stale time while streaming (once per gap)."""

    t: float
    gap_s: float


@dataclass(frozen=True)
class LinkRecovered(SessionEvent):
    """A report arrived after a LinkStale; ``gap_s`` is how long the silence lasted."""

    t: float
    gap_s: float


@dataclass(frozen=True)
class ReconnectNeeded(SessionEvent):
    """No report for longer than the session's reconnect time: reopen the transport."""

    t: float
    gap_s: float


class SensorPresence(SessionEvent):
    """A detachable sensor came or went: subclasses say which and what is attached."""

    __slots__ = ()

    @property
    def sensor(self) -> str:
        """The session's name for the sensor (as in :class:`AccelSample`)."""
        raise NotImplementedError

    @property
    def present(self) -> bool:
        """Whether its samples can follow."""
        raise NotImplementedError

    @property
    def detail(self) -> str:
        """What is attached, for logs and status (e.g. ``"nunchuk"``, ``"none"``)."""
        raise NotImplementedError


class Notice(SessionEvent):
    """Worth a log line, changes no data. Subclasses set ``event`` (the log event name) and
    ``level`` ("debug", "info" or "warning") and may add :meth:`fields`."""

    __slots__ = ()
    event: ClassVar[str]
    level: ClassVar[str]

    def fields(self) -> dict[str, Any]:
        """Key-value pairs of the log line."""
        return {}


class SessionStatsLike(Protocol):
    """The counters the daemon's status rows read: unusable input reports by reason."""

    unusable: Counter[str]


class ControllerSession(Protocol):
    """A controller driver as :class:`~wiimocapd.capture.link.ControllerLink` drives it."""

    @property
    def stats(self) -> SessionStatsLike: ...

    def start(self, t: float) -> None: ...

    def receive(self, data: bytes, t: float) -> list[SessionEvent]: ...

    def poll(self, t: float) -> list[SessionEvent]: ...

    def outgoing(self) -> list[bytes]: ...


#: ``factory(slot, device_info, **session_kwargs)``: the session for one opened device.
SessionFactory = Callable[..., ControllerSession]
