"""The staging folder beside out and the final rename: a failed fetch leaves out as it was."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

import structlog

from wiimocapd.errors import FetchError
from wiimocapd.mocap.common import _LICENSE_HEADING, LICENSE_FILE, MANIFEST
from wiimocapd.mocap.writer import _OutputError

log = structlog.get_logger("wiimocapd.mocap")

# --------------------------------------------------------------------------------------------
# Staging and the final move


def _check_replaceable(out_dir: Path) -> None:
    """``out`` may be absent, empty, or an earlier fetch (only our files in it); never a folder
    that holds anything else, which replacing would destroy."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise FetchError(f"{out_dir}: exists and is not a folder")
    try:
        entries = list(out_dir.iterdir())
    except OSError as err:
        raise FetchError(f"{out_dir}: cannot read: {err.strerror or err}") from err
    if not entries:
        return
    ours = {MANIFEST, LICENSE_FILE}
    foreign = [e.name for e in entries
               if not (e.is_file() and not e.is_symlink()
                       and (e.name in ours or e.name.lower().endswith(".bvh")))]
    if not foreign and _has_our_license(out_dir / LICENSE_FILE):
        return
    raise FetchError(f"{out_dir}: not empty and not written by `wiimocapd mocap fetch`; "
                     f"give an empty or new --out (nothing was changed)")


def _has_our_license(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.readline().rstrip("\n") == _LICENSE_HEADING
    except OSError:
        return False


@contextlib.contextmanager
def _staging(out_dir: Path) -> Iterator[Path]:
    """A new hidden folder beside ``out`` (same file system, so the final rename is atomic),
    created with the umask's permissions like any folder the user makes, and locked while we
    use it: a later run removes the ones whose process was killed (``_sweep_stale``)."""
    for _ in range(100):
        path = out_dir.with_name(f".{out_dir.name}.{secrets.token_hex(4)}.tmp")
        try:
            path.mkdir()
            break
        except FileExistsError:
            continue
        except OSError as err:
            raise _OutputError(f"{out_dir.parent}: cannot write: {err.strerror or err}") from err
    else:
        raise _OutputError(f"{out_dir.parent}: cannot create a staging folder")
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield path
    finally:
        os.close(fd)


def _sweep_stale(out_dir: Path) -> None:
    """Remove staging folders beside ``out`` left by a run that was killed (nobody holds their
    lock) and old fetches a killed run had renamed aside."""
    pattern = re.compile(re.escape(f".{out_dir.name}.") + r"[0-9a-f]{8}\.(tmp|old)\Z")
    with contextlib.suppress(OSError):
        for p in out_dir.parent.iterdir():
            if not pattern.match(p.name) or p.is_symlink() or not p.is_dir():
                continue
            try:
                fd = os.open(p, os.O_RDONLY | os.O_DIRECTORY)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue  # a fetch running now
            else:
                shutil.rmtree(p, ignore_errors=True)
                log.info("stale_staging_removed", path=str(p))
            finally:
                os.close(fd)


def _replace_dir(staging: Path, out_dir: Path) -> None:
    """Move the finished staging folder to ``out``: one rename when ``out`` is absent or empty;
    else the old fetch is renamed aside first and deleted after (restored if the move fails)."""
    try:
        if out_dir.exists() and any(out_dir.iterdir()):
            try:
                _check_replaceable(out_dir)  # it may have changed while we worked
            except FetchError as err:
                raise _OutputError(str(err)) from None
            old = staging.with_name(staging.name[:-len(".tmp")] + ".old")
            os.rename(out_dir, old)
            try:
                os.rename(staging, out_dir)
            except OSError:
                os.rename(old, out_dir)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(staging, out_dir)
    except OSError as err:
        raise _OutputError(f"{out_dir}: cannot move the clips into place: "
                         f"{err.strerror or err}") from err
