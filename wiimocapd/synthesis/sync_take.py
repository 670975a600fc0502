"""Synchronise one real recording with its mocap take (the I/O half of ``synthesis.sync``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import structlog

from ..capture.pipeline import run_timeline
from ..capture.snapshot import SensorFrame, SnapshotBuffer
from ..capture.sources import REPLAY_MAX_GAP_S, wiimote_link
from ..errors import RecordingError, SyncError
from ..transports.recording import Recording, read_recording
from ..transports.replay import replay_transports
from ..layout import DEFAULT_LAYOUT, SensorLayout
from ..wiimote.identity import is_wii_remote
from .physics import sensor_track
from .sync import SyncResult, estimate_sync
from .takes import Take

RATE_HZ = 60.0


def replay_frames(recording: Recording, layout: SensorLayout = DEFAULT_LAYOUT
                  ) -> list[SensorFrame]:
    """All 60 Hz frames of a recording, replayed as fast as possible (device index = slot;
    devices that are not Wii Remotes keep their slot empty). RecordingError for a recording
    with nothing to replay."""
    recording.check_replayable()
    buffer = SnapshotBuffer.of_layout(layout)
    links = []
    for slot, (dev, tr) in enumerate(zip(recording.devices, replay_transports(recording),
                                         strict=True)):
        if not is_wii_remote(dev.info.product_id, dev.info.name):
            continue
        r_idx, n_idx = layout.slot_sensors(slot)
        links.append(wiimote_link(slot, buffer, r_idx, n_idx, transport=tr))
    if not links:
        raise RecordingError("no Wii Remote among the recorded devices", recording.path,
                             recording.devices[0].line if recording.devices else 0)
    with structlog.testing.capture_logs():
        return list(run_timeline(links, buffer, t_begin=0.0, max_gap_s=REPLAY_MAX_GAP_S))


def sync_recording(take: Take, hid_path: Path, layout: SensorLayout = DEFAULT_LAYOUT
                   ) -> tuple[SyncResult, list[SensorFrame]]:
    """Find the strikes in ``take`` and in the recording at ``hid_path`` and align them."""
    frames = replay_frames(read_recording(hid_path), layout)
    if not frames:
        raise SyncError(f"{hid_path}: the recording holds no data")
    names = list(take.skeleton.names)
    try:
        fl, fr = layout.index("forearm_l"), layout.index("forearm_r")
    except Exception as err:
        raise SyncError("synchronisation needs the forearm_l and forearm_r sensors") from err
    gp, gr = take.global_pose()
    track = sensor_track(take.times, gp, gr, names, take.skeleton.offsets, layout)
    virtual = track.specific_force_g(take.times)[:, [fl, fr]]
    measured = np.stack([f.accel_g[[fl, fr]] for f in frames])
    result = estimate_sync(measured, virtual, gp[:, names.index("Hand_L")],
                           gp[:, names.index("Hand_R")], RATE_HZ)
    # recording frame j is the tick at (j+1)/60 of recording time from its first event
    return result, frames
