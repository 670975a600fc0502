"""Small helpers shared by subcommands: progress lines on stderr, output files."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable


def progress_printer(what: str) -> Callable[[int, int, str], None]:
    """A progress callback printing ``what i/n item`` lines to stderr (not on stdout: data)."""
    t0 = time.monotonic()

    def report(i: int, n: int, item: str) -> None:
        elapsed = time.monotonic() - t0
        if i >= n:
            print(f"{what}: {n}/{n} done in {elapsed:.1f} s", file=sys.stderr, flush=True)
        else:
            print(f"{what}: {i + 1}/{n} {item} ({elapsed:.1f} s)", file=sys.stderr, flush=True)

    return report
