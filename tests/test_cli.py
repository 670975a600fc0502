"""The console script: help, capture/inspect/record on the fixture and simulators, errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from wiimocapd.cli import COMMANDS, build_parser, main
from wiimocapd.transports.recording import read_recording

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "fixtures" / "sim-4x-swing.hid"
OURS = ("capture", "record", "inspect")


def test_help_and_each_subcommand_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in OURS)
    available = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert set(OURS) <= set(available) and set(available) <= set(COMMANDS)
    for name in available:
        with pytest.raises(SystemExit) as info:
            main([name, "--help"])
        assert info.value.code == 0, name
        assert "usage:" in capsys.readouterr().out


def test_capture_replay_fast_jsonl_one_object_per_tick(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["capture", "--replay", str(FIXTURE), "--fast", "--jsonl"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert 11.9 * 60 <= len(lines) <= 12 * 60
    frames = [json.loads(line) for line in lines]
    for k, f in enumerate(frames[:50], start=1):
        assert f["t"] == pytest.approx(k / 60, abs=1e-6)
    last = frames[-1]
    assert {"t", "accel_g", "fresh", "ticks_since_fresh", "connected"} <= set(last)
    assert len(last["accel_g"]) == 8 and all(len(v) == 3 for v in last["accel_g"])
    assert all(isinstance(x, float) for v in last["accel_g"] for x in v)
    assert len(last["fresh"]) == 8 and all(isinstance(x, bool) for x in last["fresh"])
    assert all(last["connected"])
    assert sum(f["fresh"][0] for f in frames[60:]) / len(frames[60:]) > 0.9


def test_capture_seconds_and_human_lines(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["capture", "--replay", str(FIXTURE), "--fast", "--seconds", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 10 and lines[0].startswith("t=") and "forearm_l" in lines[0]


def test_capture_simulate_fast(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["capture", "--simulate", "--fast", "--seconds", "2", "--jsonl"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 120


def _check_inspect(report: dict) -> None:
    assert report["n_devices"] == 4
    for d in report["devices"]:
        assert (d["vendor_id"], d["product_id"], d["bus"]) == ("057e", "0306", 5)
        assert d["address"] == f"00:1F:32:00:00:0{d['index']}"
        remote, nunchuk = d["calibration"]["remote"], d["calibration"]["nunchuk"]
        assert remote["zero"] == [531, 520, 536] and remote["one_g"] == [636, 628, 638]
        assert remote["block"] == "0x16" and remote["checksum_ok"]
        assert nunchuk["zero"] == [514, 509, 517] and nunchuk["one_g"] == [718, 713, 721]
        assert nunchuk["checksum_ok"] and d["extension"] == "nunchuk" and d["mode"] == "0x35"
        assert 95 <= d["data_rate_hz"] <= 101  # 100 Hz minus 2 % loss
        assert {"0x20", "0x21", "0x22", "0x35"} <= set(d["reports_by_id"])
        assert 10 < d["longest_gap_ms"] < 200
        acc = d["accel_g"]["remote"]
        assert acc["n"] > 1000 and 0.3 < acc["std"][0] < 0.8  # the arm swings
        assert all(v == 0 for k, v in d["unusable"].items() if k != "unmatched")


def test_inspect_json_and_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(FIXTURE), "--json"]) == 0
    _check_inspect(json.loads(capsys.readouterr().out))
    assert main(["inspect", str(FIXTURE)]) == 0
    text = capsys.readouterr().out
    assert text.count("device ") >= 4 and "zero  531  520  536" in text
    assert "block 0x16, checksum ok" in text and "block 0xA40020" in text


def test_malformed_recording_is_one_line_with_file_and_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.hid"
    good = FIXTURE.read_text().splitlines()[:40]
    bad.write_text("\n".join(good + ["E: 000099.000000 3 35 zz 00"]) + "\n")
    for argv in (["inspect", str(bad)], ["capture", "--replay", str(bad), "--fast", "--jsonl"]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert f"{bad}:41:" in err and "Traceback" not in err
        assert len([ln for ln in err.splitlines() if "error" in ln]) == 1


def test_record_simulate_writes_handshake_and_stream(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rec.hid"
    assert main(["record", "--simulate", "--seconds", "1", "--out", str(out)]) == 0
    rec = read_recording(out)
    assert len(rec.devices) == 4
    ids = {e.data[0] for e in rec.events}
    assert {0x20, 0x21, 0x22, 0x35} <= ids
    n35 = sum(e.data[0] == 0x35 for e in rec.events)
    assert 4 * 50 < n35 < 4 * 110  # ~1 s at ~100 Hz per controller, after the bring-up
    assert "recording" in capsys.readouterr().err


def test_record_simulate_fast_equals_fixture_recipe(tmp_path: Path) -> None:
    out = tmp_path / "fast.hid"
    assert main(["record", "--simulate", "--fast", "--seconds", "2", "--out", str(out)]) == 0
    rec = read_recording(out)
    assert rec.events[0].data[0] == 0x20 and max(e.t for e in rec.events) <= 2.0


def test_subprocess_capture_into_head_exits_cleanly() -> None:
    cmd = (f"{sys.executable} -m wiimocapd --log-level warning capture --replay "
           f"'{FIXTURE}' --fast --jsonl | head -3")
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert len(proc.stdout.splitlines()) == 3 and json.loads(proc.stdout.splitlines()[0])["t"]
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
