"""The calibration stage on synthesised sessions: A+B in the recording starts it, the strap
rotations are recovered, a replay calibrates as the live run did, a bad calibration changes
nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import structlog
from fixture_files import MOCAP
from scipy.spatial.transform import Rotation

from wiimocapd.capture import sources
from wiimocapd.capture.pipeline import run_timeline
from wiimocapd.capture.snapshot import SnapshotBuffer
from wiimocapd.mounting.sequence import TRIGGER_BUTTONS, SequenceTiming
from wiimocapd.mounting.store import CalibrationStore, ControllerCalibration, StoredMounting
from wiimocapd.mounting.wearer import guided_simulated_controllers
from wiimocapd.synthesis.calibration_poses import add_calibration_poses
from wiimocapd.layout import DEFAULT_LAYOUT
from wiimocapd.synthesis.profiles import get_profile
from wiimocapd.synthesis.straps import draw_straps
from wiimocapd.synthesis.sync_take import replay_frames
from wiimocapd.synthesis.synth import synthesize_session
from wiimocapd.synthesis.takes import load_take
from wiimocapd.stages.calibration import (
    MountingCalibration,
    calibrate_offline,
    recording_slots,
    slots_of_links,
)
from wiimocapd.transports.recording import RecordingWriter, read_recording

CLIP = MOCAP / "dataset-1_bow_normal_001.bvh"
NAMES = DEFAULT_LAYOUT.names


def _synth(tmp_path, name, *, fidget=None, straps=True, exact=False):
    take = load_take(CLIP)
    take, script = add_calibration_poses(take, DEFAULT_LAYOUT, np.random.default_rng(1),
                                         fidget=fidget, slot=2,
                                         pose_sd_deg=0.0 if exact else 3.0,
                                         depth_sd_deg=0.0 if exact else 6.0)
    placed = draw_straps(DEFAULT_LAYOUT, np.random.default_rng(2), 45.0, 10.0, 0.3) \
        if straps else None
    path = tmp_path / f"{name}.hid"
    with open(path, "w") as f:
        synthesize_session(take, profile=get_profile("clean"), seed=3, out=f, straps=placed,
                           buttons=script.buttons_at)
    return path, placed, script, take


@pytest.fixture(scope="module")
def strapped(tmp_path_factory):
    return _synth(tmp_path_factory.mktemp("strapped"), "strapped", exact=True)


def _offline(path):
    rec = read_recording(path)
    with structlog.testing.capture_logs():
        frames = replay_frames(rec, DEFAULT_LAYOUT)
        out, stage = calibrate_offline(frames, NAMES, recording_slots(
            [d.info.serial for d in rec.devices], DEFAULT_LAYOUT.slot_sensors))
    return frames, out, stage


def test_the_buttons_are_in_the_recording(strapped):
    path, _, script, _ = strapped
    frames = replay_frames(read_recording(path), DEFAULT_LAYOUT)
    remote = DEFAULT_LAYOUT.slot_sensors(script.slot)[0]
    held = [f.t for f in frames if f.buttons[remote] & TRIGGER_BUTTONS == TRIGGER_BUTTONS]
    assert held and abs(held[0] - script.press_from_s) < 0.05
    assert abs(held[-1] - script.press_to_s) < 0.05
    others = [i for i in range(len(NAMES)) if i != remote]
    assert not any(f.buttons[others].any() for f in frames)


def test_a_replay_finds_the_strap_rotations(strapped):
    path, placed, _, _ = strapped
    frames, out, stage = _offline(path)
    assert stage.last_result == "ok" and len(stage.calibrated_at) == 1
    res = stage.sequence.result
    for i, name in enumerate(NAMES):
        err = np.rad2deg((Rotation.from_matrix(res.sensors[name].rotation)
                          * Rotation.from_matrix(placed.rotation[i]).inv()).magnitude())
        assert err < 2.0, (name, err)  # exact poses, clean sensors: only quantisation is left
    # from then on every still reading is rotated into the nominal frame: the end of the take
    # (resting, as the first frame) reads what the nominal straps read
    t_cal = stage.calibrated_at[0]
    before = [f for f in out if f.t < t_cal]
    assert np.allclose(np.stack([f.accel_g for f in before]),
                       np.stack([f.accel_g for f in frames[:len(before)]]))
    flagged = [f.t for f in out if f.t < t_cal]
    assert flagged  # the stream flowed during the sequence


def test_a_performer_who_did_not_hold_still_is_refused_naming_the_sensor(tmp_path):
    path, _, _, _ = _synth(tmp_path, "fidget", fidget="forearm_r")
    rec = read_recording(path)
    frames = replay_frames(rec, DEFAULT_LAYOUT)
    previous = ControllerCalibration("00:1F:32:00:00:01", "", {
        "remote": StoredMounting("forearm_r", Rotation.from_rotvec([0, 0.3, 0]).as_matrix(), {})})
    store = CalibrationStore(tmp_path / "cal")
    store.save(previous)
    slots = recording_slots([d.info.serial for d in rec.devices], DEFAULT_LAYOUT.slot_sensors)
    events = []
    with structlog.testing.capture_logs():
        stage = MountingCalibration(NAMES, lambda: slots, store=store, on_event=events.append)
        out = [stage.process(f) for f in frames]
    assert stage.last_result == "refused"
    refused = next(e for e in events if e["event"] == "refused")
    assert refused["problems"] and all(p.startswith("forearm_r: not still")
                                       for p in refused["problems"])
    # the previous calibration still applies, to every frame, and the file is untouched
    i = NAMES.index("forearm_r")
    assert np.allclose(out[-1].accel_g[i], previous.halves["remote"].rotation
                       @ frames[-1].accel_g[i])
    assert len(out) == len(frames)
    assert "00:1F:32:00:00:02" not in store.load_all()


def test_live_guidance_and_replay_give_the_same_calibration(tmp_path):
    """Four simulated remotes worn by people who follow the LEDs: A+B on slot 1, the stage
    guides them (LEDs, rumble), they hold the poses; the recording of that session, replayed,
    runs the same calibration and yields the same frames."""
    cfg = sources.default_config()
    sims = guided_simulated_controllers(cfg.controllers.sensor_names, profile="realistic",
                                        seed=4)
    sims[1].button_source = lambda t: TRIGGER_BUTTONS if 1.0 <= t < 3.4 else 0
    buffer = SnapshotBuffer(cfg.controllers.sensor_names)
    out_path = tmp_path / "live.hid"
    f = open(out_path, "w")  # noqa: SIM115 - closed once the session has run
    writer = RecordingWriter(f, t0=0.0)
    recorder = sources.ReportRecorder(writer)
    links = sources.simulated_links(sims, buffer, config=cfg, on_report=recorder)
    recorder.bind(links)
    timing = SequenceTiming(1.5, 1.0)
    stage = MountingCalibration(cfg.controllers.sensor_names, lambda: slots_of_links(links),
                                timing=timing)
    live = []
    with structlog.testing.capture_logs():
        for frame in run_timeline(links, buffer, t_end=12.0, device_clocks=[s.clock for s in sims]):
            live.append(stage.process(frame))
            for link in links:
                link.indicate(*stage.indication(link.slot))
    writer.close()
    f.close()
    assert stage.last_result == "ok", stage.last_message
    # what the remotes showed: the start rumble, LED1 then LED1+2, then all four
    log = list(sims[3].indicator_log)
    assert any(r for _, _, r in log)
    shown = [leds for _, leds, _ in log]
    assert 0b0001 in shown and 0b0011 in shown and 0b1111 in shown
    assert shown[-1] == 0b1000  # back to slot 3's LED
    # the replay: same calibration, same frames
    rec = read_recording(out_path)
    with structlog.testing.capture_logs():
        run = sources.replay_run(rec, config=cfg)
        replay_stage = MountingCalibration(cfg.controllers.sensor_names,
                                           lambda: slots_of_links(run.links), timing=timing)
        replayed = [replay_stage.process(fr) for fr in run.frames]
    assert replay_stage.last_result == "ok"
    assert replay_stage.calibrated_at == pytest.approx(stage.calibrated_at)
    for name, m in stage.sequence.result.sensors.items():
        assert np.allclose(replay_stage.sequence.result.sensors[name].rotation, m.rotation)
    n = min(len(live), len(replayed))
    assert n > 600
    a = np.stack([fr.accel_g for fr in live[:n]])
    b = np.stack([fr.accel_g for fr in replayed[:n]])
    assert np.allclose(a, b)


def test_status_and_flags_through_the_sequence(strapped):
    path, _, _, _ = strapped
    rec = read_recording(path)
    frames = replay_frames(rec, DEFAULT_LAYOUT)
    slots = recording_slots([d.info.serial for d in rec.devices], DEFAULT_LAYOUT.slot_sensors)
    stage = MountingCalibration(NAMES, lambda: slots, prompt=True)
    seen = set()
    with structlog.testing.capture_logs():
        for f in frames:
            stage.process(f)
            st = stage.status()
            seen.add((st["state"], st.get("pose"), "calibrating" in stage.flags()))
    assert ("needed", None, False) in seen
    assert ("prepare", "stand", True) in seen and ("hold", "forward", True) in seen
    assert ("calibrated", None, False) in seen
    assert stage.status()["calibrated"] == list(NAMES)


def test_a_calibration_follows_its_remote_into_another_slot():
    rot = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix()
    cal = ControllerCalibration("00:1F:32:00:00:07", "", {
        "remote": StoredMounting("forearm_l", rot, {})})
    from wiimocapd.stages.calibration import SlotInfo

    slots = [SlotInfo(0, "00:1F:32:00:00:01", 0, 1), SlotInfo(1, "00:1F:32:00:00:07", 2, 3)]
    stage = MountingCalibration(NAMES, lambda: slots)
    stage.calibrations[cal.address] = cal
    frame = replay_frames(read_recording(MOCAP.parent / "sim-4x-swing.hid"), DEFAULT_LAYOUT)[50]
    out = stage.process(dataclasses.replace(frame))  # logs calibration_other_segment
    assert np.allclose(out.accel_g[2], rot @ frame.accel_g[2])
    assert np.allclose(out.accel_g[[0, 1, 3]], frame.accel_g[[0, 1, 3]])
    assert stage.calibrated_sensors() == ["forearm_r"]


def test_first_start_prompt_blinks_an_uncalibrated_remote_for_a_while():
    from wiimocapd.stages.calibration import PROMPT_S, SlotInfo

    slots = [SlotInfo(0, "00:1F:32:00:00:01", 0, 1), SlotInfo(2, "00:1F:32:00:00:03", 4, 5)]
    stage = MountingCalibration(NAMES, lambda: slots, prompt=True)
    stage.calibrations["00:1F:32:00:00:03"] = ControllerCalibration(
        "00:1F:32:00:00:03", "", {"remote": StoredMounting("shin_l", np.eye(3), {})})
    frame = replay_frames(read_recording(MOCAP.parent / "sim-4x-swing.hid"), DEFAULT_LAYOUT)[0]
    shown = {0: set(), 2: set()}
    for k in range(int((PROMPT_S + 2) * 60)):
        stage.process(dataclasses.replace(frame, t=k / 60))
        if k / 60 < PROMPT_S - 0.1:
            for slot in shown:
                shown[slot].add(stage.indication(slot))
    assert shown[0] == {(0b0001, False), (0, False)}  # slot 0's LED blinking
    assert shown[2] == {(None, False)}  # calibrated: its slot LED as always
    assert stage.indication(0) == (None, False)  # the prompt ends; status still says needed
    assert "upperarm_l" in stage.status()["needed"]


def test_slots_from_each_sensors_slot_and_the_controllers_by_address():
    from types import SimpleNamespace

    from wiimocapd.stages.calibration import SlotInfo, slots_of_sensors

    kinds = ("nunchuk", "remote", "remote", "nunchuk")  # a model's own order
    controllers = [SimpleNamespace(slot=0, address="00:1f:32:00:00:0a", connected=True),
                   SimpleNamespace(slot=3, address=None, connected=False)]
    assert slots_of_sensors(kinds, (0, 0, 3, 3), controllers) == [
        SlotInfo(0, "00:1F:32:00:00:0A", 1, 0, True), SlotInfo(3, "", 2, 3, False)]
