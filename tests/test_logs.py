"""Logging: JSON lines with syslog priority prefixes for journald, console on a tty."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator

import pytest
import structlog
from structlog.testing import capture_logs

from wiimocapd.errors import ConfigError
from wiimocapd.logs import configure_logging, get_logger, journald_json


@pytest.fixture(autouse=True)
def _reset() -> Iterator[None]:
    yield
    structlog.reset_defaults()


def lines(stream: io.StringIO) -> list[tuple[int, dict]]:
    out = []
    for line in stream.getvalue().splitlines():
        assert line.startswith("<") and ">" in line
        prio, _, js = line[1:].partition(">")
        out.append((int(prio), json.loads(js)))
    return out


def test_json_lines_carry_the_syslog_priority() -> None:
    buf = io.StringIO()
    configure_logging(as_json=True, level="debug", cache=False, stream=buf)
    log = get_logger("wiimocapd.test", slot=1)
    log.debug("mode_set", mode=0x35)
    log.info("wiimote_connected", addr="00:1F:32:AA:BB:CC")
    log.warning("link_stale", gap_ms=250.0)
    log.error("wiimote_lost")
    log.critical("model_missing")
    got = lines(buf)
    assert [p for p, _ in got] == [7, 6, 4, 3, 2]
    first = got[1][1]
    assert first["event"] == "wiimote_connected" and first["level"] == "info"
    assert first["logger_name"] == "wiimocapd.test" and first["slot"] == 1
    assert first["timestamp"].endswith("Z")


def test_level_filters_and_exceptions_become_dicts() -> None:
    buf = io.StringIO()
    configure_logging(as_json=True, level=logging.WARNING, cache=False, stream=buf)
    log = get_logger("x")
    log.info("ignored")
    try:
        1 / 0
    except ZeroDivisionError:
        log.exception("tick_failed")
    ((prio, event),) = lines(buf)
    assert prio == 3 and event["event"] == "tick_failed"
    assert event["exception"][0]["exc_type"] == "ZeroDivisionError"


def test_auto_mode_is_json_when_not_a_tty_and_console_on_a_tty() -> None:
    buf = io.StringIO()  # isatty() is False
    configure_logging(cache=False, stream=buf)
    get_logger("x").info("started")
    assert buf.getvalue().startswith("<6>{")

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    configure_logging(cache=False, stream=tty)
    get_logger("x").info("started", port=5556)
    text = tty.getvalue()
    assert not text.startswith("<") and "started" in text and "port" in text


def test_capture_logs_sees_events_and_bound_values() -> None:
    configure_logging(as_json=True, cache=False, stream=io.StringIO())
    with capture_logs() as logs:
        get_logger("wiimocapd.reader", slot=2).info("calibration_read", zero=[512, 512, 512])
    assert logs == [{"event": "calibration_read", "log_level": "info",
                     "logger_name": "wiimocapd.reader", "slot": 2, "zero": [512, 512, 512]}]


def test_processor_defaults_unknown_methods_to_info() -> None:
    assert journald_json(None, "msg", {"event": "x"}) == '<6>{"event": "x"}'


def test_unknown_level_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="loud"):
        configure_logging(level="loud", cache=False, stream=io.StringIO())


def test_logger_made_before_configuration_uses_the_later_configuration() -> None:
    log = get_logger("made.at.import")  # module-level loggers exist before main() configures
    buf = io.StringIO()
    configure_logging(as_json=True, cache=False, stream=buf)
    log.info("started")
    assert lines(buf)[0][1]["logger_name"] == "made.at.import"
