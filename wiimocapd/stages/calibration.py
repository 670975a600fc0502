"""The mounting calibration stage: strap rotations applied to every frame before the model.

``process(frame)`` rotates each sensor's reading into its strap's nominal frame with the
calibration stored for its controller (by Bluetooth address, so it follows the remote into any
slot), watches the buttons in the frame (A+B held 2 s on any remote starts the guided sequence,
:mod:`wiimocapd.mounting.sequence`), feeds the raw readings to a running sequence, and swaps in
its result between two frames. A refused calibration changes nothing: the previous one keeps
applying. The stage does no I/O itself except through the optional
:class:`~wiimocapd.mounting.store.CalibrationStore` (the live daemon's state folder; replays have
none, so a replay never touches what the live daemon keeps). Times are the frames' capture
times, so a replayed recording calibrates exactly as the live daemon did.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog
from numpy.typing import NDArray

from ..capture.snapshot import SensorFrame
from .base import register_stage
from ..mounting.estimate import MountingResult
from ..mounting.poses import POSES, segment_of
from ..mounting.sequence import (
    TRIGGER_NAME,
    GuidedSequence,
    SequenceTiming,
    TriggerDetector,
    blink_on,
)
from ..mounting.store import (
    CalibrationStore,
    ControllerCalibration,
    StoredMounting,
    file_name,
    now_iso,
)

log = structlog.get_logger("wiimocapd.mounting")

#: How long a remote without a stored calibration blinks its slot LED after it connects (the
#: first-start prompt; the status topic says ``needed`` for as long as it lacks one).
PROMPT_S = 30.0
#: Pose flag while the guided sequence runs (the stream keeps flowing).
FLAG_CALIBRATING = "calibrating"


@dataclass(frozen=True)
class SlotInfo:
    """One controller slot as the stage needs it: its address and its sensors' frame
    positions (None: not in the frame)."""

    slot: int
    address: str
    remote: int | None
    nunchuk: int | None
    connected: bool = True

    def halves(self) -> list[tuple[str, int]]:
        return [(h, i) for h, i in (("remote", self.remote), ("nunchuk", self.nunchuk))
                if i is not None]


def slots_of_sensors(sensor_kinds: Sequence[str], sensor_slots: Sequence[int],
                     controllers: Sequence[Any]) -> list[SlotInfo]:
    """SlotInfo from each sensor's device kind (``"remote"``/``"nunchuk"``) and slot, and the
    controllers by slot (anything with ``slot``, ``address`` and ``connected``)."""
    out = []
    for c in controllers:
        halves: dict[str, int] = {}
        for i, (kind, slot) in enumerate(zip(sensor_kinds, sensor_slots, strict=True)):
            if slot == c.slot:
                halves.setdefault(kind, i)
        out.append(SlotInfo(c.slot, (c.address or "").upper(), halves.get("remote"),
                            halves.get("nunchuk"), bool(c.connected)))
    return out


def slots_of_links(links: Sequence[Any]) -> list[SlotInfo]:
    """SlotInfo of capture links (``ControllerLink``: slot, serial, sensors, connected)."""
    return [SlotInfo(lk.slot, (lk.serial or "").upper(), lk.sensors.get("remote"),
                     lk.sensors.get("nunchuk"), bool(lk.connected)) for lk in links]


class MountingCalibration:
    """Processing stage: mounting rotations per controller, and the guided sequence.

    Parameters
    ----------
    sensor_names : sequence of str
        Frame order of the sensors (the configured order).
    slots : callable
        Returns the current :class:`SlotInfo` of every controller (the links change on
        reconnects and on each pass of a looped replay).
    store : CalibrationStore, optional
        Where calibrations are loaded from at start and saved to after a successful sequence.
    prompt : bool
        Blink the slot LED of a remote without a stored calibration for :data:`PROMPT_S` after
        it connects (the daemon's first start), and show ``needed`` on status.
    on_event : callable, optional
        Called with a dict for each phase change and the result (the control socket's stream).
    """

    name = "mounting"

    def __init__(self, sensor_names: Sequence[str], slots: Callable[[], Sequence[SlotInfo]], *,
                 store: CalibrationStore | None = None, prompt: bool = False,
                 timing: SequenceTiming | None = None,
                 on_event: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.sensor_names = tuple(sensor_names)
        self.slots = slots
        self.store = store
        self.prompt = prompt
        self.timing = timing or SequenceTiming()
        self.listeners: list[Callable[[dict[str, Any]], None]] = [on_event] if on_event else []
        self.calibrations: dict[str, ControllerCalibration] = (
            store.load_all() if store is not None else {})
        self.sequence: GuidedSequence | None = None
        self.last_message: str | None = None
        self.last_result: str | None = None  # "ok" | "refused"
        #: capture time at which each successful sequence took effect
        self.calibrated_at: list[float] = []
        self.t = 0.0
        self._trigger = TriggerDetector()
        self._start_request = threading.Event()
        self._start_source = ""
        self._phase: tuple[str, int] | None = None
        self._first_seen: dict[str, float] = {}
        self._slots_now: list[SlotInfo] = []
        self._rot_key: tuple[Any, ...] | None = None
        self._rot: NDArray[np.float64] | None = None
        self._version = 0
        self._saving: threading.Thread | None = None
        if self.calibrations:
            log.info("calibrations_loaded", controllers=sorted(self.calibrations))

    # -- control (any thread) -------------------------------------------------------------------
    def request_start(self, source: str = "control") -> None:
        """Start the guided sequence at the next frame (unless one is running)."""
        self._start_source = source
        self._start_request.set()

    def reload(self, config: Any = None) -> None:
        """SIGHUP: re-read the stored calibrations (an edited or deleted file takes effect) and
        the sequence's timing (``[mounting]``; a running sequence keeps its own)."""
        mounting = getattr(config, "mounting", None)
        if mounting is not None:
            self.timing = SequenceTiming(mounting.prepare_s, mounting.hold_s)
        if self.store is not None:
            self.calibrations = self.store.load_all()
            self._version += 1

    # -- the tick ---------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        seq = self.sequence
        return seq is not None and not seq.finished

    def process(self, frame: SensorFrame) -> SensorFrame:
        self.t = frame.t
        slots = list(self.slots())
        self._slots_now = slots
        for s in slots:
            if s.connected and s.address and s.address not in self._first_seen:
                self._first_seen[s.address] = frame.t
        if self._start_request.is_set():
            self._start_request.clear()
            self._start(frame, slots, self._start_source)
        if frame.buttons is not None:
            for s in slots:
                if s.remote is None or not s.connected:
                    continue
                if self._trigger.update(s.slot, frame.t, int(frame.buttons[s.remote])):
                    self._start(frame, slots, f"buttons on slot {s.slot}")
        seq = self.sequence
        if seq is not None:
            if seq.feed(frame.t, frame.accel_g, frame.fresh & frame.connected):
                self._finish(seq, slots)
            self._announce(seq, frame.t)
        rot = self._rotations(slots)
        if rot is None:
            return frame
        return dataclasses.replace(frame, accel_g=np.einsum("nij,nj->ni", rot, frame.accel_g))

    def flags(self) -> list[str]:
        """Pose flags of the current frame."""
        return [FLAG_CALIBRATING] if self.running else []

    # -- sequence ---------------------------------------------------------------------------------
    def _start(self, frame: SensorFrame, slots: Sequence[SlotInfo], source: str) -> None:
        t = frame.t
        if self.running:
            log.info("calibration_already_running", source=source)
            return
        only = tuple(i for s in slots if s.connected for _, i in s.halves()
                     if segment_of(self.sensor_names[i]) is not None and frame.connected[i])
        self.sequence = GuidedSequence(t, self.sensor_names, only, POSES, self.timing)
        self._phase = None
        self._slots_at_start = [s for s in slots if s.connected]
        log.info("calibration_started", source=source, t=round(t, 3),
                 sensors=[self.sensor_names[i] for i in only])
        self._emit({"event": "started", "source": source, "t": round(t, 3),
                    "sensors": [self.sensor_names[i] for i in only],
                    "poses": [{"name": p.name, "instruction": p.instruction} for p in POSES],
                    "prepare_s": self.timing.prepare_s, "hold_s": self.timing.hold_s})

    def _finish(self, seq: GuidedSequence, slots: Sequence[SlotInfo]) -> None:
        if seq.error is not None:
            self.last_result = "refused"
            self.last_message = str(seq.error)
            log.warning("calibration_refused", problems=seq.error.problems)
            self._emit({"event": "refused", "message": self.last_message,
                        "problems": seq.error.problems})
            return
        assert seq.result is not None
        saved = self._apply_result(seq.result, self._slots_at_start)
        self.calibrated_at.append(self.t)
        self.last_result = "ok"
        quality = {n: m.quality() for n, m in seq.result.sensors.items()}
        self.last_message = f"calibrated {len(quality)} sensors"
        log.info("calibration_done", sensors=quality, saved=saved)
        self._emit({"event": "done", "sensors": quality, "saved": saved,
                    "skipped": seq.result.skipped})

    def _apply_result(self, result: MountingResult, slots: Sequence[SlotInfo]) -> list[str]:
        """Take the result for the controllers calibrated; their files are written by a
        thread (the tick thread does no file I/O); returns the paths being written."""
        saved: list[str] = []
        to_save: list[ControllerCalibration] = []
        for s in slots:
            if not s.address:
                continue
            halves = {}
            for half, i in s.halves():
                m = result.sensors.get(self.sensor_names[i])
                if m is not None:
                    halves[half] = StoredMounting(m.sensor, m.rotation, m.quality())
            if not halves:
                continue
            old = self.calibrations.get(s.address)
            merged = {**(old.halves if old else {}), **halves}
            cal = ControllerCalibration(s.address, now_iso() if self.store else "", merged)
            self.calibrations[s.address] = cal
            if self.store is not None:
                to_save.append(cal)
                saved.append(str(self.store.folder / file_name(cal.address)))
        self._version += 1
        if to_save and self.store is not None:
            store = self.store
            self._saving = threading.Thread(target=_save_all, args=(store, to_save),
                                            name="calibration-save", daemon=True)
            self._saving.start()
        return saved

    def wait_saved(self, timeout_s: float) -> None:
        """Wait for the files of the last calibration to be written."""
        if self._saving is not None:
            self._saving.join(timeout=timeout_s)

    def _announce(self, seq: GuidedSequence, t: float) -> None:
        name, k, left = seq.phase(t)
        if (name, k) == self._phase:
            return
        self._phase = (name, k)
        if name in ("prepare", "hold"):
            pose = seq.poses[k]
            self._emit({"event": name, "pose": pose.name, "instruction": pose.instruction,
                        "index": k + 1, "of": len(seq.poses), "seconds": round(left, 2)})

    def _emit(self, event: dict[str, Any]) -> None:
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a listener must never stop the stream
                log.exception("calibration_listener_failed")

    # -- rotations --------------------------------------------------------------------------------
    def _rotations(self, slots: Sequence[SlotInfo]) -> NDArray[np.float64] | None:
        key = (self._version, tuple((s.address, s.remote, s.nunchuk) for s in slots))
        if key == self._rot_key:
            return self._rot
        self._rot_key = key
        rot = np.tile(np.eye(3), (len(self.sensor_names), 1, 1))
        any_set = False
        for s in slots:
            cal = self.calibrations.get(s.address) if s.address else None
            if cal is None:
                continue
            for half, i in s.halves():
                m = cal.halves.get(half)
                if m is not None:
                    rot[i] = m.rotation
                    any_set = True
                    if m.sensor != self.sensor_names[i]:
                        log.warning("calibration_other_segment", address=s.address,
                                    calibrated_as=m.sensor, now=self.sensor_names[i],
                                    hint="recalibrate after moving a remote to another limb")
        self._rot = rot if any_set else None
        return self._rot

    def calibrated_sensors(self) -> list[str]:
        rot = self._rotations(self._slots_now)
        out = []
        for s in self._slots_now:
            cal = self.calibrations.get(s.address) if s.address else None
            for half, i in s.halves():
                if cal is not None and half in cal.halves and rot is not None:
                    out.append(self.sensor_names[i])
        return out

    # -- what users see -------------------------------------------------------------------------
    def indication(self, slot: int) -> tuple[int | None, bool]:
        """(LED mask or None for the slot's own, rumble) for a remote at the current time."""
        seq = self.sequence
        if seq is not None:
            ind = seq.indication(self.t)
            if ind.leds is not None or ind.rumble:
                return ind.leds, ind.rumble
        if self.prompt:
            s = next((s for s in self._slots_now if s.slot == slot), None)
            if s is not None and s.connected and s.address and \
                    s.address not in self.calibrations:
                since = self.t - self._first_seen.get(s.address, self.t)
                if since < PROMPT_S:
                    return (1 << slot) & 0xF if blink_on(since, 1.0) else 0, False
        return None, False

    def status(self) -> dict[str, Any]:
        """The ``mounting`` entry of the status topic."""
        seq = self.sequence
        out: dict[str, Any] = {"trigger": TRIGGER_NAME, "calibrated": self.calibrated_sensors()}
        if seq is not None:
            name, k, left = seq.phase(self.t)
            if name in ("prepare", "hold", "estimating"):
                pose = seq.poses[k]
                out.update(state=name, pose=pose.name, instruction=pose.instruction,
                           remaining_s=round(left, 2))
                return out
        needed = [self.sensor_names[i] for s in self._slots_now if s.connected
                  for _, i in s.halves() if segment_of(self.sensor_names[i]) is not None
                  and self.sensor_names[i] not in out["calibrated"]]
        if self.last_result == "refused" and seq is not None and \
                seq.phase(self.t)[2] > 0:
            out["state"] = "refused"
        else:
            out["state"] = "needed" if needed else "calibrated"
        out["needed"] = needed
        if self.last_message:
            out["message"] = self.last_message
            out["result"] = self.last_result
        return out


def _save_all(store: CalibrationStore, cals: Sequence[ControllerCalibration]) -> None:
    for cal in cals:
        try:
            store.save(cal)
        except OSError as err:  # kept in memory; the stream goes on
            log.error("calibration_save_failed", address=cal.address, error=str(err))


def calibrate_offline(frames: Sequence[SensorFrame], sensor_names: Sequence[str],
                      slots: Sequence[SlotInfo]) -> tuple[list[SensorFrame], MountingCalibration]:
    """Frames of a recording through the stage, as the live daemon ran it (no store: a replay
    starts uncalibrated and calibrates where the recording does)."""
    fixed = list(slots)
    stage = MountingCalibration(sensor_names, lambda: fixed)
    return [stage.process(f) for f in frames], stage


def recording_slots(serials: Sequence[str], slot_sensors: Callable[[int], tuple[int | None,
                                                                                  int | None]]
                    ) -> list[SlotInfo]:
    """SlotInfo of a replay whose device ``i`` is slot ``i`` (``replay_frames``)."""
    out = []
    for slot, serial in enumerate(serials):
        r, n = slot_sensors(slot)
        out.append(SlotInfo(slot, (serial or f"slot{slot}").upper(), r, n))
    return out


def _kinds(config: Any, context: Any) -> tuple[str, ...]:
    """Device kind of each of the stage's sensors: the configured layout's, else by capture
    position (a slot's Wii Remote comes before its Nunchuk)."""
    from ..errors import ConfigError

    try:
        return tuple(config.controllers.layout.kinds_of(context.sensor_names))
    except ConfigError:
        capture = list(context.capture_names)
        return tuple("remote" if capture.index(n) % 2 == 0 else "nunchuk"
                     for n in context.sensor_names)


@register_stage("calibration", order=10)
def build_mounting_stage(config: Any, context: Any) -> Any:
    """The stage the chain runs (:class:`~wiimocapd.mounting.service.MountingService`: live, it
    keeps the state folder, the prompt, the control socket and the guidance)."""
    from ..mounting.service import MountingContext, MountingService

    return MountingService(config, MountingContext(
        tuple(context.sensor_names), _kinds(config, context), tuple(context.slots),
        context.controllers, live=bool(context.live)))
