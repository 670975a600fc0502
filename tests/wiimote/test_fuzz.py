"""Hypothesis fuzzing: decoders raise only ReportError subclasses; the session never raises."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiimocapd.errors import CalibrationError, ReportError
from wiimocapd.wiimote.calibration import (
    encode_nunchuk_calibration,
    parse_nunchuk_calibration,
    parse_wiimote_calibration,
)
from wiimocapd.wiimote.reports import INPUT_PAYLOAD_LEN, parse_input
from wiimocapd.wiimote.session import WiimoteSession

FUZZ = settings(
    max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
FEW = settings(max_examples=300, deadline=None, database=None)

XWIIMOTE_CAL = bytes.fromhex("84 82 86 30 9f 9d 9f 02 40 2e")
NUNCHUK_CAL = encode_nunchuk_calibration((512, 516, 520), (716, 720, 724))

# reports with a known id and a length near the descriptor's, to get past the length checks
KNOWN_IDS = sorted(int(k) for k in INPUT_PAYLOAD_LEN)
near_valid = st.sampled_from(KNOWN_IDS).flatmap(
    lambda rid: st.binary(
        min_size=max(0, INPUT_PAYLOAD_LEN[rid] - 2), max_size=INPUT_PAYLOAD_LEN[rid] + 1
    ).map(lambda p: bytes([rid]) + p)
)
any_report = st.one_of(st.binary(max_size=30), near_valid)


@FUZZ
@given(any_report)
def test_parse_input_raises_only_report_errors(data: bytes) -> None:
    try:
        parse_input(data)
    except ReportError as err:
        assert err.report_id == (data[0] if data else None)


@FUZZ
@given(st.binary(max_size=20))
def test_wiimote_calibration_raises_only_calibration_error(data: bytes) -> None:
    try:
        cal = parse_wiimote_calibration(data)
    except CalibrationError:
        return
    assert all(0 <= v <= 1023 for v in cal.zero + cal.one_g)
    cal.to_g((0, 0, 0))


@FUZZ
@given(st.binary(max_size=20))
def test_nunchuk_calibration_raises_only_calibration_error(data: bytes) -> None:
    try:
        cal = parse_nunchuk_calibration(data)
    except CalibrationError:
        assert len(data) != 16
        return
    cal.to_g((0, 0, 0))
    try:
        parse_nunchuk_calibration(data, fallback=False)
    except CalibrationError:
        pass


def _streaming_session(with_nunchuk: bool) -> WiimoteSession:
    s = WiimoteSession(0)
    s.start(0.0)
    s.receive(bytes([0x20, 0, 0, 0x12 if with_nunchuk else 0x10, 0, 0, 0xC0]), 0.01)
    s.receive(bytes.fromhex("21 00 00 90 00 16") + XWIIMOTE_CAL + bytes(6), 0.02)
    if with_nunchuk:
        s.receive(bytes.fromhex("22 00 00 16 00"), 0.03)
        s.receive(bytes.fromhex("22 00 00 16 00"), 0.04)
        s.receive(bytes.fromhex("21 00 00 50 00 fa 00 00 a4 20 00 00") + bytes(10), 0.05)
        s.receive(bytes.fromhex("21 00 00 f0 00 20") + NUNCHUK_CAL, 0.06)
    s.outgoing()
    return s


@FEW
@given(
    st.sampled_from(["bring_up", "streaming", "streaming_nunchuk"]),
    st.lists(any_report, max_size=40),
)
def test_session_never_raises(phase: str, reports: list[bytes]) -> None:
    """Arbitrary reports at any point of the bring-up or while streaming, with timers firing."""
    if phase == "bring_up":
        s = WiimoteSession(0)
        s.start(0.0)
    else:
        s = _streaming_session(phase == "streaming_nunchuk")
    before = s.stats.reports_by_id.total()
    t = 0.1
    for i, data in enumerate(reports):
        t += 0.007
        s.receive(data, t)
        if i % 3 == 0:
            t += 1.5 if i % 9 == 0 else 0.0  # sometimes long enough for reply timeouts
            s.poll(t)
        s.outgoing()
    assert s.stats.reports_by_id.total() - before == sum(1 for d in reports if d)


_STREAMING = _streaming_session(True)


@FUZZ
@given(st.binary(max_size=30))
def test_session_receive_single_report_never_raises(data: bytes) -> None:
    _STREAMING.receive(data, 1.0)
    _STREAMING.outgoing()
