"""Wire format: round trips, schema keys, unit quaternions, and strict decoding of garbage."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wiimocapd.errors import WireError
from wiimocapd.publish import wire

NAMES = ["forearm_l", "upperarm_l", "forearm_r", "upperarm_r",
         "shin_l", "thigh_l", "shin_r", "thigh_r"]


def random_quats(n: int, seed: int = 0) -> np.ndarray:
    """n random unit quaternions as float32 (what a model would emit)."""
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float32)


def pose(**kw: object) -> dict:
    args = dict(seq=7, t=12.5, t_pub=1.7e9, joints_version=42, quat=random_quats(5),
                fresh=[True] * 8)
    args.update(kw)
    return wire.pose_message(**args)  # type: ignore[arg-type]


def skeleton() -> dict:
    return wire.skeleton_message(
        joints=["hips", "spine", "upperarm_l", "forearm_l"],
        parents=[-1, 0, 1, 2],
        offsets=np.array([[0, 0, 0], [0, 0.1, 0], [0.2, 0.3, 0], [0.3, 0, 0]]),
    )


def sensors() -> dict:
    return wire.sensors_message(
        seq=7, t=12.5, names=NAMES, accel_g=np.zeros((8, 3)) + [0, 1, 0],
        fresh=np.ones(8, dtype=bool), ticks_since_fresh=np.zeros(8, dtype=np.int64),
    )


def status() -> dict:
    return wire.status_message(t=3.0, controllers=[
        wire.ControllerStatus(slot=0, serial="00:1F:32:AA:BB:CC",
                              segments=("forearm_l", "upperarm_l"), connected=True,
                              state="streaming", battery=0.75, reports_per_s=99.5, dropped=2,
                              max_gap_ms=31.0, extension="nunchuk"),
        {"slot": 1, "serial": None, "segments": ["forearm_r", "upperarm_r"], "connected": False,
         "state": "searching"},
    ])


ALL = {"pose": pose, "sensors": sensors, "status": status, "skeleton": skeleton}


@pytest.mark.parametrize("topic", wire.TOPICS)
def test_round_trip_gives_the_same_body(topic: str) -> None:
    body = ALL[topic]()
    frames = wire.encode(topic, body)
    assert frames[0] == topic.encode() and all(isinstance(f, bytes) for f in frames)
    assert wire.decode(frames) == (topic, body)
    assert wire.decode([bytearray(frames[0]), memoryview(frames[1])]) == (topic, body)


def test_every_message_carries_the_version_and_its_schema_keys() -> None:
    assert set(pose()) == {"v", "seq", "t", "t_pub", "joints_version", "quat", "root_tilt_only",
                           "cluster", "blend", "fresh", "missing", "flags"}
    assert set(sensors()) == {"v", "seq", "t", "names", "accel_g", "fresh", "ticks_since_fresh"}
    assert set(status()) == {"v", "t", "controllers"}
    assert set(status()["controllers"][0]) == {"slot", "serial", "segments", "connected", "state",
                                               "battery", "reports_per_s", "dropped", "max_gap_ms",
                                               "extension"}
    assert set(skeleton()) == {"v", "joints_version", "joints", "parents", "offsets", "up_axis",
                               "units", "quat_order"}
    assert all(f()["v"] == 1 for f in ALL.values())
    sk = skeleton()
    assert (sk["up_axis"], sk["units"], sk["quat_order"]) == ("Y", "m", "wxyz")
    assert pose()["root_tilt_only"] is True


def test_numpy_inputs_become_plain_python_values() -> None:
    body = pose(seq=np.int64(3), t=np.float32(1.5), cluster=np.int32(2),
                blend=[(np.int64(2), np.float32(0.75)), (1, 0.25)], fresh=np.ones(8, dtype=bool))
    for v in [body["seq"], body["cluster"], *body["blend"][0], *body["quat"][0], *body["fresh"]]:
        assert type(v) in (int, float, bool)
    assert body["blend"] == [[2, 0.75], [1, 0.25]]


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=50, deadline=None)
def test_unit_quaternions_survive_the_wire(seed: int) -> None:
    q = random_quats(20, seed)
    _, body = wire.decode(wire.encode("pose", pose(quat=q)))
    got = np.array(body["quat"])
    np.testing.assert_allclose(got, q, atol=1e-6)  # float32 in, float64 plain floats out
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12)


def test_quaternions_are_renormalised_but_gross_errors_are_refused() -> None:
    body = pose(quat=[[1.001, 0, 0, 0]])
    assert body["quat"] == [[1.0, 0.0, 0.0, 0.0]]
    with pytest.raises(WireError, match=r"quat\[0\]: expected a unit quaternion"):
        pose(quat=[[0, 0, 0, 0]])
    with pytest.raises(WireError, match="finite"):
        pose(quat=[[math.nan, 0, 0, 1]])
    with pytest.raises(WireError, match=r"quat\[0\]: expected 4 numbers"):
        pose(quat=[[1, 0, 0]])


def test_missing_sensors_set_the_flag_and_builders_check_lengths() -> None:
    assert pose(missing=["shin_l"])["flags"] == ["sensor_missing"]
    assert pose(missing=["shin_l"], flags=["sensor_missing", "extrapolated"])["flags"] == [
        "sensor_missing", "extrapolated"]
    with pytest.raises(WireError, match="fresh: expected 8 values, got 7"):
        pose(fresh=[True] * 7)
    with pytest.raises(WireError, match="lower-case tag"):
        pose(flags=["Bad Flag"])
    with pytest.raises(WireError, match="accel_g: expected 8 rows"):
        wire.sensors_message(seq=0, t=0, names=NAMES, accel_g=np.zeros((7, 3)), fresh=[True] * 8,
                             ticks_since_fresh=[0] * 8)


def test_status_refuses_unknown_states_and_battery_out_of_range() -> None:
    row = {"slot": 0, "serial": None, "segments": [], "connected": True, "state": "streaming"}
    with pytest.raises(WireError, match="state"):
        wire.status_message(t=0, controllers=[{**row, "state": "happy"}])
    with pytest.raises(WireError, match="battery"):
        wire.status_message(t=0, controllers=[{**row, "battery": 1.5}])
    with pytest.raises(WireError, match="missing key 'connected'"):
        wire.status_message(t=0, controllers=[{k: v for k, v in row.items() if k != "connected"}])


def test_skeleton_needs_parents_before_children_and_gets_a_stable_version() -> None:
    a, b = skeleton(), skeleton()
    assert a["joints_version"] == b["joints_version"] and 0 <= a["joints_version"] < 2**31
    moved = wire.skeleton_message(joints=a["joints"], parents=a["parents"],
                                  offsets=np.array(a["offsets"]) * 1.1)
    assert moved["joints_version"] != a["joints_version"]
    with pytest.raises(WireError, match=r"parents\[1\]: expected an earlier joint"):
        wire.skeleton_message(joints=["a", "b", "c"], parents=[-1, 2, 0], offsets=np.zeros((3, 3)))
    with pytest.raises(WireError, match=r"parents\[0\]"):
        wire.skeleton_message(joints=["a", "b"], parents=[1, -1], offsets=np.zeros((2, 3)))


def test_encode_refuses_bad_topics_and_unversioned_bodies() -> None:
    with pytest.raises(WireError, match="topic"):
        wire.encode("Pose!", pose())
    with pytest.raises(WireError, match="body.v"):
        wire.encode("pose", {"seq": 1})
    with pytest.raises(WireError, match="cannot encode"):
        wire.encode("pose", {"v": 1, "x": object()})


def _frames(topic: str, body: object) -> list[bytes]:
    return [topic.encode(), msgpack.packb(body, use_bin_type=True)]


@pytest.mark.parametrize("frames, match", [
    ([b"pose"], "expected 2 frames"),
    ([b"pose", b"", b""], "expected 2 frames"),
    (b"pose", "expected a list"),
    ([b"\xffpose", msgpack.packb({"v": 1})], "not ASCII"),
    ([b"poses", msgpack.packb({"v": 1})], "topic: expected one of"),
    ([b"pose", b"\xc1"], "not valid msgpack"),
    ([b"pose", msgpack.packb({"v": 1}) + b"\x00"], "not valid msgpack"),  # trailing data
    ([b"pose", b"\xa2\xff\xfe"], "not valid msgpack"),  # str with invalid UTF-8 (raw=False)
    ([b"pose", msgpack.packb([1, 2])], "expected a map"),
    ([b"pose", msgpack.packb(msgpack.ExtType(1, b"x"))], "extension type"),
    ([b"pose", msgpack.packb({"v": msgpack.Timestamp(1)}, datetime=False)], "Timestamp"),
    ([b"pose", msgpack.packb({1: 2})], "not valid msgpack"),  # strict_map_key
    ([b"pose", msgpack.packb({"v": b"bin"}, use_bin_type=True)], "bytes is not part"),
    ([b"pose", msgpack.packb({"v": 2})], "pose.v: expected 1"),
    ([b"pose", msgpack.packb({"v": True})], "pose.v: expected 1"),
    ([b"skeleton", msgpack.packb({"v": 1})], "skeleton.joints_version: missing"),
    ([b"pose", b"\x91" * 100_000], "not valid msgpack|nested"),  # deep nesting
    ([b"pose", b"\x00" * (wire.MAX_BODY_BYTES + 1)], "exceeds"),
    ([b"pose", 12], "expected bytes"),
])
def test_decode_refuses_bad_frames(frames: object, match: str) -> None:
    with pytest.raises(WireError, match=match):
        wire.decode(frames)  # type: ignore[arg-type]


def test_decode_refuses_mistyped_fields_but_keeps_unknown_extra_keys() -> None:
    body = pose()
    with pytest.raises(WireError, match="pose.quat"):
        wire.decode(_frames("pose", {**body, "quat": [[1, 0, 0]]}))
    with pytest.raises(WireError, match="pose.seq"):
        wire.decode(_frames("pose", {**body, "seq": 1.5}))
    with pytest.raises(WireError, match="pose.t:"):
        wire.decode(_frames("pose", {**body, "t": math.inf}))
    _, got = wire.decode(_frames("pose", {**body, "future_key": {"a": [1]}}))
    assert got["future_key"] == {"a": [1]}


@given(st.lists(st.binary(max_size=64), max_size=4))
@settings(max_examples=300, deadline=None)
def test_decode_of_random_bytes_raises_only_wire_error(frames: list[bytes]) -> None:
    try:
        topic, body = wire.decode(frames)
    except WireError:
        return
    assert topic in wire.TOPICS and body["v"] == 1  # astronomically unlikely, but then valid


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text()
    | st.binary(),
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=20,
)


@given(st.sampled_from(wire.TOPICS), msgpack_values)
@settings(max_examples=300, deadline=None)
def test_decode_of_random_msgpack_raises_only_wire_error(topic: str, value: object) -> None:
    try:
        wire.decode(_frames(topic, value))
    except WireError:
        pass


@given(st.sampled_from(wire.TOPICS), st.data())
@settings(max_examples=200, deadline=None)
def test_decode_of_corrupted_valid_messages_raises_only_wire_error(
    topic: str, data: st.DataObject
) -> None:
    frames = wire.encode(topic, ALL[topic]())
    body = bytearray(frames[1])
    i = data.draw(st.integers(0, len(body) - 1))
    body[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(body)))
    try:
        wire.decode([frames[0], bytes(body[:cut])])
    except WireError:
        pass


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([np.float64, np.float32]))
def test_numpy_rows_take_a_fast_path_with_the_same_floats(seed: int, dtype: type) -> None:
    """Arrays are checked and converted in C; the floats are those of the per-value path."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(18, 4))
    q = (q / np.linalg.norm(q, axis=1, keepdims=True) * rng.uniform(0.9, 1.1, (18, 1)))
    q = q.astype(dtype)
    a = rng.normal(size=(8, 3)).astype(dtype)
    assert wire._unit_quats(q) == wire._unit_quats(q.tolist())
    assert wire._rows(a, 3, "a") == wire._rows(a.tolist(), 3, "a")
    bad = a.copy()
    bad[2, 1] = np.nan
    with pytest.raises(WireError, match=r"a\[2\]"):
        wire._rows(bad, 3, "a")
    for nonfinite in (np.nan, np.inf):  # the fast path leaves these to its norm check
        odd = q.copy()
        odd[4, 2] = nonfinite
        with pytest.raises(WireError, match=r"quat\[4\]"):
            wire._unit_quats(odd)
    q[3] *= 5.0
    with pytest.raises(WireError, match=r"quat\[3\]"):
        wire._unit_quats(q)
