"""OSC 1.0 encoding (Open Sound Control, opensoundcontrol.stanford.edu/spec-1_0): bytes only.

The outputs for VMC and VRChat send a few dozen small messages per frame. They need four
argument types (int32, float32, string, and the time tag of a bundle), so the encoder is these
few lines rather than a dependency; the tests decode every packet with python-osc's parser, an
independent implementation. Pure: no sockets, no clocks.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from typing import Final

MAX_DATAGRAM: Final = 1400
"""Largest packet we send: below the common 1,500-byte Ethernet MTU minus IP/UDP headers, so a
bundle is never fragmented (a lost fragment loses the whole datagram)."""

IMMEDIATELY: Final = 1
"""The OSC time tag meaning "now" (64-bit NTP format 0x0000000000000001)."""

_BUNDLE_HEAD: Final = b"#bundle\x00"

OscArg = int | float | str | bool


class OscError(ValueError):
    """An argument OSC cannot carry, or a message larger than one datagram."""


def _padded(raw: bytes) -> bytes:
    """An OSC-string: the bytes, a NUL, then NULs up to a multiple of 4."""
    return raw + b"\x00" * (4 - len(raw) % 4)


def message(address: str, *args: OscArg) -> bytes:
    """One OSC message: address pattern, type tag string, arguments (big-endian, 4-aligned).

    ``bool`` becomes ``T``/``F``, ``int`` int32 (``i``), ``float`` float32 (``f``), ``str``
    an OSC-string (``s``, ASCII or UTF-8 without NUL).
    """
    if not address.startswith("/") or "\x00" in address:
        raise OscError(f"OSC address must start with '/' and hold no NUL: {address!r}")
    tags = [","]
    payload = []
    for arg in args:
        if isinstance(arg, bool):
            tags.append("T" if arg else "F")
        elif isinstance(arg, int):
            if not -(1 << 31) <= arg < (1 << 31):
                raise OscError(f"{address}: int {arg} does not fit int32")
            tags.append("i")
            payload.append(struct.pack(">i", arg))
        elif isinstance(arg, float):
            if not math.isfinite(arg):
                raise OscError(f"{address}: float {arg} is not finite")
            tags.append("f")
            payload.append(struct.pack(">f", arg))
        elif isinstance(arg, str):
            raw = arg.encode("utf-8")
            if b"\x00" in raw:
                raise OscError(f"{address}: string argument holds a NUL")
            tags.append("s")
            payload.append(_padded(raw))
        else:
            raise OscError(f"{address}: cannot send {type(arg).__name__} over OSC")
    return _padded(address.encode("ascii")) + _padded("".join(tags).encode("ascii")) \
        + b"".join(payload)


def bundle(elements: Iterable[bytes], timetag: int = IMMEDIATELY) -> bytes:
    """An OSC bundle of encoded messages (or bundles): ``#bundle``, time tag, size-prefixed."""
    parts = [_BUNDLE_HEAD, struct.pack(">Q", timetag)]
    for e in elements:
        parts.append(struct.pack(">i", len(e)))
        parts.append(e)
    return b"".join(parts)


def bundles(messages: Sequence[bytes], max_bytes: int = MAX_DATAGRAM,
            timetag: int = IMMEDIATELY) -> list[bytes]:
    """Messages packed, in order, into as few bundles of at most ``max_bytes`` as they fit.

    One frame of VMC bones is ~1.3 kB, so a frame is usually one or two datagrams; receivers
    apply each bundle's messages as they come, so the order (status first, bones after) holds.
    """
    head = len(_BUNDLE_HEAD) + 8
    out: list[bytes] = []
    current: list[bytes] = []
    size = head
    for m in messages:
        need = 4 + len(m)
        if head + need > max_bytes:
            raise OscError(f"an OSC message of {len(m)} bytes does not fit a {max_bytes}-byte "
                           f"datagram")
        if size + need > max_bytes:
            out.append(bundle(current, timetag))
            current, size = [], head
        current.append(m)
        size += need
    if current:
        out.append(bundle(current, timetag))
    return out


def timetag_from_unix(t: float) -> int:
    """A Unix time in seconds as an OSC (NTP) time tag: seconds since 1900, 32.32 fixed point."""
    ntp = t + 2_208_988_800.0
    seconds = int(ntp)
    fraction = int((ntp - seconds) * (1 << 32)) & 0xFFFF_FFFF
    return (seconds << 32) | fraction
