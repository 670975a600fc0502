"""The signals of ``wiimocapd run``: SIGTERM and SIGINT stop it, SIGHUP reloads, also early.

Python's default for SIGHUP is to die, and systemd counts a death by SIGHUP as a clean exit
(``Restart=on-failure`` leaves it down). ``wiimocapd run`` takes seconds to import, load and check
its model before the daemon installs its own handlers, and ``systemctl reload`` (or a
configuration tool) may send SIGHUP in that window. :func:`hold_reloads` is called first thing
in ``main``; the daemon's handlers (:func:`daemon_signals`) ask :func:`held_reload_requested`
when they are installed and reload once if one came. Kept free of heavy imports so that it runs
before anything slow.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

_held = threading.Event()


def hold_reloads() -> None:
    """Until the daemon takes over, a SIGHUP only sets a flag (main thread only)."""
    signal.signal(signal.SIGHUP, lambda *_: _held.set())


def held_reload_requested() -> bool:
    """True (once) if a SIGHUP arrived since :func:`hold_reloads`."""
    if _held.is_set():
        _held.clear()
        return True
    return False


@contextmanager
def daemon_signals(stop: Callable[[str], None], reload: Callable[[], None]) -> Iterator[None]:
    """While inside: SIGTERM and SIGINT call ``stop(name)``, SIGHUP calls ``reload()`` (the
    handlers only set flags); on leaving, the handlers from before are back. A SIGHUP held
    since :func:`hold_reloads` becomes a reload at once. Outside the main thread (where Python
    cannot install handlers) nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    wanted: dict[signal.Signals, Callable[[int, FrameType | None], None]] = {
        signal.SIGTERM: lambda *_: stop("SIGTERM"),
        signal.SIGINT: lambda *_: stop("SIGINT"),
        signal.SIGHUP: lambda *_: reload(),
    }
    before = {sig: signal.signal(sig, handler) for sig, handler in wanted.items()}
    try:
        if held_reload_requested():
            import structlog

            structlog.get_logger("wiimocapd.daemon").info("reload_requested_during_start")
            reload()
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
