"""The hid-recorder text format (hid-tools 0.12): strict parser and streaming writer.

A file holds one header per device and then timestamped input reports::

    # comments anywhere
    D: 0                                  # switches the current device (headers and events)
    R: 217 05 01 09 05 ...                # report descriptor: length, then hex bytes
    N: Nintendo RVL-CNT-01                # name
    P: 00:1f:32:00:00:01                  # phys (optional)
    I: 5 057e 0306                        # bus, vendor, product (hex)
    E: 000001.000002 22 35 00 ...         # sec.usec, length, hex bytes ([report_id, payload...])

This is what ``hidtools.hidraw.HidrawDevice.dump`` writes and ``hidtools.cli.replay.HIDReplay``
reads (both read in hid-tools 0.12). hid-tools' replay reads every header in a first pass and the
events in a second one, so ``D:`` switches among events are fine for it.

Events are kept packed (:class:`EventTable`, ~40 bytes per report instead of ~300 as objects):
an hour of four remotes is 1.4 million lines, and a recording must not cost several times its
size in memory. A line is read at most :data:`MAX_LINE_CHARS` characters long.
"""

from __future__ import annotations

import re
from array import array
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path
from typing import TextIO, overload

from wiimocapd.errors import RecordingError
from wiimocapd.transports.base import DeviceInfo


def _load_rdesc_raw() -> bytes:
    """Read the packaged descriptor at import (a tiny file that keeps the bytes out of code)."""
    text = (resources.files("wiimocapd") / "data" / "wiimote_rdesc.hex").read_text("ascii")
    return bytes.fromhex(text)


#: The Wii Remote's HID report descriptor exactly as dumped by xwiimote (doc/rdesc.dump, 218 bytes,
#: MIT licence: data/LICENSE-xwiimote-MIT.txt), including the trailing 0x00 pad byte.
WIIMOTE_RDESC_RAW: bytes = _load_rdesc_raw()

#: The descriptor as hid-recorder writes it: hid-tools re-serialises the parsed descriptor, which
#: drops the trailing 0x00 (217 bytes), and hid-replay asserts ``len(parsed) == R: length``. Using
#: the raw 218 bytes would make hid-replay reject our files.
WIIMOTE_RDESC: bytes = (
    WIIMOTE_RDESC_RAW[:-1] if WIIMOTE_RDESC_RAW.endswith(b"\x00") else WIIMOTE_RDESC_RAW
)

# Structured comment carrying DeviceInfo.serial (the Bluetooth address), which the hid-recorder
# format has no field for; hid-tools skips it like any other comment.
_SERIAL_COMMENT = "uniq: "

_HEX_BYTE = re.compile(r"[0-9a-fA-F]{1,2}\Z")
_INT = re.compile(r"[0-9]{1,9}\Z")
_HEX_INT = re.compile(r"[0-9a-fA-F]{1,8}\Z")
_TIMESTAMP = re.compile(r"([0-9]+)\.([0-9]{6})\Z")
#: Seconds of a timestamp: 10 digits are 300 years; more is not a time a recorder writes.
MAX_SECONDS_DIGITS = 10
#: Longest line read (an R: line of the largest HID descriptor, 4096 bytes, is ~12,300).
MAX_LINE_CHARS = 64 * 1024
#: Bytes in one report or descriptor (hidraw's HID_MAX_BUFFER_SIZE is 16 KiB).
MAX_REPORT_BYTES = 16 * 1024
#: ``D:`` indices a file may use.
MAX_DEVICES = 64
#: Reports a file may hold: 14 hours of four remotes at 100 Hz (~0.8 GB in memory).
MAX_EVENTS = 20_000_000


@dataclass
class RecordedDevice:
    """One device header of a recording (``D:`` index with its R/N/P/I lines)."""

    index: int
    info: DeviceInfo
    rdesc: bytes
    phys: str = ""
    line: int = 0
    """Line of the device's first header line (for messages about it)."""


@dataclass
class RecordedEvent:
    """One ``E:`` line: an input report of ``device`` at recording time ``t`` (seconds)."""

    device: int
    t: float
    data: bytes
    line: int = 0


class EventTable(Sequence[RecordedEvent]):
    """Events in file order, packed in flat arrays; items are built as they are read."""

    def __init__(self) -> None:
        self._device = array("H")
        self._t = array("d")
        self._line = array("L")
        self._end = array("Q")
        self._data = bytearray()
        self._by_device: dict[int, array[int]] | None = None

    def append(self, device: int, t: float, data: bytes, line: int) -> None:
        """Add one event at the end."""
        self._device.append(device)
        self._t.append(t)
        self._line.append(line)
        self._data += data
        self._end.append(len(self._data))
        self._by_device = None

    def __len__(self) -> int:
        return len(self._t)

    def _event(self, i: int) -> RecordedEvent:
        start = self._end[i - 1] if i else 0
        return RecordedEvent(self._device[i], self._t[i], bytes(self._data[start:self._end[i]]),
                             self._line[i])

    @overload
    def __getitem__(self, i: int) -> RecordedEvent: ...

    @overload
    def __getitem__(self, i: slice) -> list[RecordedEvent]: ...

    def __getitem__(self, i: int | slice) -> RecordedEvent | list[RecordedEvent]:
        if isinstance(i, slice):
            return [self._event(k) for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(i)
        return self._event(i % n)

    def __iter__(self) -> Iterator[RecordedEvent]:
        return (self._event(i) for i in range(len(self)))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Sequence):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other, strict=True))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def _indices(self, device: int) -> array[int]:
        """Positions of one device's events (an index per device, built on first use)."""
        if self._by_device is None:
            by: dict[int, array[int]] = {}
            for i, d in enumerate(self._device):
                by.setdefault(d, array("L")).append(i)
            self._by_device = by
        return self._by_device.get(device, array("L"))

    def of_device(self, device: int) -> Iterator[RecordedEvent]:
        """Events of one device, in order."""
        return (self._event(i) for i in self._indices(device))

    def times_and_data(self, device: int) -> Iterator[tuple[float, bytes]]:
        """``(t, data)`` of one device's events, in order: what a replay reads, without an
        event object per report."""
        t, end, data = self._t, self._end, self._data
        for i in self._indices(device):
            yield t[i], bytes(data[end[i - 1] if i else 0:end[i]])

    def times(self) -> array[float]:
        """Every event's time, in file order (a view on the packed column: do not modify)."""
        return self._t


@dataclass
class Recording:
    """A parsed recording: devices by index order, events in file order, comment texts."""

    devices: list[RecordedDevice]
    events: Sequence[RecordedEvent]
    comments: list[str] = field(default_factory=list)
    path: str = "<recording>"

    def device(self, index: int) -> RecordedDevice:
        """The device declared as ``D: index`` (KeyError if absent)."""
        for dev in self.devices:
            if dev.index == index:
                return dev
        raise KeyError(index)

    def reports_of(self, index: int) -> Iterator[tuple[float, bytes]]:
        """``(t, data)`` of one device's events, in file (= time) order."""
        if isinstance(self.events, EventTable):
            return self.events.times_and_data(index)
        return ((e.t, e.data) for e in self.events if e.device == index)

    def events_of(self, index: int) -> Iterator[RecordedEvent]:
        """Events of one device, in file (= time) order."""
        if isinstance(self.events, EventTable):
            return self.events.of_device(index)
        return (e for e in self.events if e.device == index)

    def check_replayable(self) -> None:
        """RecordingError unless there is something to replay: Wii Remote reports spanning
        time. A file that is empty, only comments, or all one instant replays as 0-1 frames,
        which is never what was meant."""
        if not self.events:
            raise RecordingError("no input reports (E: lines) to replay", self.path,
                                 max(0, self.devices[-1].line if self.devices else 0))
        times = self.events.times() if isinstance(self.events, EventTable) else \
            [e.t for e in self.events]
        first, last = min(times), max(times)
        if last <= first:
            raise RecordingError(f"every report is at the same time ({first:.6f} s): no time "
                                 f"span to replay", self.path, self.events[0].line)


@dataclass
class _Header:
    """Header fields of one device while parsing; becomes a RecordedDevice at the end."""

    rdesc: bytes | None = None
    name: str | None = None
    phys: str | None = None
    ids: tuple[int, int, int] | None = None
    serial: str = ""
    line: int = 0
    has_events: bool = False
    last_t: float = float("-inf")


def _parse_hex_bytes(tokens: list[str], what: str, path: str, line: int) -> bytes:
    """Hex tokens → bytes, naming the first bad token (hid-recorder writes 2-digit lower-case)."""
    for tok in tokens:
        if not _HEX_BYTE.match(tok):
            raise RecordingError(f"{what} expected hex bytes, got {tok[:20]!r}", path, line)
    return bytes(int(tok, 16) for tok in tokens)


def _parse_length(tok: str | None, what: str, path: str, line: int) -> int:
    """A decimal length field, at most :data:`MAX_REPORT_BYTES`."""
    if tok is None or not _INT.match(tok):
        shown = tok if tok is None else tok[:20]
        raise RecordingError(f"{what} expected a decimal length, got {shown!r}", path, line)
    if int(tok) > MAX_REPORT_BYTES:
        raise RecordingError(f"{what} length {tok} is more than a HID report or descriptor "
                             f"can be ({MAX_REPORT_BYTES})", path, line)
    return int(tok)


def parse_recording(lines: Iterable[str], path: str = "<recording>") -> Recording:
    """Parse hid-recorder text strictly: any malformed line raises RecordingError ``path:line:``.

    Blank lines, ``#`` comments, surrounding whitespace and CRLF are tolerated. Header lines before
    any ``D:`` belong to device 0 (single-device hid-recorder files have no ``D:`` line). A device
    needs ``R:`` and ``I:`` before its first event; ``N:``/``P:`` are optional. Timestamps must not
    decrease within one device (equal is fine); devices may interleave freely.
    """
    headers: dict[int, _Header] = {}
    events = EventTable()
    comments: list[str] = []
    comment_chars = 0
    current = 0
    lineno = 0
    for lineno, raw_line in enumerate(lines, start=1):
        if not isinstance(raw_line, str):
            kind = type(raw_line).__name__
            raise RecordingError(f"expected a text line, got {kind}", path, lineno)
        if len(raw_line) > MAX_LINE_CHARS:
            raise RecordingError(f"line longer than {MAX_LINE_CHARS} characters", path, lineno)
        text = raw_line.strip()
        if not text:
            continue
        if text.startswith("#"):
            body = text[1:].strip()
            comment_chars += len(body)
            if comment_chars < MAX_LINE_CHARS * 16:  # kept for inspect; a flood is only read
                comments.append(body)
            if body.startswith(_SERIAL_COMMENT):
                hdr = headers.setdefault(current, _Header(line=lineno))
                if not hdr.has_events:
                    hdr.serial = body[len(_SERIAL_COMMENT) :].strip()
            continue
        prefix, sep, rest = text.partition(":")
        if not sep or prefix not in ("D", "R", "N", "P", "I", "E"):
            raise RecordingError(
                f"expected a line starting with D:, R:, N:, P:, I:, E: or #, got {text[:20]!r}",
                path,
                lineno,
            )
        rest = rest.strip()
        if prefix == "D":
            if not _INT.match(rest) or int(rest) >= MAX_DEVICES:
                raise RecordingError(f"D: expected a device index 0..{MAX_DEVICES - 1}, got "
                                     f"{rest[:20]!r}", path, lineno)
            current = int(rest)
            headers.setdefault(current, _Header(line=lineno))
            continue
        if prefix == "E":
            if len(events) >= MAX_EVENTS:
                raise RecordingError(f"more than {MAX_EVENTS} reports: split the recording",
                                     path, lineno)
            t, data = _parse_event(rest, current, headers, path, lineno)
            events.append(current, t, data, lineno)
            continue
        hdr = headers.setdefault(current, _Header(line=lineno))
        if hdr.has_events:
            raise RecordingError(
                f"{prefix}: header line for device {current} after its events", path, lineno
            )
        _parse_header_line(prefix, rest, hdr, current, path, lineno)

    devices = []
    for index in sorted(headers):
        hdr = headers[index]
        if hdr.rdesc is None or hdr.ids is None:
            # hid-replay would crash on such a device (its I: info is None), so reject it
            missing = "R:" if hdr.rdesc is None else "I:"
            raise RecordingError(f"device {index} has no {missing} line", path, hdr.line)
        bus, vid, pid = hdr.ids
        info = DeviceInfo(
            name=hdr.name or "",
            vendor_id=vid,
            product_id=pid,
            bus=bus,
            serial=hdr.serial,
            path=f"replay:{path}#{index}",
        )
        devices.append(RecordedDevice(index, info, hdr.rdesc, hdr.phys or "", hdr.line))
    return Recording(devices, events, comments, path)


def _parse_header_line(
    prefix: str, rest: str, hdr: _Header, index: int, path: str, line: int
) -> None:
    """Fill one R/N/P/I field of ``hdr``; a repeated field is an error."""
    attr = {"R": "rdesc", "N": "name", "P": "phys", "I": "ids"}[prefix]
    if getattr(hdr, attr) is not None:
        raise RecordingError(f"{prefix}: duplicate line for device {index}", path, line)
    if prefix == "N":
        hdr.name = rest
    elif prefix == "P":
        hdr.phys = rest
    elif prefix == "R":
        tokens = rest.split()
        length = _parse_length(tokens[0] if tokens else None, "R:", path, line)
        data = _parse_hex_bytes(tokens[1:], "R:", path, line)
        if len(data) != length:
            raise RecordingError(
                f"R: length field says {length} bytes, line has {len(data)}", path, line
            )
        hdr.rdesc = data
    else:  # "I"
        tokens = rest.split()
        if len(tokens) != 3 or not all(_HEX_INT.match(t) for t in tokens):
            raise RecordingError(
                f"I: expected '<bus hex> <vendor hex> <product hex>', got {rest!r}", path, line
            )
        bus, vid, pid = (int(t, 16) for t in tokens)
        if vid > 0xFFFF or pid > 0xFFFF or bus > 0xFFFF:
            raise RecordingError(f"I: ids must fit 16 bits, got {rest!r}", path, line)
        hdr.ids = (bus, vid, pid)


def _parse_event(
    rest: str, current: int, headers: dict[int, _Header], path: str, line: int
) -> tuple[float, bytes]:
    """Parse the part after ``E:`` into (time, data); checks the device is declared and time
    does not go back."""
    tokens = rest.split()
    if not tokens:
        raise RecordingError("E: expected '<sec>.<usec> <len> <hex bytes>'", path, line)
    m = _TIMESTAMP.match(tokens[0])
    if m is None:
        # hid-replay reads usec as an integer, so "1.5" would mean 5 µs there: insist on 6 digits
        raise RecordingError(
            f"E: expected a timestamp <sec>.<6-digit usec>, got {tokens[0][:40]!r}", path, line
        )
    if len(m.group(1)) > MAX_SECONDS_DIGITS:
        raise RecordingError(f"E: timestamp of {len(m.group(1))} digits before the point: not "
                             f"a recording time (at most {MAX_SECONDS_DIGITS})", path, line)
    t = int(m.group(1)) + int(m.group(2)) / 1_000_000
    length = _parse_length(tokens[1] if len(tokens) > 1 else None, "E:", path, line)
    data = _parse_hex_bytes(tokens[2:], "E:", path, line)
    if len(data) != length:
        raise RecordingError(
            f"E: length field says {length} bytes, line has {len(data)}", path, line
        )
    if length == 0:
        raise RecordingError("E: expected at least one byte (the report id)", path, line)
    hdr = headers.get(current)
    if hdr is None or hdr.rdesc is None or hdr.ids is None:
        raise RecordingError(
            f"E: event for undeclared device {current} (needs R: and I: lines first)", path, line
        )
    if t < hdr.last_t:
        raise RecordingError(
            f"E: timestamp {tokens[0]} goes back in time for device {current} "
            f"(previous {hdr.last_t:.6f})",
            path,
            line,
        )
    hdr.has_events = True
    hdr.last_t = t
    return t, data


def _bounded_lines(f: TextIO) -> Iterator[str]:
    """Lines of ``f``, none read further than :data:`MAX_LINE_CHARS` (+1, so that the parser
    sees it is too long) however long it is in the file."""
    while line := f.readline(MAX_LINE_CHARS + 1):
        yield line
        if len(line) > MAX_LINE_CHARS:
            return


def read_recording(path: str | Path) -> Recording:
    """Read and parse a recording file; OSError and undecodable text become RecordingError."""
    name = str(path)
    try:
        with open(path, encoding="utf-8", newline=None) as f:
            return parse_recording(_bounded_lines(f), name)
    except OSError as err:
        raise RecordingError(f"cannot read recording: {err.strerror or err}", name, 0) from err
    except UnicodeDecodeError as err:
        raise RecordingError(f"not a text file: {err.reason}", name, 0) from err


class RecordingWriter:
    """Writes hid-recorder text that both ``parse_recording`` and hid-tools' hid-replay read.

    Lines are streamed, so a crash loses little: the ``#`` header and the devices added so far are
    written at the first event (or at ``close``); a device added later gets its header where it is
    added (fine for hid-replay, whose first pass reads every header). Timestamps are relative to
    ``t0``, by default the first event's ``t``, as hid-recorder does.
    """

    def __init__(
        self,
        fileobj: TextIO,
        *,
        t0: float | None = None,
        generator: str = "wiimocapd",
        description: str = "",
        created: datetime | None | bool = None,
    ) -> None:
        self.fileobj = fileobj
        self.t0 = t0
        self.generator = generator
        self.description = description
        self.created = created
        self._devices: list[tuple[DeviceInfo, bytes, str]] = []
        self._last_t: list[float] = []
        self._pending_comments: list[str] = []
        self._started = False
        self._current = 0  # the device a reader assumes before any "D:" line
        self._closed = False

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_device(self, info: DeviceInfo, rdesc: bytes = WIIMOTE_RDESC, phys: str = "") -> int:
        """Declare a device; returns its ``D:`` index for ``write_event``."""
        self._check_open()
        if "\n" in info.name or "\n" in phys or "\n" in info.serial:
            raise ValueError("device name, phys and serial must be single-line")
        index = len(self._devices)
        self._devices.append((info, bytes(rdesc), phys))
        self._last_t.append(float("-inf"))
        if self._started:
            self._write_device(index)
        return index

    def comment(self, text: str) -> None:
        """Add ``# text`` lines at the current position (before the next event)."""
        self._check_open()
        lines = [f"# {line}".rstrip() for line in str(text).splitlines() or [""]]
        if self._started:
            self.fileobj.write("\n".join(lines) + "\n")
        else:
            self._pending_comments.extend(lines)

    def write_event(self, device: int, t: float, data: bytes) -> None:
        """Append one input report of ``device`` that arrived at ``t`` (seconds, any clock)."""
        self._check_open()
        if not 0 <= device < len(self._devices):
            raise ValueError(f"device {device} was not added (have {len(self._devices)})")
        if not data:
            raise ValueError("an event needs at least the report id byte")
        if t < self._last_t[device]:
            raise ValueError(
                f"device {device}: t={t} is before its previous event t={self._last_t[device]}"
            )
        if self.t0 is None:
            self.t0 = t
        if t < self.t0:
            raise ValueError(f"t={t} precedes the recording start t0={self.t0}; pass t0=")
        if not self._started:
            self._start()
        self._last_t[device] = t
        usec_total = round((t - self.t0) * 1_000_000)
        sec, usec = divmod(usec_total, 1_000_000)
        out = self.fileobj
        if self._current != device:
            out.write(f"D: {device}\n")
            self._current = device
        out.write(f"E: {sec:06d}.{usec:06d} {len(data)} {bytes(data).hex(' ')}\n")

    def close(self) -> None:
        """Write whatever is still buffered (header of an empty recording) and flush."""
        if self._closed:
            return
        if not self._started:
            self._start()
        self.fileobj.flush()
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("RecordingWriter is closed")

    def _start(self) -> None:
        """Write the ``#`` header and every device declared so far."""
        self._started = True
        created = self.created
        out = self.fileobj
        out.write(f"# {self.generator} recording in hid-recorder format (hid-tools 0.12)\n")
        if created is not False:  # False: leave the date out (reproducible synthetic files)
            when = created if isinstance(created, datetime) else datetime.now(timezone.utc)
            out.write(f"# created {when.isoformat(timespec='seconds')}\n")
        since = "the first event" if self.t0 is None else "the start of the session"
        out.write(f"# E: times are seconds since {since}; data = [report_id, payload...]\n")
        out.write("# input reports only: output reports sent to the devices are not recorded\n")
        for line in self.description.splitlines():
            out.write(f"# {line}".rstrip() + "\n")
        for index, (info, _rdesc, _phys) in enumerate(self._devices):
            out.write(f"# device {index}: {info.name} serial {info.serial or '?'}\n")
        for line in self._pending_comments:
            out.write(line + "\n")
        self._pending_comments.clear()
        for index in range(len(self._devices)):
            self._write_device(index)

    def _write_device(self, index: int) -> None:
        """One device header in hid-recorder's order (R, N, I).

        Like hid-recorder, a ``D:`` line is written only where the device changes, and device 0
        starts without one, so a single-device file has no ``D:`` line at all: hid-tools 0.12's
        ``inject_events`` does not strip its lines and cannot parse any ``D:`` line that ends
        in a newline.
        """
        info, rdesc, phys = self._devices[index]
        out = self.fileobj
        if index != self._current:
            out.write(f"D: {index}\n")
            self._current = index
        if info.serial:
            out.write(f"# {_SERIAL_COMMENT}{info.serial}\n")
        out.write(f"R: {len(rdesc)} {rdesc.hex(' ')}\n")
        out.write(f"N: {info.name}\n")
        if phys:
            out.write(f"P: {phys}\n")
        out.write(f"I: {info.bus:x} {info.vendor_id:04x} {info.product_id:04x}\n")
