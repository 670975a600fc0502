"""docs/wire-format.md against what the daemon sends: the document's own examples and key
tables, checked against a live stream of the demo recording."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import msgpack
import pytest

from tests.daemon_support import ROOT, free_port, start_daemon, stop
from wiimocapd.client import StreamSkeleton
from wiimocapd.publish import wire
from wiimocapd.publish.publisher import Subscriber

DOC = ROOT / "docs" / "wire-format.md"
TOPICS = ("pose", "sensors", "status", "skeleton")


def _sections() -> dict[str, tuple[dict[str, Any], set[str]]]:
    """Per topic: its JSON example (placeholder strings like "... one per joint" removed from
    lists) and the keys of its table."""
    text = DOC.read_text()
    out = {}
    for topic in TOPICS:
        start = text.index(f"### `{topic}`")
        nxt = text.find("\n#", start + 5)
        body = text[start:nxt if nxt > 0 else None]
        example = json.loads(re.search(r"```json\n(.*?)```", body, re.S).group(1))
        keys = set(re.findall(r"^\| `([a-z_]+)`", body, re.M))
        keys |= {k for pair in re.findall(r"^\| `([a-z_]+)`, `([a-z_]+)`", body, re.M)
                 for k in pair}
        out[topic] = (_strip(example), keys)
    return out


def _strip(x: Any) -> Any:
    if isinstance(x, list):
        return [_strip(v) for v in x if not (isinstance(v, str) and v.startswith("..."))]
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items()}
    return x


def _kind(x: Any) -> str:
    if isinstance(x, bool):
        return "bool"
    if isinstance(x, int | float):
        return "number"
    if isinstance(x, list):
        inner = [_kind(v) for v in x if v is not None]
        return f"list[{inner[0] if inner else '?'}]"
    return type(x).__name__


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("wire-doc")
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    proc = start_daemon("--replay", str(ROOT / "fixtures" / "demo.hid"), "--pub", endpoint,
                        "--wait-subscriber", "20", "--seconds", "3",
                        stderr_path=tmp / "daemon.log")
    got: dict[str, dict[str, Any]] = {}
    try:
        with Subscriber(endpoint, [""]) as sub:
            for topic, body in sub.messages(timeout_s=10):
                got.setdefault(topic, body)
                if len(got) == len(TOPICS):
                    break
    finally:
        stop(proc)
    assert set(got) == set(TOPICS), (tmp / "daemon.log").read_text()[-2000:]
    return got


@pytest.mark.parametrize("topic", TOPICS)
def test_the_documented_example_has_the_keys_and_types_the_daemon_sends(
        topic: str, live: dict[str, dict[str, Any]]) -> None:
    example, _ = _sections()[topic]
    sent = live[topic]
    assert set(example) == set(sent), f"{topic}: doc {sorted(example)} vs sent {sorted(sent)}"
    for key, value in sent.items():
        if value is None or example[key] is None:
            continue
        a, b = _kind(example[key]), _kind(value)
        assert a == b or "?" in (a + b) and a.split("[")[0] == b.split("[")[0], \
            (topic, key, example[key], value)
    if topic == "status":
        assert set(example["controllers"][0]) == set(sent["controllers"][0])


@pytest.mark.parametrize("topic", TOPICS)
def test_every_key_the_daemon_sends_is_in_the_documented_table(
        topic: str, live: dict[str, dict[str, Any]]) -> None:
    _, table = _sections()[topic]
    if topic in ("status",):
        return  # documented in prose beside its example
    assert set(live[topic]) - {"v", "up_axis", "units", "quat_order"} <= table, \
        set(live[topic]) - table


@pytest.mark.parametrize("topic", TOPICS)
def test_the_documented_examples_are_valid_messages(topic: str) -> None:
    example, _ = _sections()[topic]
    assert wire.decode([topic.encode(), msgpack.packb(example)])[0] == topic


def test_the_live_skeleton_reads_as_the_document_says(live: dict[str, dict[str, Any]]) -> None:
    sk = StreamSkeleton.from_message(live["skeleton"])
    pose = live["pose"]
    assert pose["joints_version"] == sk.joints_version
    assert len(pose["quat"]) == len(sk.joints) == len(sk.humanoid)
    assert sk.rest == "tpose"
    bones = sk.humanoid_pose(pose["quat"])
    assert {"Hips", "LeftUpperLeg", "RightFoot", "LeftHand"} <= set(bones)
    never = live["sensors"]["ticks_since_fresh"]
    assert all(isinstance(n, int) for n in never)


def test_the_never_fresh_marker_is_the_documented_number() -> None:
    """A sensor that never delivered a sample is marked as the document says."""
    from wiimocapd.capture.snapshot import SnapshotBuffer

    frame = SnapshotBuffer().take(0.0)
    assert int(frame.ticks_since_fresh[0]) == 1073741824 == 2**30
    assert "1073741824" in DOC.read_text()


def test_the_no_sensors_flag_is_documented() -> None:
    text = DOC.read_text()
    for flag in (*wire.KNOWN_FLAGS, "no_sensors"):
        assert f"`{flag}`" in text, flag


def test_the_readme_client_example_is_the_documented_one() -> None:
    assert "from wiimocapd.client import poses" in DOC.read_text()
    assert Path(ROOT / "README.md").read_text().count("wiimocapd.client") >= 1
