"""Synthesise a 4-controller Wii Remote session from a mocap take.

Each controller is a :class:`~wiimocapd.transports.simulated.SimulatedWiimote` on its own virtual
clock, fed by the take's virtual sensors through the profile's error model, and driven by the
real capture links (so the handshake, calibration reads and decoding are the live code). Every
input report is recorded with its arrival time, and the 60 Hz frames come out of the same
snapshot buffer the daemon uses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TextIO

import numpy as np
import structlog
from numpy.typing import NDArray

from ..capture.sources import wiimote_link
from ..capture.pipeline import run_timeline
from ..capture.snapshot import SensorFrame, SnapshotBuffer
from ..transports.base import TimedReport, VirtualClock
from ..transports.recording import RecordingWriter
from ..transports.simulated import SimulatedWiimote
from ..layout import DEFAULT_LAYOUT, SensorLayout
from .physics import SensorTrack, sensor_track
from .profiles import ErrorProfile, SensorErrors, corrupt, draw_sensor_errors
from .straps import StrapPlacement
from .takes import Take

GRID_HZ = 1000.0  # specific force is tabulated at 1 kHz and interpolated at report times
LEAD_S = 0.2  # recording time after the take ends


@dataclass
class SynthResult:
    """What one synthesised session produced.

    Attributes
    ----------
    frames : list of SensorFrame
        The 60 Hz capture frames, recording time from 0 (ticks at k/60).
    offset_s : float
        Recording time minus mocap time of any event.
    f_true_g : ndarray of shape (n_take_frames, n_sensors, 3)
        Noise-free specific force at the take's frame times (what an ideal sensor reads).
    """

    frames: list[SensorFrame]
    offset_s: float
    f_true_g: NDArray[np.float64]
    n_reports: int = 0
    track: SensorTrack | None = None
    meta: dict[str, object] = field(default_factory=dict)

    def arrays(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Frame times (n,), accelerations (n, n_sensors, 3), freshness (n, n_sensors)."""
        t = np.array([f.t for f in self.frames])
        n = self.f_true_g.shape[1]  # the layout's sensors
        a = np.stack([f.accel_g for f in self.frames]) if self.frames else np.zeros((0, n, 3))
        fr = np.stack([f.fresh for f in self.frames]) if self.frames else np.zeros((0, n), bool)
        return t, a, fr


AccelSource = Callable[[float], tuple[NDArray[np.float64], NDArray[np.float64] | None]]



def _accel_sources(f_grid: NDArray[np.float64], t0_grid: float, layout: SensorLayout,
                   profile: ErrorProfile, errs: SensorErrors, rng: np.random.Generator,
                   offset_s: float) -> list[AccelSource]:
    """One acceleration source per controller slot: (remote, nunchuk) in g at device time t."""
    n_grid = f_grid.shape[0]
    sources: list[AccelSource] = []
    for slot in layout.slots():
        ir, inn = layout.slot_sensors(slot)

        def source(t: float, ir: int | None = ir, inn: int | None = inn
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
            x = (t - offset_s - t0_grid) * GRID_HZ
            k = int(np.clip(np.floor(x), 0, n_grid - 2))
            frac = float(np.clip(x - k, 0.0, 1.0))
            f = f_grid[k] * (1 - frac) + f_grid[k + 1] * frac
            noisy = corrupt(f[None], errs, profile.noise_sd_g, rng)[0]
            remote = noisy[ir] if ir is not None else np.array([0.0, 0.0, 1.0])
            nunchuk = noisy[inn] if inn is not None else None
            return remote, nunchuk

        sources.append(source)
    return sources


def synthesize_session(take: Take, *, layout: SensorLayout = DEFAULT_LAYOUT,
                       profile: ErrorProfile, seed: int = 0, offset_s: float = 0.0,
                       out: TextIO | None = None, comments: tuple[str, ...] = (),
                       straps: StrapPlacement | None = None,
                       buttons: Callable[[int, float], int] | None = None) -> SynthResult:
    """Run four simulated controllers wearing ``layout`` through ``take``.

    Parameters
    ----------
    offset_s : float
        Shift of the recording against the mocap: an event at mocap time tau is at recording
        time tau + offset_s (the pose before the take's first frame is held).
    out : text file, optional
        Where to write the hid-recorder file (every input report, handshake included).
    straps : StrapPlacement, optional
        Straps off their nominal place (on top of the profile's mounting error).
    buttons : callable, optional
        ``buttons(slot, mocap_time)``: the ``BB BB`` word that slot's remote has pressed.
    """
    rng = np.random.default_rng(seed)
    names = list(take.skeleton.names)
    gp, gr = take.global_pose()
    kinds = [s.kind for s in layout.sensors]
    errs = draw_sensor_errors(profile, kinds, np.random.default_rng([seed, 1]))
    mount = None if profile.mount_error_deg == 0 else errs.mount
    worn = layout
    if straps is not None:
        mount = straps.rotation if mount is None else straps.rotation @ mount
        worn = replace(layout, sensors=tuple(replace(s, fraction=float(f)) for s, f in
                                             zip(layout.sensors, straps.fraction, strict=True)))
    track = sensor_track(take.times, gp, gr, names, take.skeleton.offsets, worn,
                         mount_error=mount)
    t0_grid = -1.0
    t_grid = np.arange(t0_grid, take.times[-1] + 1.0, 1.0 / GRID_HZ)
    f_grid = track.specific_force_g(t_grid)
    true_track = sensor_track(take.times, gp, gr, names, take.skeleton.offsets, layout)
    f_true = true_track.specific_force_g(take.times)
    sources = _accel_sources(f_grid, t0_grid, layout, profile, errs, rng, offset_s)
    buffer = SnapshotBuffer.of_layout(layout)
    writer = (RecordingWriter(out, t0=0.0, created=False,
                               description=f"synthesised from {take.name}")
              if out else None)
    for c in comments:
        if writer is not None:
            writer.comment(c)
    clocks, links = [], []
    n_reports = [0]

    def on_report(slot: int, r: TimedReport) -> None:
        n_reports[0] += 1
        if writer is not None:
            writer.write_event(slot, r.t, r.data)

    for k, slot in enumerate(layout.slots()):
        clock = VirtualClock()
        r_idx, n_idx = layout.slot_sensors(slot)
        press = None if buttons is None else (
            lambda t, slot=slot: buttons(slot, t - offset_s))
        sim = SimulatedWiimote(
            sources[k], clock=clock, index=slot, nunchuk=n_idx is not None,
            random_state=int(rng.integers(1 << 31)), button_source=press,
            **profile.simulator_kwargs())
        if writer is not None:
            writer.add_device(sim.info)
        links.append(wiimote_link(slot, buffer, r_idx, n_idx, transport=sim,
                                  on_report=on_report))
        clocks.append(clock)
    t_end = take.times[-1] + offset_s + LEAD_S
    with structlog.testing.capture_logs():  # per-device bring-up logs are noise here
        frames = list(run_timeline(links, buffer, t_end=t_end, device_clocks=clocks))
    if writer is not None:
        writer.close()
    return SynthResult(
        frames,
        offset_s,
        f_true,
        n_reports[0],
        track,
        {"take": take.name, "profile": profile.name, "seed": seed, "offset_s": offset_s},
    )


def frames_for_take(result: SynthResult, n_take_frames: int, rate_hz: float = 60.0
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pair take frames with recording frames: (take indices, recording frame indices).

    Take frame i (mocap time i/rate) pairs with the recording tick nearest to i/rate + offset.
    Frames without a recording tick (outside the recording) are left out.
    """
    t, _, _ = result.arrays()
    ticks = np.rint((np.arange(n_take_frames) / rate_hz + result.offset_s) * rate_hz).astype(int)
    # recording frame j has tick time (j+1)/rate
    rec = ticks - 1
    ok = (rec >= 0) & (rec < len(t))
    return np.nonzero(ok)[0], rec[ok]
