"""Small helpers shared by subcommands: progress lines on stderr, output files."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO


def progress_printer(what: str, stream: TextIO | None = None, *,
                     interval_s: float | None = None,
                     clock: Callable[[], float] = time.monotonic
                     ) -> Callable[[int, int, str], None]:
    """A progress callback ``report(i, n, item)`` for counted work (clips, networks), on stderr
    (stdout is for data). On a terminal one bar redrawn in place (at most every 0.1 s);
    elsewhere (journald, CI, a pipe) the first item, a line every ``interval_s`` (10 s) and the
    closing ``done`` line, so a 10,000-clip build logs a few dozen lines, not 10,000."""
    out = sys.stderr if stream is None else stream
    tty = bool(getattr(out, "isatty", lambda: False)())
    every = interval_s if interval_s is not None else (0.1 if tty else 10.0)
    t0 = clock()
    last = [-math.inf]

    def report(i: int, n: int, item: str) -> None:
        now = clock()
        elapsed = now - t0
        if i >= n:
            line, final = f"{what}: {n}/{n} done in {elapsed:.1f} s", True
        elif i == 0 or now - last[0] >= every:
            frac = (i + 1) / max(n, 1)
            bar = "#" * int(frac * 20) + "." * (20 - int(frac * 20))
            line, final = f"{what} [{bar}] {i + 1}/{n} {item} ({elapsed:.1f} s)", False
        else:
            return
        last[0] = now
        if tty:
            out.write("\r\x1b[K" + line + ("\n" if final else ""))
        else:
            out.write(line + "\n")
        out.flush()

    return report


class ProgressBar:
    """A byte-counting progress bar on stderr for long work with stages (download, unpack).

    Call it as ``bar(stage, done, total)`` (``total`` None while unknown). On a terminal each stage
    is one line redrawn in place at most every ``interval_s`` (0.1 s); elsewhere (journald, CI, a
    pipe) a plain line when a stage starts, every ``interval_s`` (10 s) and when it ends, so logs
    stay short. A stage ends when ``done`` reaches ``total``, a new stage starts, or on
    :meth:`close`; the closing line gives its size and time.
    """

    def __init__(self, stream: TextIO | None = None, *, interval_s: float | None = None,
                 width: int = 24, clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if interval_s is not None else (0.1 if self.tty else 10.0)
        self.width, self.clock = width, clock
        self.stage: str | None = None
        self.ended = False
        self.done = 0
        self.total: int | None = None
        self.t0 = self.t_drawn = 0.0

    def __call__(self, stage: str, done: int, total: int | None) -> None:
        now = self.clock()
        if stage != self.stage or (self.ended and done < self.done):
            self.close()
            self.stage, self.ended, self.t0, self.t_drawn = stage, False, now, -math.inf
        elif self.ended:
            return  # a repeated closing call
        self.done, self.total = done, total
        if total is not None and done >= total:
            self.close()
        elif now - self.t_drawn >= self.interval_s:
            self.t_drawn = now
            self._emit(self._bar_line(now), final=False)

    def close(self) -> None:
        """End the current stage with its summary line."""
        if self.stage is None or self.ended:
            return
        self.ended = True
        elapsed = self.clock() - self.t0
        self._emit(f"{self.stage}: {_mb(self.done)} MB in {elapsed:.1f} s", final=True)

    def _bar_line(self, now: float) -> str:
        elapsed = now - self.t0
        rate = f"{_mb(self.done / elapsed)} MB/s" if elapsed > 0.05 else ""
        if not self.total:
            return f"{self.stage} {_mb(self.done)} MB {rate}".rstrip()
        frac = min(self.done / self.total, 1.0)
        filled = int(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        return (f"{self.stage} [{bar}] {frac:4.0%} {_mb(self.done)}/{_mb(self.total)} MB "
                f"{rate}").rstrip()

    def _emit(self, line: str, *, final: bool) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K" + line + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _mb(n_bytes: float) -> str:
    return f"{n_bytes / 1e6:.1f}"
