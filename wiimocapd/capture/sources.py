"""One way to build the capture pipeline from each kind of source: recording, simulator, hidraw.

Every command (``capture``, ``record``, ``inspect``), the benchmark and the tests construct their
links here, so a replayed file, a simulated rig and the real controllers all go through the same
:class:`~wiimocapd.capture.link.ControllerLink` +
:class:`~wiimocapd.capture.snapshot.SnapshotBuffer` wiring, with the sensor order of the
configuration (``controllers.sensor_names``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import structlog

from ..config import Config, SlotConfig, parse_config
from ..errors import RecordingError, TransportError
from ..transports.link_profiles import link_profile
from ..transports.base import Clock, MonotonicClock, TimedReport, Transport, VirtualClock
from ..transports.recording import Recording, RecordingWriter, read_recording
from ..transports.replay import replay_transports
from ..transports.simulated import KERNEL_DRIVERS, AccelSource, SimulatedWiimote
from ..wiimote.identity import is_wii_remote, is_wii_remote_info
from ..wiimote.session import WiimoteSession
from .link import ControllerLink
from .pipeline import SlotSensors, run_timeline
from .snapshot import SensorFrame, SnapshotBuffer

log = structlog.get_logger("wiimocapd.capture")

ReportHook = Callable[[int, TimedReport], None]

#: A replay jumps over a stretch this long with no report from any controller (live, every
#: controller would be lost by then: the default ``capture.reconnect_after_s``). A replay's work
#: is then at most 120 frames per report, whatever its timestamps say.
REPLAY_MAX_GAP_S = 2.0


def default_config() -> Config:
    """Built-in defaults without reading /etc (replays and simulations need no system file)."""
    return parse_config({})


def resolve_sensor_names(config: Config | None, sensor_names: Sequence[str] | None
                         ) -> tuple[str, ...]:
    """Explicit names win, else the config's, else the default slot layout."""
    if sensor_names is not None:
        return tuple(sensor_names)
    return (config or default_config()).controllers.sensor_names


def slot_sensors(config: Config | None = None, sensor_names: Sequence[str] | None = None
                 ) -> list[SlotSensors]:
    """Frame positions of each configured slot's Wii Remote and Nunchuk (None if not in the
    frame)."""
    cfg = config or default_config()
    names = resolve_sensor_names(cfg, sensor_names)

    def pos(name: str) -> int | None:
        return names.index(name) if name in names else None

    return [SlotSensors(s.slot, pos(s.remote), pos(s.nunchuk)) for s in cfg.controllers.slots]


def wiimote_link(slot: int, buffer: SnapshotBuffer, remote: int | None, nunchuk: int | None,
                 **kwargs: Any) -> ControllerLink:
    """A link for one Wii Remote (+ Nunchuk), feeding frame positions ``remote``/``nunchuk``
    (None: that sensor is not in the frame). ``kwargs`` go to ControllerLink."""
    return ControllerLink(slot, buffer, sensors={"remote": remote, "nunchuk": nunchuk},
                          session_factory=WiimoteSession.for_device, **kwargs)


def session_kwargs(config: Config | None) -> dict[str, Any]:
    """WiimoteSession timings from ``[capture]``."""
    cap = (config or default_config()).capture
    return {"stale_after_s": cap.stale_after_ms / 1000.0,
            "reconnect_after_s": cap.reconnect_after_s}


# ------------------------------------------------------------------------------ recordings


def assign_slots(serials: Sequence[str], slots: Sequence[SlotConfig]) -> list[int | None]:
    """Slot of each recorded device: a slot whose ``address`` matches the device's serial (the
    ``# uniq:`` comment) takes it; the others fill the remaining slots, device index = slot
    where that slot is free. None: more devices than slots."""
    by_address = {s.address.upper(): s.slot for s in slots if s.address}
    out: list[int | None] = [by_address.get(serial.upper()) if serial else None
                             for serial in serials]
    taken = {s for s in out if s is not None}
    free = [s.slot for s in slots if s.slot not in taken and s.address is None]
    for i, slot in enumerate(out):
        if slot is None and free:
            pick = i if i in free else free[0]
            free.remove(pick)
            out[i] = pick
    return out


def links_for_recording(recording: Recording, buffer: SnapshotBuffer,
                        slot_map: Mapping[int, SlotSensors] | None = None, *,
                        config: Config | None = None, clock: Clock | None = None,
                        on_report: ReportHook | None = None) -> list[ControllerLink]:
    """One replay link per recorded device.

    ``slot_map`` maps a device index to its slot and frame positions; by default devices are
    placed by :func:`assign_slots` with the config's slots. Replays never reconnect: a gap in a
    recording is stale data, not a device to reopen (``reconnect_after_s`` = inf), so the reports
    after a recorded reconnect keep flowing into the same session.
    """
    cfg = config or default_config()
    transports = replay_transports(recording, clock)
    if slot_map is None:
        sensors = {s.slot: s for s in slot_sensors(cfg, buffer.sensor_names)}
        wii = [d for d in recording.devices if is_wii_remote(d.info.product_id, d.info.name)]
        for dev in recording.devices:
            if dev not in wii:
                log.warning("device_ignored", device=dev.index, reason="not a Wii Remote",
                            product_id=f"{dev.info.product_id:04x}", name=dev.info.name,
                            where=f"{recording.path}:{dev.line}")
        serials = [d.info.serial for d in wii]
        slot_map = {}
        for dev, slot in zip(wii, assign_slots(serials, cfg.controllers.slots), strict=True):
            if slot is None:
                log.warning("device_ignored", device=dev.index, reason="more devices than slots")
            else:
                slot_map[dev.index] = sensors[slot]
    kwargs = {**session_kwargs(cfg), "reconnect_after_s": math.inf}
    if not any(slot_map.get(d.index) is not None for d in recording.devices):
        raise RecordingError("no Wii Remote among the recorded devices (" + ", ".join(
            f"{d.info.vendor_id:04x}:{d.info.product_id:04x} {d.info.name!r}"
            for d in recording.devices) + ")", recording.path,
            recording.devices[0].line if recording.devices else 0)
    links = []
    for dev, transport in zip(recording.devices, transports, strict=True):
        ss = slot_map.get(dev.index)
        if ss is None:
            continue
        links.append(wiimote_link(ss.slot, buffer, ss.remote, ss.nunchuk, transport=transport,
                                  on_report=on_report, session_kwargs=kwargs))
    return links


@dataclass
class CaptureRun:
    """A built pipeline: its links (for stats), the buffer and the frame iterator."""

    links: list[ControllerLink]
    buffer: SnapshotBuffer
    frames: Iterator[SensorFrame]
    recording: Recording | None = None
    sims: list[SimulatedWiimote] = field(default_factory=list)


def replay_run(source: str | Path | Recording, *, fast: bool = True,
               sensor_names: Sequence[str] | None = None, config: Config | None = None,
               speed: float = 1.0, pace: Clock | None = None) -> CaptureRun:
    """Build the replay pipeline of a recording (see :func:`capture_recording`)."""
    recording = source if isinstance(source, Recording) else read_recording(source)
    recording.check_replayable()
    cfg = config or default_config()
    buffer = (SnapshotBuffer.of_layout(cfg.controllers.layout) if sensor_names is None
              else SnapshotBuffer(tuple(sensor_names)))
    links = links_for_recording(recording, buffer, config=cfg)
    if not fast and pace is None:
        pace = MonotonicClock()
    frames = run_timeline(links, buffer, rate_hz=cfg.capture.rate_hz,
                          pace=None if fast else pace, speed=speed, max_gap_s=REPLAY_MAX_GAP_S)
    return CaptureRun(links, buffer, frames, recording)


def capture_recording(source: str | Path | Recording, *, fast: bool = True,
                      sensor_names: Sequence[str] | None = None, config: Config | None = None,
                      speed: float = 1.0) -> Iterator[SensorFrame]:
    """60 Hz frames of a recording, through the same sessions and buffer as live capture.

    Ticks are on recording time from 0 (the writer's ``t0``); with ``fast=False`` they are paced
    on the monotonic clock at ``speed`` times real time.
    """
    return replay_run(source, fast=fast, sensor_names=sensor_names, config=config,
                      speed=speed).frames


# ------------------------------------------------------------------------------ simulator


def arm_swing_source(slot: int, period_s: float = 2.4, amplitude_rad: float = 0.8
                     ) -> AccelSource:
    """Slow pendulum swings: each slot at its own phase and period, Nunchuk (upper arm / thigh)
    swinging less than the Wii Remote below it. Specific force in g, device axes, plus the small
    centripetal term of a 0.3 m lever, so the signal is smooth, bounded and never constant."""
    period = period_s * (1.0 + 0.13 * slot)
    phase = 0.9 * slot
    w = 2.0 * math.pi / period
    lever_g = 0.3 / 9.80665

    def source(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        out = []
        for amp in (amplitude_rad, 0.5 * amplitude_rad):
            theta = amp * math.sin(w * t + phase)
            omega = amp * w * math.cos(w * t + phase)
            centripetal = lever_g * omega * omega
            out.append((math.sin(theta), 0.05 * math.sin(3 * w * t),
                        math.cos(theta) + centripetal))
        return out[0], out[1]

    return source


def simulated_controllers(n: int = 4, accel_source_factory: Callable[[int], AccelSource] | None
                          = None, *, clock: Clock | None = None, profile: str = "realistic",
                          seed: int = 0, nunchuk: bool | Sequence[bool] = True,
                          kernel: str | None = None, **overrides: Any) -> list[SimulatedWiimote]:
    """``n`` simulated Wii Remotes (index = slot), each with its own seed.

    Without ``clock`` every controller gets its own VirtualClock (pass ``[s.clock for s in sims]``
    as ``device_clocks`` to :func:`run_timeline`); pass ``MonotonicClock()`` for real time.
    ``kernel="hid-wiimote"`` binds the simulated kernel driver to every remote (its own requests
    and mode changes beside ours; see :mod:`wiimocapd.transports.hid_wiimote`). ``overrides``
    replace single SimulatedWiimote keyword arguments of the profile.
    """
    link = link_profile(profile)
    if kernel not in (None, *KERNEL_DRIVERS):
        raise ValueError(f"unknown kernel driver {kernel!r}; known: {', '.join(KERNEL_DRIVERS)}")
    factory = accel_source_factory or arm_swing_source
    plugged = [nunchuk] * n if isinstance(nunchuk, bool) else list(nunchuk)
    sims = []
    for i in range(n):
        kwargs: dict[str, Any] = {**link, **overrides}
        if kernel not in (None, "none"):
            kwargs["kernel"] = kernel
        sims.append(SimulatedWiimote(factory(i), clock=clock if clock is not None
                                     else VirtualClock(), index=i, nunchuk=plugged[i],
                                     random_state=seed * 1000 + i, **kwargs))
    return sims


def sim_opener(sim: SimulatedWiimote) -> Callable[[], SimulatedWiimote]:
    """Reconnect path of a simulated controller: the same device, reopened once it is back."""
    return sim.open


def simulated_links(sims: Sequence[SimulatedWiimote], buffer: SnapshotBuffer, *,
                    config: Config | None = None, on_report: ReportHook | None = None
                    ) -> list[ControllerLink]:
    """One link per simulated controller, slot = index, reconnecting to the same simulator."""
    cfg = config or default_config()
    sensors = {s.slot: s for s in slot_sensors(cfg, buffer.sensor_names)}
    links = []
    for slot, sim in enumerate(sims):
        ss = sensors.get(slot, SlotSensors(slot, None, None))
        links.append(wiimote_link(slot, buffer, ss.remote, ss.nunchuk, transport=sim,
                                  opener=sim_opener(sim), on_report=on_report,
                                  session_kwargs=session_kwargs(cfg)))
    return links


def simulated_run(seconds: float | None, *, n: int = 4, config: Config | None = None,
                  profile: str = "realistic", seed: int = 0, kernel: str | None = None,
                  on_report: ReportHook | None = None, **overrides: Any) -> CaptureRun:
    """A virtual-time rig: ``n`` simulators through :func:`run_timeline`, instantly and
    deterministically (``capture --simulate --fast``, fixtures, tests)."""
    cfg = config or default_config()
    buffer = SnapshotBuffer.of_layout(cfg.controllers.layout)
    sims = simulated_controllers(n, profile=profile, seed=seed, kernel=kernel, **overrides)
    links = simulated_links(sims, buffer, config=cfg, on_report=on_report)
    frames = run_timeline(links, buffer, rate_hz=cfg.capture.rate_hz, t_end=seconds,
                          device_clocks=[s.clock for s in sims],
                          scan_interval_s=cfg.capture.scan_interval_s)
    return CaptureRun(links, buffer, frames, sims=sims)


# ------------------------------------------------------------------------------ live


def live_links(config: Config, buffer: SnapshotBuffer, *, scanner: Any = None,
               on_report: ReportHook | None = None) -> list[ControllerLink]:
    """One link per configured slot, opened (and reopened) by a HidrawScanner that follows the
    slot's Bluetooth address, or takes the next unclaimed remote when none is configured."""
    if scanner is None:
        from ..transports.hidraw import HidrawScanner  # imports hidapi only for live capture

        scanner = HidrawScanner(match=is_wii_remote_info)
    sensors = {s.slot: s for s in slot_sensors(config, buffer.sensor_names)}
    links = []
    for slot in config.controllers.slots:
        ss = sensors[slot.slot]
        links.append(wiimote_link(slot.slot, buffer, ss.remote, ss.nunchuk,
                                  opener=scanner.opener(slot.slot, slot.address),
                                  on_report=on_report, session_kwargs=session_kwargs(config)))
    return links


def open_now(links: Sequence[ControllerLink]) -> int:
    """Try every link's opener once (before the bring-up); returns how many opened."""
    n = 0
    for link in links:
        if link.transport is None and link.opener is not None:
            try:
                link.transport = link.opener()
                n += 1
            except TransportError:
                pass
    return n


# ------------------------------------------------------------------------------ recording


class ReportRecorder:
    """The ``on_report`` hook that writes every input report to a :class:`RecordingWriter`.

    Thread-safe (one reader thread per controller calls it). A controller becomes one ``D:``
    device on its first report, keyed by its serial so a reconnect continues the same device.
    """

    def __init__(self, writer: RecordingWriter, links: Sequence[ControllerLink] = ()) -> None:
        self.writer = writer
        self.links: dict[int, ControllerLink] = {link.slot: link for link in links}
        self.devices: dict[str, int] = {}
        self.n_events = 0
        self._lock = threading.Lock()

    def bind(self, links: Sequence[ControllerLink]) -> None:
        """Tell the recorder which link a slot is, and declare the devices already open in slot
        order, so that a replay without configured addresses puts them back in the same slots
        (device index = slot when every controller was there from the start)."""
        self.links.update({link.slot: link for link in links})
        with self._lock:
            for link in sorted(links, key=lambda lk: lk.slot):
                if link.transport is not None:
                    self._device_of(link, link.transport)

    def _device_of(self, link: ControllerLink, transport: Transport) -> int:
        key = transport.info.serial or link.serial or f"slot{link.slot}"
        index = self.devices.get(key)
        if index is None:
            index = self.writer.add_device(transport.info)
            self.devices[key] = index
        return index

    def __call__(self, slot: int, report: TimedReport) -> None:
        link = self.links.get(slot)
        transport = link.transport if link is not None else None
        if link is None or transport is None:
            return
        with self._lock:
            self.writer.write_event(self._device_of(link, transport), report.t, report.data)
            self.n_events += 1


def write_simulated_recording(out: TextIO, seconds: float, *, n: int = 4,
                              profile: str = "realistic", seed: int = 0,
                              kernel: str | None = None, description: str = "",
                              created: datetime | None = None, **overrides: Any) -> CaptureRun:
    """Record a virtual-time simulated session to ``out`` (fixtures, ``record --simulate
    --fast``); returns the run, already exhausted, for its stats."""
    writer = RecordingWriter(out, t0=0.0, description=description, created=created)
    recorder = ReportRecorder(writer)
    run = simulated_run(seconds, n=n, profile=profile, seed=seed, kernel=kernel,
                        on_report=recorder, **overrides)
    recorder.bind(run.links)
    for _ in run.frames:
        pass
    writer.close()
    return run


def frames_array(frames: Sequence[SensorFrame]) -> np.ndarray:
    """Stack frames' accel_g into shape (n_frames, n_sensors, 3) (tests, benchmarks)."""
    return np.stack([f.accel_g for f in frames]) if frames else np.zeros((0, 0, 3))
