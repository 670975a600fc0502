"""What every output receives (:class:`PoseFrame`, :class:`StatusFrame`, a skeleton) and the
:class:`Output` protocol it implements; see the package docstring for how to write one."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..errors import WiimocapError

if TYPE_CHECKING:
    from ..config import Config
    from ..publish.wire import ControllerStatus
    from ..skeleton.skeleton import Skeleton


class OutputFailed(WiimocapError):
    """Raised by :meth:`Output.poll` when an output cannot send again (its thread died, its
    socket is gone): the daemon closes and drops it. Any other exception is one failed call."""


@dataclass(frozen=True)
class PoseFrame:
    """One tick's pose and the sensor data it came from, as every output gets it.

    Attributes
    ----------
    seq : int
        Tick counter: 0 for the first pose after start, +1 per tick, never skipping.
    t : float
        Capture time of the tick, seconds (monotonic clock live, recording time in replays).
    t_pub : float
        ``time.time()`` when the frame was built (latency across hosts).
    joints_version : int
        Identifies the skeleton (:meth:`Output.send_skeleton`) the rotations refer to.
    quat : ndarray of shape (n_joints, 4)
        Local rotation of each joint relative to its parent, ``[w, x, y, z]``, in the model's
        joint order and rest pose, as the model gives them (unit rows; the root has no heading).
    cluster : int
        The model's cluster for this pose (-1 if it has none).
    blend : tuple of (int, float), or None
        ``(cluster, weight)`` pairs when several clusters contributed.
    flags : tuple of str
        ``sensor_missing``, ``no_sensors``, ``stale``, ``no_model``, ``time_jump`` ...
        (docs/wire-format.md).
    sensor_names : tuple of str
        The configured sensors, in the order of the arrays below (slot 0 remote, slot 0
        Nunchuk, slot 1 remote, ...).
    accel_g : ndarray of shape (n_sensors, 3)
        Each sensor's specific force in its own axes, in g, as captured (held where not fresh).
    fresh, connected, available : ndarray of shape (n_sensors,), bool
        A new sample this tick; the controller (or Nunchuk) is present; the model could use it.
    ticks_since_fresh : ndarray of shape (n_sensors,), int
        Ticks the value has been held (0 when fresh; 2**30 when never seen).
    t_arrival : float or None
        ``time.monotonic()`` when the newest sample of this frame arrived (report-to-output
        latency), None when unknown (no fresh sample, or a replay run faster than recorded).
    """

    seq: int
    t: float
    t_pub: float
    joints_version: int
    quat: NDArray[np.float64]
    cluster: int
    blend: tuple[tuple[int, float], ...] | None
    flags: tuple[str, ...]
    sensor_names: tuple[str, ...]
    accel_g: NDArray[np.float64]
    fresh: NDArray[np.bool_]
    connected: NDArray[np.bool_]
    available: NDArray[np.bool_]
    ticks_since_fresh: NDArray[np.int64]
    t_arrival: float | None = None

    @property
    def missing(self) -> tuple[str, ...]:
        """The sensors the model could not use, in ``sensor_names`` order."""
        return tuple(n for n, ok in zip(self.sensor_names, self.available, strict=True)
                     if not ok)


@dataclass(frozen=True)
class StatusFrame:
    """The controllers' health, about once a second (capture time ``t``), and what the
    processing stages report (``stages[kind]``, e.g. the mounting calibration's state)."""

    t: float
    controllers: tuple[ControllerStatus, ...]
    stages: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class OutputEnv:
    """What the daemon hands every output it builds, besides the output's own settings.

    ``config`` is the whole configuration the output was built with (e.g. ``[body]``; after a
    SIGHUP the reloaded one), ``realtime`` says
    whether ticks have a deadline (live, a paced replay) or wait for the outputs (``--fast``),
    ``zmq_context`` is the ZeroMQ context to use (tests: ``inproc://``; None: the global one).
    """

    config: Config | None = None
    realtime: bool = True
    zmq_context: Any = None


@runtime_checkable
class Output(Protocol):
    """A sink of the pose stream (the package docstring has the contract).

    An output class is built as ``cls(settings, env)`` where ``settings`` is what its
    ``parse_settings`` made of its config table; it also has a class attribute ``kind``
    (set by :func:`~wiimocapd.outputs.registry.register_output`).
    """

    kind: ClassVar[str]

    def open(self) -> None:
        """Bind or connect; a WiimocapError with one line saying what is wrong."""
        ...

    def send_skeleton(self, skeleton: Skeleton) -> None:
        """The joint tree the next poses refer to: at start and when a reload changes it."""
        ...

    def send_status(self, status: StatusFrame) -> None:
        """The controllers' health (about 1 Hz, before that tick's pose)."""
        ...

    def send_pose(self, frame: PoseFrame) -> None:
        """One tick's pose: must not block (a live tick has 16 ms for everything)."""
        ...

    def poll(self) -> None:
        """Once per tick before anything is sent: housekeeping; OutputFailed when dead."""
        ...

    def close(self) -> None:
        """Release everything (idempotent)."""
        ...
