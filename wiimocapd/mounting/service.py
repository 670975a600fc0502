"""The mounting calibration in the running daemon: the stage, its control socket, the LEDs.

The daemon calls :meth:`MountingService.process` on every frame before the model (and
:meth:`flags`, :meth:`status` for what it publishes). Live and simulated sources get the stored
calibrations (the state folder), the first-start prompt, the control socket and the guidance on
the remotes; a replay gets none of them: it starts uncalibrated and runs the calibrations its
recording holds, so it gives the poses the live daemon gave without touching the state folder.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from ..capture.snapshot import SensorFrame
from ..config import Config
from ..control import ControlServer, open_server
from ..errors import WiimocapError
from ..stages.calibration import MountingCalibration, SlotInfo, slots_of_sensors
from .sequence import TRIGGER_NAME, SequenceTiming
from .store import CalibrationStore

log = structlog.get_logger("wiimocapd.mounting")


def state_dir(config: Config) -> Path:
    """Where calibrations are kept: ``mounting.dir``, else ``$STATE_DIRECTORY/calibration``
    (systemd's StateDirectory), else ``/var/lib/wiimocapd/calibration`` when writable, else
    ``$XDG_STATE_HOME`` (``~/.local/state``) ``/wiimocapd/calibration``."""
    if config.mounting.dir:
        return Path(config.mounting.dir)
    if os.environ.get("STATE_DIRECTORY"):
        return Path(os.environ["STATE_DIRECTORY"].split(":")[0]) / "calibration"
    system = Path("/var/lib/wiimocapd")
    if system.is_dir() and os.access(system, os.W_OK):
        return system / "calibration"
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "wiimocapd" / "calibration"


@dataclass(frozen=True)
class MountingContext:
    """What the service is built for: the frames' sensor order, each sensor's device kind and
    controller slot,
    the controllers now (``slot``, ``address``, ``connected``), live or a replay."""

    sensor_names: tuple[str, ...]
    kinds: tuple[str, ...]
    slots: tuple[int, ...]
    controllers: Callable[[], Sequence[Any]]
    live: bool = False


class MountingService:
    """Mounting stage + control socket + guidance for one pipeline.

    Live (controllers, real or simulated): the stored calibrations, the first-start prompt, the
    control socket (opened at the first frame, so a rebuilt chain takes it over from the one it
    replaces) and the guidance (:meth:`indications`). A replay: none of them.
    """

    def __init__(self, config: Config, context: MountingContext) -> None:
        self.context = context
        self._slots_of: tuple[tuple[Any, ...] | None, list[SlotInfo]] = (None, [])
        self.live = context.live
        self.enabled = config.mounting.enabled
        store = CalibrationStore(state_dir(config)) if self.live and self.enabled else None
        self.stage = MountingCalibration(
            context.sensor_names, self.slots, store=store,
            prompt=self.live and config.mounting.prompt, on_event=self._on_event,
            timing=SequenceTiming(config.mounting.prepare_s, config.mounting.hold_s))
        self.control: ControlServer | None = None
        self._control_path = config.control.socket
        self._want_control = self.live and self.enabled and config.control.enabled
        if store is not None:
            log.info("mounting_calibration", folder=str(store.folder), trigger=TRIGGER_NAME,
                     calibrated=sorted(self.stage.calibrations))

    def slots(self) -> list[SlotInfo]:
        controllers = tuple(self.context.controllers())
        if controllers != self._slots_of[0]:  # the same controllers: the same slots (per tick)
            self._slots_of = (controllers, slots_of_sensors(self.context.kinds,
                                                            self.context.slots, controllers))
        return list(self._slots_of[1])

    def process(self, frame: SensorFrame) -> SensorFrame:
        if not self.enabled:
            return frame
        if self._want_control:
            self._want_control = False
            try:
                self.control = open_server(self._control_path, self._handle)
            except WiimocapError as err:  # streaming goes on without it
                log.error("control_socket_failed", error=str(err))
        if self.control is not None:
            self.control.poll()
        return self.stage.process(frame)

    def indications(self) -> dict[int, tuple[int | None, bool]]:
        """What each slot's remote should show now: (LED mask or None = its slot's, rumble);
        empty for a replay (nothing to show it on)."""
        if not self.live or not self.enabled:
            return {}
        return {s.slot: self.stage.indication(s.slot) for s in self.slots()}

    def flags(self) -> list[str]:
        return self.stage.flags() if self.enabled else []

    def status(self) -> dict[str, Any]:
        return self.stage.status() if self.enabled else {"state": "off"}

    def reload(self, config: Config) -> None:
        self.stage.reload(config)

    def close(self) -> None:
        self.stage.wait_saved(2.0)  # a calibration just done is on disk before we exit
        if self.control is not None:
            self.control.poll()  # flush what is queued
            self.control.close()
            self.control = None

    def _on_event(self, event: dict[str, Any]) -> None:
        if self.control is None:
            return
        self.control.broadcast(event)
        if event.get("event") in ("done", "refused"):
            self.control.finish_subscribers()

    def _handle(self, req: dict[str, Any]) -> tuple[dict[str, Any], bool]:
        cmd = req.get("cmd")
        if cmd == "status":
            return {"ok": True, "mounting": self.stage.status()}, False
        if cmd == "calibrate":
            if self.stage.running:
                return {"ok": False, "error": "a calibration is already running"}, False
            self.stage.request_start("control socket")
            return {"ok": True, "event": "accepted", "trigger": TRIGGER_NAME}, True
        return {"ok": False, "error": f"unknown command {str(cmd)[:40]!r} (status, calibrate)"}, \
            False
