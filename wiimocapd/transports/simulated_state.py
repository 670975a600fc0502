"""The state the halves of the simulated Wii Remote share (set by its ``__init__``).

:class:`~wiimocapd.transports.simulated.SimulatedWiimote` is its protocol engine plus two
halves, :class:`~wiimocapd.transports.simulated_memory.SimulatedMemory` and
:class:`~wiimocapd.transports.simulated_reports.SimulatedDataReports`; this base declares what
each half reads of the others, so each module type-checks alone.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from wiimocapd.transports.impairments import LinkImpairments

#: ``accel_source(t) -> (wiimote_g, nunchuk_g or None)``: specific force in g, each in the
#: device's own axes, at device time ``t`` (seconds on the simulator's clock). Any 3-sequence or
#: array works; a Nunchuk that gets None reads 1 g along +z (lying flat, at rest).
AccelSource = Callable[[float], tuple[Any, Any]]


@dataclass
class ReadJob:
    """The one memory read being answered (the Wii Remote runs one at a time [DK])."""

    space: int  # F & 0x0C
    addr: int  # 24-bit address as sent (A2 A1 A0), advanced by 16 per chunk
    remaining: int
    next_t: float  # device time of the next 0x21


class SimulatedState:
    """Attributes and hooks of the simulated Wii Remote that its halves share."""

    accel_source: AccelSource
    link: LinkImpairments
    eeprom: bytearray
    extension_plugged: bool
    motionplus: bool
    ext_nack_rate: float
    read_latency_s: float
    read_chunk_s: float
    spike_rate: float
    noise_raw: float
    buttons: int
    button_source: Callable[[float], int] | None
    nunchuk_buttons: int
    stick_raw: tuple[int, int]
    mode: int
    continuous: bool
    _rng: random.Random
    _ext_stage: int
    _ext_regs: bytearray
    _mp_regs: bytearray
    _cam_regs: bytearray
    _read: ReadJob | None
    _last_payload: bytes | None
    _wm_zero: tuple[float, ...]
    _wm_scale: tuple[float, ...]
    _nc_zero: tuple[float, ...]
    _nc_scale: tuple[float, ...]

    if TYPE_CHECKING:  # defined by SimulatedWiimote or the other half
        @property
        def extension_initialised(self) -> bool: ...
        def _ext_answers(self, t: float) -> bool: ...
        def _schedule(self, t_dev: float, report: bytes) -> None: ...
        def _send(self, t_dev: float, report: bytes) -> None: ...
        def _buttons_bytes(self) -> tuple[int, int]: ...
        def _ack(self, rid: int, err: int) -> bytes: ...
        def _nunchuk_bytes(self, t_dev: float) -> bytes: ...
