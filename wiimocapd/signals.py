"""SIGHUP while the daemon is still starting: remembered, not fatal.

Python's default for SIGHUP is to die, and systemd counts a death by SIGHUP as a clean exit
(``Restart=on-failure`` leaves it down). ``wiimocapd run`` takes seconds to import, load and check
its model before the daemon installs its own handlers, and ``systemctl reload`` (or a
configuration tool) may send SIGHUP in that window. :func:`hold_reloads` is called first thing
in ``main``; the daemon asks :func:`held_reload_requested` when it installs its handlers and
reloads once if one came. Kept free of heavy imports so that it runs before anything slow.
"""

from __future__ import annotations

import signal
import threading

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
