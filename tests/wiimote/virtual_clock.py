"""The stepping loop shared by the session test rigs: a session and a simulated remote on a
virtual clock. A rig provides ``session``, ``remote`` (with ``due(t)``), ``t``, ``dt``,
``events``, ``_drain()`` (hand the session's outgoing reports to the remote) and
``feed(data)`` (one report into the session)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class VirtualClockLoop:
    session: Any
    remote: Any
    t: float
    dt: float
    events: list[Any]

    def _drain(self) -> None:
        raise NotImplementedError

    def feed(self, data: bytes) -> Any:
        raise NotImplementedError

    def step(self) -> None:
        self.t = round(self.t + self.dt, 9)
        self.events += self.session.poll(self.t)
        self._drain()
        for data in self.remote.due(self.t):
            self.feed(data)

    def run_for(self, seconds: float) -> None:
        end = self.t + seconds
        while self.t < end:
            self.step()

    def run_until(self, pred: Callable[[], bool], limit_s: float = 30.0) -> None:
        end = self.t + limit_s
        while not pred():
            assert self.t < end, "condition not reached"
            self.step()
