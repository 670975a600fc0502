"""Minimal sd_notify(3) client: readiness, status text and watchdog pings for ``Type=notify``.

The protocol is one AF_UNIX datagram of ``KEY=value`` lines to ``$NOTIFY_SOCKET``; a leading
``@`` means Linux's abstract namespace (a NUL byte). Outside systemd the variable is unset and
every call is a cheap no-op returning False, so the daemon calls these unconditionally.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Mapping


class Notifier:
    """Sends notifications to one socket address (``None``: not under systemd, do nothing)."""

    def __init__(self, address: str | None) -> None:
        self.address = address or None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Notifier:
        """The notifier for ``$NOTIFY_SOCKET`` (read at call time, so tests can set it)."""
        return cls((os.environ if env is None else env).get("NOTIFY_SOCKET"))

    @property
    def enabled(self) -> bool:
        """Whether systemd is listening."""
        return self.address is not None

    def notify(self, *lines: str) -> bool:
        """Send ``lines`` as one datagram; False if disabled or the send failed (never raises)."""
        if self.address is None:
            return False
        if self.address.startswith("@"):
            target = "\0" + self.address[1:]
        elif self.address.startswith("/"):
            target = self.address
        else:  # vsock:... (VMs) and anything newer: not ours to support
            return False
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
                sock.sendto("\n".join(lines).encode("utf-8"), target)
        except OSError:  # systemd gone or socket refused: sd_notify also just reports failure
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        """Start-up (or a reload) finished: systemd marks the unit active."""
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        """Free-form one-line status shown by ``systemctl status``."""
        return self.notify(f"STATUS={text.replace(chr(10), ' ')}")

    def watchdog(self) -> bool:
        """Keep-alive ping for ``WatchdogSec=``; send at least every half interval."""
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        """Shutdown began."""
        return self.notify("STOPPING=1")

    def reloading(self) -> bool:
        """A reload (SIGHUP) began; send :meth:`ready` when done.

        ``MONOTONIC_USEC`` is what ``Type=notify-reload`` (systemd 253+) requires; older
        systemd ignores it. ``time.monotonic`` is CLOCK_MONOTONIC on Linux, as systemd expects.
        """
        return self.notify("RELOADING=1", f"MONOTONIC_USEC={time.monotonic_ns() // 1000}")


def watchdog_interval_s(env: Mapping[str, str] | None = None) -> float | None:
    """The ``WatchdogSec=`` interval meant for this process, in seconds, or None.

    Like sd_watchdog_enabled(3): ``WATCHDOG_USEC`` must be a positive integer and
    ``WATCHDOG_PID``, when set, must be our pid (it is not meant for child processes).
    """
    env = os.environ if env is None else env
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    pid = env.get("WATCHDOG_PID")
    if usec <= 0 or (pid is not None and pid != str(os.getpid())):
        return None
    return usec / 1e6


def ready(status: str | None = None) -> bool:
    """Tell systemd start-up finished (no-op outside systemd)."""
    return Notifier.from_env().ready(status)


def status(text: str) -> bool:
    """Set the status line shown by ``systemctl status``."""
    return Notifier.from_env().status(text)


def watchdog() -> bool:
    """Ping the systemd watchdog."""
    return Notifier.from_env().watchdog()


def stopping() -> bool:
    """Tell systemd shutdown began."""
    return Notifier.from_env().stopping()


def reloading() -> bool:
    """Tell systemd a reload began (call :func:`ready` when it is done)."""
    return Notifier.from_env().reloading()
