"""The vmc, vrchat and viewer outputs as the daemon builds them: [[output]] tables, the
registry, typed frames."""

from __future__ import annotations

import http.client
import json
import socket
import time
from typing import Any

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle

from wiimocapd.config import parse_config
from wiimocapd.errors import ConfigError
from wiimocapd.outputs import OutputEnv, PoseFrame, make_output, output_kinds


def _frame(model: Any, seq: int = 0) -> PoseFrame:
    n = len(model.joint_names)
    return PoseFrame(seq=seq, t=seq / 60, t_pub=time.time(), joints_version=0,
                     quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), cluster=-1, blend=None,
                     flags=(), sensor_names=tuple(model.sensor_names),
                     accel_g=np.zeros((8, 3)), fresh=np.ones(8, bool),
                     connected=np.ones(8, bool), available=np.ones(8, bool),
                     ticks_since_fresh=np.zeros(8, np.int64))


def test_the_app_outputs_are_registered_kinds() -> None:
    assert {"vmc", "vrchat", "viewer", "zmq"} <= set(output_kinds())


def test_output_tables_are_checked_and_default_to_loopback() -> None:
    config = parse_config({"output": [{"kind": "vmc"}, {"kind": "vrchat"},
                                      {"kind": "viewer"}], "body": {"height_m": 1.6}})
    settings = {o.kind: o.settings for o in config.output_configs()}
    assert settings["vmc"].target == "127.0.0.1:39539"
    assert settings["vrchat"].target == "127.0.0.1:9000"
    assert settings["viewer"].http == "127.0.0.1:8765"
    assert config.body.height_m == 1.6


@pytest.mark.parametrize("table,key", [
    ({"kind": "vmc", "target": "nowhere"}, "output[0].target"),
    ({"kind": "vrchat", "port": 9000}, "output[0].port"),
    ({"kind": "viewer", "http": "0.0.0.0:8765"}, "output[0].http"),
])
def test_a_bad_output_table_names_the_key(table: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_config({"output": [table]})


def test_a_vmc_output_built_by_the_registry_sends_the_typed_frame(bundled_model: Any) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2)
        target = f"127.0.0.1:{rx.getsockname()[1]}"
        config = parse_config({"output": [{"kind": "vmc", "target": target}]})
        (oc,) = [o for o in config.output_configs() if o.kind == "vmc"]
        out = make_output("vmc", oc.settings, OutputEnv(config=config))
        out.open()
        try:
            out.send_pose(_frame(bundled_model))  # before a skeleton: nothing to send yet
            out.send_skeleton(bundled_model.skeleton)
            out.send_pose(_frame(bundled_model, 1))
            msgs = [m for _ in range(2) for m in OscBundle(rx.recvfrom(65536)[0])]
        finally:
            out.close()
    assert msgs[0].address == "/VMC/Ext/OK" and msgs[1].params == [pytest.approx(1 / 60)]
    assert {m.params[0] for m in msgs if m.address == "/VMC/Ext/Bone/Pos"} >= {"LeftUpperLeg"}


def test_the_viewer_output_serves_the_page_from_the_daemon(bundled_model: Any) -> None:
    config = parse_config({"output": [{"kind": "viewer", "http": "127.0.0.1:0"}]})
    (oc,) = [o for o in config.output_configs() if o.kind == "viewer"]
    out: Any = make_output("viewer", oc.settings, OutputEnv(config=config))
    out.open()
    try:
        out.send_skeleton(bundled_model.skeleton)
        port = out.server.server_address[1]
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        conn.request("GET", "/events", headers={"Host": f"127.0.0.1:{port}"})
        r = conn.getresponse()
        r.fp.readline(), r.fp.readline()
        assert r.fp.readline() == b"event: skeleton\n"
        skeleton = json.loads(r.fp.readline().removeprefix(b"data: "))
        r.fp.readline()
        assert skeleton["humanoid"][0] == "Hips"
        out.send_pose(_frame(bundled_model, 7))
        assert r.fp.readline() == b"event: pose\n"
        assert json.loads(r.fp.readline().removeprefix(b"data: "))["seq"] == 7
        conn.close()
        out.poll()
    finally:
        out.close()
