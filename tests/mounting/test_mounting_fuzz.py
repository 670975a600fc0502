"""Fuzzing the two parsers a file or a peer controls: calibration TOML and control requests."""

from __future__ import annotations

import socket
import tomllib

from hypothesis import given, settings
from hypothesis import strategies as st

from wiimocapd.control import ControlServer
from wiimocapd.errors import ConfigError
from wiimocapd.mounting.store import parse_calibration

_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True),
                     st.text(max_size=20))
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["address", "created", "remote", "nunchuk", "x"]),
                       _values, max_size=5))
def test_parse_calibration_accepts_or_names_the_problem(doc):
    try:
        cal = parse_calibration(doc, "f.toml")
    except ConfigError as err:
        assert str(err).startswith("f.toml: ")
    else:
        assert cal.address == str(doc["address"]).upper()


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_any_toml_text_is_parsed_or_refused(text):
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        parse_calibration(doc, "f.toml")
    except ConfigError:
        pass


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=600))
def test_control_requests_never_crash_the_server(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("ctl") / "c.sock"
    server = ControlServer(path, lambda req: ({"ok": True}, False))
    try:
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.connect(str(path))
        c.sendall(data + b"\n")
        for _ in range(20):
            server.poll()
        c.close()
        for _ in range(5):
            server.poll()
        assert len(server.clients) <= 1
    finally:
        server.close()
