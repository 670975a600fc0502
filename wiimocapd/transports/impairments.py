"""What a Bluetooth link does to reports on their way: latency, jitter, loss, stalls.

Shared by every simulated device (and by what the simulated kernel driver sees, which reads the
same link): a device says when it sent a report, :meth:`LinkImpairments.arrival` says when the
host gets it. Reports leave one at a time, so arrivals stay in order and distinct. A stall holds
every report due in it back and delivers them together at its end, as Bluetooth retransmission
does (PROTOCOL §2.6). Draws come from the caller's random generator, in a fixed order, so one
seed gives one session.
"""

from __future__ import annotations

import math
import random

MIN_GAP_S = 1e-4  # reports leave one at a time over the link: keep arrivals ordered and distinct


class LinkImpairments:
    """One direction of a link (device to host). Call :meth:`reset` when the link comes up.

    Parameters
    ----------
    rng : random.Random
        Shared with the device, so the session is one reproducible stream of draws.
    latency_s, jitter_s : float
        Mean one-way delay and its Gaussian std (an arrival never precedes its sending).
    loss : float
        Probability that a data report is lost (:meth:`drops_data`).
    reply_loss : float
        Probability that a memory-read reply is lost (:meth:`drops_reply`).
    burst_rate_hz, burst_ms : float
        Mean rate of stalls (Poisson) and their length.
    """

    def __init__(self, rng: random.Random, *, latency_s: float = 0.004, jitter_s: float = 0.0,
                 loss: float = 0.0, reply_loss: float = 0.0, burst_rate_hz: float = 0.0,
                 burst_ms: float = 40.0) -> None:
        for name, p in (("loss", loss), ("reply_loss", reply_loss)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        self.rng = rng
        self.latency_s, self.jitter_s = float(latency_s), float(jitter_s)
        self.loss, self.reply_loss = float(loss), float(reply_loss)
        self.burst_rate_hz, self.burst_ms = float(burst_rate_hz), float(burst_ms)
        self._last_arrival = -math.inf
        self._stall_start = self._stall_end = math.inf  # no stall drawn until reset()

    def reset(self, now: float) -> None:
        """A fresh connection at ``now``: nothing in flight, the first stall drawn."""
        self._last_arrival = now
        self._stall_start = self._stall_end = math.inf
        if self.burst_rate_hz > 0:
            self._stall_end = now
            self._stall_start = now  # replaced by the first draw
            self._draw_stall()

    def drops_data(self) -> bool:
        """Whether the data report about to be sent is lost (draws only when ``loss`` > 0)."""
        return self.loss > 0 and self.rng.random() < self.loss

    def drops_reply(self) -> bool:
        """Whether the read reply about to be sent is lost (draws only when ``reply_loss`` > 0)."""
        return self.reply_loss > 0 and self.rng.random() < self.reply_loss

    def arrival(self, t_sent: float) -> float:
        """When a report sent at ``t_sent`` reaches the host."""
        arrival = t_sent + self.latency_s
        if self.jitter_s > 0:
            arrival = max(t_sent, arrival + self.rng.gauss(0.0, self.jitter_s))
        if self.burst_rate_hz > 0:
            while arrival >= self._stall_end:
                self._draw_stall()
            if arrival >= self._stall_start:
                arrival = self._stall_end  # held back, then delivered in a burst
        arrival = max(arrival, self._last_arrival + MIN_GAP_S)
        self._last_arrival = arrival
        return arrival

    def _draw_stall(self) -> None:
        """Next stall after the current one (Poisson arrivals, fixed length)."""
        self._stall_start = self._stall_end + self.rng.expovariate(self.burst_rate_hz)
        self._stall_end = self._stall_start + self.burst_ms / 1000.0
