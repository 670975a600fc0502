"""Outputs as sinks: the registry and ``[[output]]`` tables, and the daemon fanning one PoseFrame
per tick out to every output, an output that raises not stopping the others.

The daemon runs its real tick loop in a thread over simulated controllers on virtual time (as in
test_daemon_faults), with the ZeroMQ stream on ``inproc://`` and test outputs registered here.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq
from hypothesis import given, settings
from hypothesis import strategies as st
from daemon_support import run_simulated

from wiimocapd.config import Config, load_config, parse_config
from wiimocapd.daemon import Daemon, load_fitted_model
from wiimocapd.errors import ConfigError
from wiimocapd.outputs import (
    Output,
    OutputEnv,
    OutputFailed,
    PoseFrame,
    StatusFrame,
    make_output,
    output_kinds,
    register_output,
)
from wiimocapd.outputs.zmq import ZmqOutput, ZmqSettings

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class RecordSettings:
    fail: str = ""  # "send_pose": raise on every pose; "poll": report itself dead at seq 30
    label: str = ""


@register_output("test_record")
class RecordingOutput:
    """Keeps what it is sent; fails as its settings say."""

    kind = "test_record"
    instances: list[RecordingOutput] = []

    @staticmethod
    def parse_settings(table: dict[str, Any], problem: Any, where: str) -> RecordSettings:
        fail = table.get("fail", "")
        for key in table:
            if key not in ("fail", "label"):
                problem(key, "unknown key")
        if fail not in ("", "send_pose", "poll"):
            problem("fail", f"expected send_pose or poll, got {fail!r}")
            fail = ""
        return RecordSettings(fail, str(table.get("label", "")))

    def __init__(self, settings: RecordSettings, env: OutputEnv) -> None:
        self.settings = settings
        self.poses: list[PoseFrame] = []
        self.statuses: list[StatusFrame] = []
        self.skeletons: list[Any] = []
        self.opened = self.closed = False
        RecordingOutput.instances.append(self)

    def open(self) -> None:
        self.opened = True

    def send_skeleton(self, skeleton: Any) -> None:
        self.skeletons.append(skeleton)

    def send_status(self, status: StatusFrame) -> None:
        self.statuses.append(status)

    def send_pose(self, frame: PoseFrame) -> None:
        if self.settings.fail == "send_pose":
            raise RuntimeError("receiver went away")
        self.poses.append(frame)

    def poll(self) -> None:
        if self.settings.fail == "poll" and len(self.poses) >= 30:
            raise OutputFailed("socket gone")

    def close(self) -> None:
        self.closed = True


def run(config: Config, seconds: float = 2.0, **kw: Any
        ) -> tuple[list[tuple[str, dict]], list[dict], Daemon]:
    RecordingOutput.instances.clear()
    return run_simulated(config, seconds, **kw)


def config_with(*outputs: dict[str, Any], endpoint: str) -> Config:
    return parse_config({"publish": {"endpoints": [endpoint], "sndhwm": 100_000},
                         "output": list(outputs)})


def test_every_output_gets_the_same_pose_frames_as_the_zmq_stream() -> None:
    config = config_with({"kind": "test_record"}, {"kind": "test_record"},
                         endpoint="inproc://outputs-same")
    got, logs, d = run(config)
    poses = [b for t, b in got if t == "pose"]
    sensors = [b for t, b in got if t == "sensors"]
    assert [p["seq"] for p in poses] == list(range(120))
    a, b = RecordingOutput.instances
    assert a.opened and a.closed and b.closed
    assert [f.seq for f in a.poses] == [f.seq for f in b.poses] == list(range(120))
    for frame, pose, sens in zip(a.poses, poses, sensors, strict=True):
        assert frame.t == pose["t"] and frame.joints_version == pose["joints_version"]
        np.testing.assert_allclose(frame.quat, pose["quat"], atol=1e-6)
        assert list(frame.flags) == pose["flags"] and list(frame.missing) == pose["missing"]
        assert [bool(x) for x in frame.fresh] == pose["fresh"]
        np.testing.assert_allclose(frame.accel_g, sens["accel_g"], atol=1e-5)
        assert list(frame.sensor_names) == sens["names"]
        assert [int(k) for k in frame.ticks_since_fresh] == sens["ticks_since_fresh"]
    # the skeleton once at start; the status about once a second, before that tick's pose
    assert len(a.skeletons) == 1 and a.skeletons[0].names == d.fitted.skeleton.names
    assert [s.t for s in a.statuses] == [b_["t"] for t, b_ in got if t == "status"]
    assert len(a.statuses) == 2
    assert [e["event"] for e in logs].count("output_error") == 0


def test_an_output_that_raises_does_not_stop_the_others() -> None:
    config = config_with({"kind": "test_record", "fail": "send_pose"}, {"kind": "test_record"},
                         endpoint="inproc://outputs-raise")
    got, logs, d = run(config)
    assert [b["seq"] for t, b in got if t == "pose"] == list(range(120))
    broken, fine = RecordingOutput.instances
    assert not broken.poses and [f.seq for f in fine.poses] == list(range(120))
    errors = [e for e in logs if e["event"] == "output_error"]
    assert len(errors) == 1 and errors[0]["output"] == "output[0]"  # first, then every 600th
    assert "receiver went away" in errors[0]["error"]
    stopped = next(e for e in logs if e["event"] == "daemon_stopped")
    assert stopped["outputs"]["output[0]"]["errors"] == 120
    assert stopped["reason"] == "source_ended" and stopped["sent"] > 0


def test_an_output_that_reports_itself_dead_is_closed_and_the_stream_goes_on() -> None:
    config = config_with({"kind": "test_record", "fail": "poll"}, endpoint="inproc://outputs-dead")
    got, logs, _ = run(config)
    assert [b["seq"] for t, b in got if t == "pose"] == list(range(120))
    (dead,) = RecordingOutput.instances
    assert len(dead.poses) == 30 and dead.closed
    assert [e["output"] for e in logs if e["event"] == "output_failed"] == ["output[0]"]


def test_a_sighup_adds_rebuilds_and_removes_outputs_between_frames() -> None:
    old = config_with({"kind": "test_record", "label": "a"}, {"kind": "test_record"},
                      endpoint="inproc://outputs-reload")
    new = config_with({"kind": "test_record", "label": "b"}, {"kind": "test_record"},
                      {"kind": "test_record", "label": "added"}, endpoint="inproc://outputs-reload")
    names = old.controllers.sensor_names

    def hup(d: Any, f: Any) -> None:
        if abs(f.t - 1.0) < 1e-6:
            d.request_reload()
        elif f.t > 1.0 and d._reload_thread is not None:
            d._reload_thread.join(60)

    got, logs, d = run(old, on_frame=hup, reload=lambda: (new, load_fitted_model(new, None, names)))
    assert [b["seq"] for t, b in got if t == "pose"] == list(range(120))
    a, kept, b, added = RecordingOutput.instances
    assert (a.settings.label, b.settings.label, added.settings.label) == ("a", "b", "added")
    assert a.closed and b.opened and added.opened
    at = len(a.poses)
    assert [f.seq for f in a.poses + b.poses] == list(range(120)) and 0 < at < 120
    assert [f.seq for f in kept.poses] == list(range(120)), "an unchanged output is kept"
    assert [f.seq for f in added.poses] == list(range(at, 120))
    assert len(b.skeletons) == len(added.skeletons) == 1 and len(kept.skeletons) == 1
    assert [c.key for c in d.config.output_configs()] == ["publish", "output[0]", "output[1]",
                                                          "output[2]"]


def test_output_tables_are_checked_by_their_kind_naming_the_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "wiimocapd.toml"
    path.write_text('[[output]]\nkind = "zmq"\nendpoints = ["tcp://127.0.0.1:7001"]\n'
                    "sndhwm = 0\nendpoint = 1\n\n"
                    '[[output]]\nkind = "nope"\n\n'
                    "[[output]]\ntarget = 1\n\n"
                    '[[output]]\nkind = "test_record"\nfail = "often"\n')
    with pytest.raises(ConfigError) as err:
        load_config(str(path))
    text = str(err.value)
    assert text.startswith(f"{path}: 5 problem(s):")
    assert "output[0].endpoint: unknown key (did you mean 'endpoints'?)" in text
    assert "output[0].sndhwm: expected 1..1000000, got 0" in text
    assert "output[1].kind: unknown output kind 'nope' (known: " in text and "zmq" in text
    assert "output[2].kind: missing" in text
    assert "output[3].fail: expected send_pose or poll, got 'often'" in text


def test_publish_is_the_zmq_output_and_output_tables_add_to_it() -> None:
    c = parse_config({"publish": {"endpoints": ["tcp://127.0.0.1:7002"]},
                      "output": [{"kind": "zmq", "endpoints": ["ipc:///tmp/x.sock"]}]})
    assert isinstance(c.publish, ZmqSettings) and c.publish.endpoints == ("tcp://127.0.0.1:7002",)
    assert [(o.kind, o.key) for o in c.output_configs()] == [("zmq", "publish"),
                                                             ("zmq", "output[0]")]
    assert c.output_configs()[1].settings.endpoints == ("ipc:///tmp/x.sock",)
    # a flag adds an output to the file's ([[output]] tables as the "output" override)
    more = parse_config({"output": [{"kind": "test_record"}]},
                        {"output": [{"kind": "test_record", "fail": "poll"}]})
    assert [o.settings for o in more.output] == [RecordSettings(), RecordSettings("poll")]
    with pytest.raises(ConfigError, match=r"output: expected at most 16"):
        parse_config({"output": [{"kind": "test_record"}] * 17})


def test_the_registry_finds_a_kind_by_its_module() -> None:
    assert "zmq" in output_kinds() and "test_record" in output_kinds()
    out = make_output("zmq", ZmqSettings(endpoints=("inproc://registry",)),
                      OutputEnv(zmq_context=zmq.Context.instance()))
    assert isinstance(out, ZmqOutput) and isinstance(out, Output) and out.kind == "zmq"
    with pytest.raises(ConfigError, match=r"unknown output kind 'base'"):
        make_output("base", None)


@pytest.mark.parametrize("realtime, linger_ms", [(True, 0), (False, 10_000)])
def test_a_fast_replay_lingers_at_exit_so_a_slow_subscriber_gets_the_end(
        realtime: bool, linger_ms: int) -> None:
    """A ``--fast`` replay (not realtime) ends long before a subscriber starved of CPU has read
    it: its socket lingers (bounded) at close so the last poses still reach it; a live daemon
    drops them, since SIGTERM must end it within a second."""
    out = make_output("zmq", ZmqSettings(endpoints=("inproc://linger",)),
                      OutputEnv(zmq_context=zmq.Context.instance(), realtime=realtime))
    out.open()
    try:
        assert out._pub is not None
        assert out._pub._pub.socket.getsockopt(zmq.LINGER) == linger_ms
    finally:
        out.close()


def test_config_imports_no_output() -> None:
    """A new output is one module: config.py reaches outputs through the registry only."""
    code = ("import sys, wiimocapd.config; "
            "print(sorted(m for m in sys.modules if m.startswith('wiimocapd.outputs.') "
            "or m == 'zmq'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.strip()
    assert out == "['wiimocapd.outputs.base', 'wiimocapd.outputs.registry']"


toml_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True)
    | st.text(max_size=12) | st.sampled_from(["zmq", "test_record", "tcp://127.0.0.1:1", "nope"]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=3),
    max_leaves=8)
output_tables = st.dictionaries(
    st.sampled_from(["kind", "endpoints", "sndhwm", "allow_remote", "fail", "label",
                     "curve_secret_key_file", "max_subscribers", "x"]), toml_values, max_size=5)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.lists(output_tables, max_size=4), toml_values))
def test_any_output_section_is_a_config_or_one_config_error(section: Any) -> None:
    try:
        c = parse_config({"output": section})
    except ConfigError as err:
        assert str(err).startswith("configuration: ") and "output" in str(err)
    else:
        assert all(o.key == f"output[{i}]" for i, o in enumerate(c.output))
