"""Named impairments of the simulated Bluetooth link: the one table capture and synthesis share.

Each profile is a set of :class:`~wiimocapd.transports.simulated.SimulatedWiimote` keyword
arguments. ``capture``/``record``/``run --simulate`` use a profile as it is; offline synthesis
(``synthesis.profiles``) takes its link half from here and replaces ``noise_raw`` (count noise
standing in for a sensor) by its own sensor error model.

Report rate: a Wii Remote in continuous reporting mode sends every 10 ms (100 Hz) whatever the
radio does; a congested band loses and delays reports (``loss``, ``burst_*``), it does not slow
the device's clock, so every profile keeps the default 100 Hz.
"""

from __future__ import annotations

from typing import Final

LINK_PROFILES: Final[dict[str, dict[str, float]]] = {
    # An ideal link: only the hardware's own 10-bit quantisation remains.
    "clean": {},
    # A worn remote over a PC Bluetooth stack: jitter 2 ms, 2 % loss, a 50 ms stall every ~5 s,
    # rare spikes (docs/sensors.md).
    "realistic": {"jitter_s": 0.002, "loss": 0.02, "burst_rate_hz": 0.2, "burst_ms": 50.0,
                  "spike_rate": 2e-4, "noise_raw": 0.5},
    # A bad day: a congested 2.4 GHz band, and a loose Nunchuk plug (2 % of writes to it
    # refused, half inserted for 0.5 s).
    "harsh": {"jitter_s": 0.004, "loss": 0.08, "burst_rate_hz": 0.5, "burst_ms": 120.0,
              "spike_rate": 1e-3, "reply_loss": 0.05, "noise_raw": 1.0,
              "ext_nack_rate": 0.02, "ext_settle_s": 0.5},
}
#: A third-party remote on the realistic link: every input report zero-padded to 22 bytes
#: (clones and some stacks hand out full-size buffers; PROTOCOL §1.10, §7, docs/sources.md).
LINK_PROFILES["clone"] = {**LINK_PROFILES["realistic"], "pad_reports_to": 22}

#: Names the command line also accepts: ``ideal`` is what capture called ``clean`` before the
#: two tables became one.
LINK_PROFILE_ALIASES: Final = {"ideal": "clean"}

#: Every name a ``--profile`` of the simulating commands accepts.
LINK_PROFILE_NAMES: Final = (*LINK_PROFILES, *LINK_PROFILE_ALIASES)


def link_profile(name: str) -> dict[str, float]:
    """The SimulatedWiimote keyword arguments of a named profile (a copy)."""
    key = LINK_PROFILE_ALIASES.get(name, name)
    if key not in LINK_PROFILES:
        raise ValueError(f"unknown link profile {name!r}; known: {', '.join(LINK_PROFILE_NAMES)}")
    return dict(LINK_PROFILES[key])
