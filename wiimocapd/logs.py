"""structlog setup: JSON lines with a syslog ``<N>`` prefix for journald, colours on a tty.

Under systemd, stderr goes to the journal and ``SyslogLevelPrefix=`` (on by default) turns the
leading ``<N>`` into the entry's priority, so ``journalctl -u wiimocapd -p warning`` works and the
rest of the line stays machine-readable JSON. Logs go to stderr so ``record``/``evaluate`` can
write data to stdout. Events are past-tense snake_case (``wiimote_connected``); never log per
report, only state changes and a stats line per controller every 10 s (STYLE.md §7).
"""

from __future__ import annotations

import logging
import sys
from typing import Any, Final, TextIO

import structlog
from structlog.typing import EventDict, WrappedLogger

from wiimocapd.errors import ConfigError

SYSLOG_PRIORITY: Final = {
    "debug": 7,
    "info": 6,
    "warning": 4,
    "warn": 4,
    "error": 3,
    "exception": 3,
    "critical": 2,
    "fatal": 2,
}
"""structlog method name -> syslog priority (sd-daemon(3) ``SD_*`` prefixes)."""

_to_json: Final = structlog.processors.JSONRenderer(sort_keys=False)


def journald_json(logger: WrappedLogger, method_name: str, event_dict: EventDict) -> str:
    """Render one event as ``<N>{json}``: systemd reads the ``<N>`` as the journal priority."""
    rendered = _to_json(logger, method_name, event_dict)
    if isinstance(rendered, bytes):  # only with a bytes-returning serializer (e.g. orjson)
        rendered = rendered.decode("utf-8")
    return f"<{SYSLOG_PRIORITY.get(method_name, 6)}>{rendered}"


def _level_number(level: int | str) -> int:
    """``"info"``/``"INFO"``/``logging.INFO`` -> 20."""
    if isinstance(level, int) and not isinstance(level, bool):
        return level
    number = logging.getLevelNamesMapping().get(str(level).upper())
    if number is None or number == logging.NOTSET:
        raise ConfigError(f"logging.level: unknown level {level!r}")
    return number


def configure_logging(
    as_json: bool | None = None,
    level: int | str = "info",
    cache: bool = True,
    stream: TextIO | None = None,
) -> None:
    """Configure structlog once at start-up (tests pass ``cache=False``).

    Parameters
    ----------
    as_json : bool, optional
        JSON lines with priority prefix; None picks JSON when ``stream`` is not a tty.
    level : int or str
        Minimum level, e.g. ``"info"`` or ``logging.DEBUG``; lower events cost one method call.
    cache : bool
        Cache loggers on first use (production speed); off so tests can reconfigure.
    stream : text file, optional
        Where lines go; default ``sys.stderr``.
    """
    out = sys.stderr if stream is None else stream
    if as_json is None:
        as_json = not (hasattr(out, "isatty") and out.isatty())
    shared: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.processors.StackInfoRenderer(),
    ]
    tail: list[Any] = (
        [structlog.processors.dict_tracebacks, journald_json]
        if as_json
        else [structlog.dev.ConsoleRenderer()]
    )
    structlog.configure(
        processors=shared + tail,
        wrapper_class=structlog.make_filtering_bound_logger(_level_number(level)),
        logger_factory=structlog.WriteLoggerFactory(file=out),
        cache_logger_on_first_use=cache,
    )


def get_logger(name: str, **initial_values: Any) -> Any:
    """A lazy structlog logger with ``logger_name=<name>`` bound; safe to call at import time.

    (The key is not ``logger``: that name is taken by structlog's own ``get_logger`` argument.)
    """
    return structlog.get_logger(logger_name=name, **initial_values)
