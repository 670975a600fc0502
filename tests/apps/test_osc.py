"""OSC encoding checked by python-osc's parser, an independent implementation."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

from wiimocapd import osc


def test_a_message_of_every_argument_type_parses_back() -> None:
    raw = osc.message("/VMC/Ext/Bone/Pos", "LeftUpperLeg", 1.5, -2, True, False, "")
    m = OscMessage(raw)
    assert m.address == "/VMC/Ext/Bone/Pos"
    assert m.params == ["LeftUpperLeg", 1.5, -2, True, False, ""]
    assert len(raw) % 4 == 0


def test_floats_are_float32_and_ints_int32_big_endian() -> None:
    raw = osc.message("/a", 1.0, 7)
    assert raw == b"/a\x00\x00,fi\x00" + struct.pack(">f", 1.0) + struct.pack(">i", 7)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1 << 31, b"bytes", None, "a\x00b"])
def test_values_osc_cannot_carry_are_refused(bad: object) -> None:
    with pytest.raises(osc.OscError):
        osc.message("/a", bad)  # type: ignore[arg-type]


def test_an_address_must_start_with_a_slash() -> None:
    with pytest.raises(osc.OscError):
        osc.message("VMC/Ext/OK", 1)


def test_bundles_keep_the_order_and_stay_below_the_datagram_size() -> None:
    msgs = [osc.message("/VMC/Ext/Bone/Pos", f"Bone{i}", *([0.25] * 7)) for i in range(40)]
    packets = osc.bundles(msgs, max_bytes=1400)
    assert len(packets) > 1
    assert all(len(p) <= 1400 for p in packets)
    names = [m.params[0] for p in packets for m in OscBundle(p)]
    assert names == [f"Bone{i}" for i in range(40)]
    assert all(OscBundle(p).timestamp == 0.0 or OscBundle(p).timestamp > 0 for p in packets)


def test_a_message_too_big_for_a_datagram_is_refused() -> None:
    with pytest.raises(osc.OscError, match="does not fit"):
        osc.bundles([osc.message("/a", "x" * 2000)])


def test_time_tags_are_ntp_seconds_since_1900() -> None:
    tag = osc.timetag_from_unix(0.5)
    assert tag >> 32 == 2_208_988_800
    assert abs((tag & 0xFFFF_FFFF) / 2**32 - 0.5) < 1e-9


_ARG = st.one_of(
    st.integers(-(1 << 31), (1 << 31) - 1),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.text(alphabet=st.characters(blacklist_characters="\x00", max_codepoint=0x7F), max_size=40),
    st.booleans(),
)


@given(st.lists(_ARG, max_size=12), st.integers(1, 30))
def test_any_arguments_round_trip_through_python_osc(args: list[object], n: int) -> None:
    raw = osc.message("/x/" + "y" * n, *args)  # type: ignore[arg-type]
    m = OscMessage(raw)
    assert m.address == "/x/" + "y" * n
    assert m.params == args
    (b,) = osc.bundles([raw])
    assert [c.params for c in OscBundle(b)] == [args]
