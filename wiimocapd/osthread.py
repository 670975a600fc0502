"""What the kernel knows of the daemon's threads: their names and their timer slack.

Python (before 3.14) leaves every thread named after the process, so ``top -H``, ``ps -L`` and
``/proc/<pid>/task/*/comm`` could not tell the tick from the peer guard; each long-lived thread
names itself with :func:`name_current_thread`. Linux only; elsewhere both calls do nothing.
"""

from __future__ import annotations

import threading
from typing import Any, Final

_PR_SET_NAME: Final = 15
_PR_SET_TIMERSLACK: Final = 29
_libc: Any = None


def _prctl(option: int, arg: Any) -> None:
    global _libc
    try:
        import ctypes

        if _libc is None:
            _libc = ctypes.CDLL(None, use_errno=True)
        _libc.prctl(option, arg, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def name_current_thread() -> None:
    """Give the calling thread its ``threading`` name in the kernel (at most 15 bytes)."""
    _prctl(_PR_SET_NAME, threading.current_thread().name.encode()[:15])


def set_timer_slack(seconds: float) -> None:
    """Let the kernel fire the calling thread's timers up to ``seconds`` late, so that its
    wake-ups can share one with another timer's (on a VM, each wake of an idle CPU costs
    ~0.1 ms of CPU time)."""
    _prctl(_PR_SET_TIMERSLACK, max(1, int(seconds * 1e9)))
