"""Downloading a URL to a resumable .part file (HTTP Range, validators, retries)."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from http.client import HTTPException
from pathlib import Path
from typing import Any, BinaryIO

import structlog

from wiimocapd import __version__
from wiimocapd.errors import FetchError
from wiimocapd.mocap.common import _CHUNK, FetchLimits, Progress, _describe, _Interrupted

log = structlog.get_logger("wiimocapd.mocap")

# --------------------------------------------------------------------------------------------
# Download


def _part_path(out_dir: Path, url: str) -> Path:
    """The partial download, beside ``out`` and named after both, so a rerun finds it."""
    key = hashlib.sha256(url.encode()).hexdigest()[:12]
    return out_dir.with_name(f".{out_dir.name}.download-{key}.part")


@contextlib.contextmanager
def _locked_part(part: Path, url: str) -> Iterator[BinaryIO]:
    """The ``.part`` file open for appending, locked so two fetches never write it at once."""
    try:
        fh = open(part, "a+b")
    except OSError as err:
        raise FetchError(f"{part}: cannot write: {err.strerror or err}") from err
    with fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FetchError(f"{url}: another wiimocapd mocap fetch is downloading it to "
                             f"{part}") from None
        yield fh


def _remove_part(part: Path) -> None:
    for p in (part, _meta_path(part)):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _meta_path(part: Path) -> Path:
    return part.with_name(part.name + ".json")


def _load_validator(part: Path, url: str) -> str | None:
    """The ETag / Last-Modified a previous run saw for this URL: a partial file is only resumed
    across runs with ``If-Range`` on one of them, so a changed file is never spliced."""
    try:
        with open(_meta_path(part), "rb") as f:
            meta = json.loads(f.read(65536))
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("url") != url:
        return None
    v = meta.get("validator")
    return v if isinstance(v, str) and v and "\n" not in v else None


def _save_validator(part: Path, url: str, validator: str | None) -> None:
    try:
        if validator:
            _meta_path(part).write_text(json.dumps({"url": url, "validator": validator}))
        else:
            with contextlib.suppress(FileNotFoundError):
                _meta_path(part).unlink()
    except OSError as err:
        raise FetchError(f"{part}: cannot write: {err.strerror or err}") from err



def _download(url: str, fh: BinaryIO, part: Path, report: Progress, limits: FetchLimits,
              timeout_s: float, attempts: int, retry_wait_s: float) -> None:
    """Fill ``fh`` (the locked ``.part``) with the body of ``url``, resuming after a break."""
    fh.seek(0, os.SEEK_END)
    have = fh.tell()
    validator = _load_validator(part, url)
    if have and validator is None:  # nothing to prove the partial file is of this version
        fh.truncate(0)
        have = 0
    resumable_here = have > 0  # bytes of this very process need no validator
    failures = 0
    first = True
    while True:
        headers = {"User-Agent": f"wiimocapd/{__version__}"}
        if have and (validator or resumable_here):
            headers["Range"] = f"bytes={have}-"
            if validator:
                headers["If-Range"] = validator
        before = have
        try:
            with urllib.request.urlopen(urllib.request.Request(url, headers=headers),
                                        timeout=timeout_s) as resp:
                first = False
                if resp.status == 206:
                    continues, total = _continuation(resp, have)
                    if not continues:  # some other range: drop it all, ask for the whole file
                        fh.truncate(0)
                        have = before = 0
                        validator, resumable_here = None, False
                        _save_validator(part, url, None)
                        raise _Interrupted("the server sent a range that does not continue "
                                           "the partial file")
                else:
                    if have:
                        log.warning("download_restarted", url=url, had_bytes=have,
                                    reason="the server sent the whole file")
                    fh.truncate(0)
                    have = before = 0
                    total = _content_length(resp)
                if total is not None and total > limits.max_download_bytes:
                    raise FetchError(f"{url}: {total:,} bytes, over the "
                                     f"{limits.max_download_bytes:,}-byte download limit")
                validator = resp.headers.get("ETag") or resp.headers.get("Last-Modified")
                _save_validator(part, url, validator)
                resumable_here = True
                report("download", have, total)
                while chunk := resp.read(_CHUNK):
                    try:
                        fh.write(chunk)
                    except OSError as err:
                        raise FetchError(f"{part}: cannot write: {err.strerror or err}") from err
                    have += len(chunk)
                    if have > limits.max_download_bytes:
                        raise FetchError(f"{url}: more than the "
                                         f"{limits.max_download_bytes:,}-byte download limit")
                    report("download", have, total)
                # http.client's read(n) returns b"" on a connection closed early (no error)
                if total is not None and have < total:
                    raise _Interrupted(f"connection closed at {have:,} of {total:,} bytes")
                if total is not None and have > total:  # cannot happen with http.client
                    raise FetchError(f"{url}: got {have:,} bytes of {total:,}")
                fh.flush()
                report("download", have, have)
                return
        except urllib.error.HTTPError as err:
            if err.code == 416 and have and _complete_by_416(err, have):
                report("download", have, have)
                return
            if err.code == 416:  # our partial file is not a prefix of theirs: start over
                fh.truncate(0)
                have = 0
                _save_validator(part, url, None)
                validator = None
            elif 400 <= err.code < 500 or first:
                raise FetchError(f"{url}: HTTP {err.code} {err.reason}") from None
            error: BaseException = err
        except (urllib.error.URLError, OSError, HTTPException, _Interrupted) as err:
            if first:  # never connected: a wrong or unreachable URL, not a broken download
                reason = err.reason if isinstance(err, urllib.error.URLError) else err
                raise FetchError(f"{url}: cannot download: {reason}") from None
            error = err
        fh.flush()
        failures = 0 if have > before else failures + 1
        if failures >= attempts:
            kept = (f"{have:,} bytes kept in {part}; run again to resume" if have and validator
                    else "run again to retry")
            raise FetchError(f"{url}: download failed {attempts} times in a row "
                             f"({_describe(error)}); {kept}")
        wait = retry_wait_s * 2 ** max(0, failures - 1)
        log.warning("download_interrupted", url=url, at_bytes=have, error=_describe(error),
                    retry_in_s=wait)
        time.sleep(wait)


def _content_length(resp: Any) -> int | None:
    value = resp.headers.get("Content-Length")
    return int(value) if value and value.isdigit() else None


def _continuation(resp: Any, have: int) -> tuple[bool, int | None]:
    """Whether a 206 continues exactly where our file ends (``Content-Range: bytes have-end/
    total``), and the full size when it says."""
    m = re.fullmatch(r"bytes (\d+)-(\d+)/(\d+|\*)", resp.headers.get("Content-Range", ""))
    if not m or int(m.group(1)) != have:
        return False, None
    return True, (int(m.group(3)) if m.group(3) != "*" else None)


def _complete_by_416(err: urllib.error.HTTPError, have: int) -> bool:
    """A 416 to ``Range: bytes=have-`` whose ``Content-Range: bytes */have`` says the partial
    file already is the whole (a run that died after downloading)."""
    value = err.headers.get("Content-Range", "") if err.headers is not None else ""
    m = re.fullmatch(r"bytes \*/(\d+)", value or "")
    return m is not None and int(m.group(1)) == have
