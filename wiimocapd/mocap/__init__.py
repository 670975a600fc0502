"""The training motion: fetch BVH clips from the dataset archive, a local archive or a folder.

:func:`fetch_mocap` is what ``wiimocapd mocap fetch`` runs and what build tools call. It keeps
only the ``*.bvh`` members, written flat under their own names, plus an ``MD5SUMS`` manifest
(``md5sum -c`` format) and ``LICENSE.md`` (attribution and licence). Everything is written into a
staging folder beside ``out`` and renamed into place at the end, so a failure leaves ``out`` as it
was. Archives are untrusted input: members that point outside the archive, links posing as clips,
oversized members or headers, decompression bombs and absurd member counts are refused with one
:class:`~wiimocapd.errors.FetchError` line naming the source. A URL is downloaded to a ``.part``
file beside ``out`` that survives an interrupted run and is resumed with an HTTP Range request
(restarted from zero when the server ignores Range or the file changed).
"""

from __future__ import annotations

import os
import shutil
import stat
from collections.abc import Mapping
from pathlib import Path

import structlog

from wiimocapd.errors import FetchError
from wiimocapd.mocap.archives import _archive_kind, _copy_folder, _is_url, _unpack_tar, _unpack_zip
from wiimocapd.mocap.common import (
    _ARCHIVE_ERRORS,
    _MAX_MANIFEST_BYTES,
    DATASET_ATTRIBUTION,
    DATASET_COMMIT,
    DATASET_LICENSE,
    DATASET_LICENSE_URL,
    DATASET_PAPER,
    DATASET_REPOSITORY,
    DEFAULT_SOURCE,
    LICENSE_FILE,
    MANIFEST,
    FetchLimits,
    Progress,
    _describe,
    _md5_file,
    _parse_manifest,
    _read_bounded,
)
from wiimocapd.mocap.download import (
    _download,
    _load_validator,
    _locked_part,
    _part_path,
    _remove_part,
)
from wiimocapd.mocap.staging import _check_replaceable, _replace_dir, _staging, _sweep_stale
from wiimocapd.mocap.writer import _ClipWriter, _OutputError

log = structlog.get_logger("wiimocapd.mocap")

__all__ = ["DATASET_ATTRIBUTION", "DATASET_COMMIT", "DATASET_LICENSE", "DATASET_LICENSE_URL",
           "DATASET_PAPER", "DATASET_REPOSITORY", "DEFAULT_SOURCE", "LICENSE_FILE", "MANIFEST",
           "FetchLimits", "Progress", "default_mocap_dir", "fetch_mocap", "verify_mocap"]


def default_mocap_dir(environ: Mapping[str, str] | None = None) -> Path:
    """``$XDG_CACHE_HOME/wiimocapd/mocap``, else ``~/.cache/wiimocapd/mocap`` (XDG base dirs:
    a relative ``XDG_CACHE_HOME`` is invalid and ignored)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".cache"
    return root / "wiimocapd" / "mocap"


def fetch_mocap(source: str | os.PathLike[str] | None = None,
                out: str | os.PathLike[str] | None = None, *,
                progress: Progress | None = None, limits: FetchLimits = FetchLimits(),
                timeout_s: float = 30.0, attempts: int = 5,
                retry_wait_s: float = 1.0) -> list[Path]:
    """Fetch the BVH clips of ``source`` into ``out`` and return their paths, sorted by name.

    Parameters
    ----------
    source : an ``http(s)://`` URL, a ``.zip`` / ``.tar.gz`` / ``.tar.xz`` / ``.tar.bz2`` /
        ``.tar`` file (recognised by content, not name) or a folder (searched recursively).
        Default: :data:`DEFAULT_SOURCE`, the dataset's repository at the pinned commit.
    out : the folder to fill (default :func:`default_mocap_dir`). It must be absent, empty or
        an earlier fetch (which is replaced whole); anything else is refused untouched.
    progress : called as ``progress(stage, done_bytes, total_bytes_or_None)``.
    limits : see :class:`FetchLimits`.
    timeout_s, attempts, retry_wait_s : per socket operation; how many interrupted attempts in a
        row (each without new bytes) a download survives; the first wait between them (doubling).

    Raises
    ------
    FetchError
        One line naming the source (or ``out``): missing, not an archive, damaged, hostile,
        download failed. ``out`` is then unchanged.
    """
    src = DEFAULT_SOURCE if source is None else os.fspath(source)
    out_dir = Path(default_mocap_dir() if out is None else out).expanduser().resolve()
    report: Progress = progress if progress is not None else (lambda stage, done, total: None)
    _check_replaceable(out_dir)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FetchError(f"{out_dir}: cannot create its folder: {err.strerror or err}") from err
    _sweep_stale(out_dir)

    part: Path | None = None
    is_dir = False
    if _is_url(src):
        part = _part_path(out_dir, src)
        with _locked_part(part, src) as fh:
            try:
                _download(src, fh, part, report, limits, timeout_s, attempts, retry_wait_s)
            except BaseException:
                if _load_validator(part, src) is None:  # nothing a rerun could resume
                    _remove_part(part)
                raise
        archive = part
    else:
        archive = Path(src).expanduser()
        try:
            is_dir = stat.S_ISDIR(archive.stat().st_mode)
        except FileNotFoundError:
            raise FetchError(f"{src}: no such file or folder") from None
        except OSError as err:
            raise FetchError(f"{src}: cannot read: {err.strerror or err}") from err

    with _staging(out_dir) as staging:
        names = _fill(staging, out_dir, src, archive, is_dir, part, report, limits)
    if part is not None:
        _remove_part(part)
    log.debug("mocap_fetched", source=src, out=str(out_dir), clips=len(names))
    return [out_dir / name for name in names]


def _fill(staging: Path, out_dir: Path, src: str, archive: Path, is_dir: bool,
          part: Path | None, report: Progress, limits: FetchLimits) -> list[str]:
    """Unpack into ``staging`` and move it to ``out_dir``; ``staging`` is gone either way."""
    done = False
    try:
        writer = _ClipWriter(staging, src, limits)
        if part is None and is_dir:
            _copy_folder(archive, writer, report, skip=staging)
        else:
            kind = _archive_kind(archive, src)
            try:
                if kind == "zip":
                    _unpack_zip(archive, writer, report, limits)
                else:
                    _unpack_tar(archive, kind, writer, report, limits)
            except _ARCHIVE_ERRORS as err:
                raise FetchError(f"{src}: damaged archive: {_describe(err)}") from err
        names = writer.finish()
        _replace_dir(staging, out_dir)
        done = True
    except _OutputError:
        raise  # the download is fine (and kept when resumable): only --out could not be written
    except FetchError:
        if part is not None:  # a damaged or wrong download is not resumed: the next run restarts
            _remove_part(part)
        raise
    finally:
        if not done:
            shutil.rmtree(staging, ignore_errors=True)
    return names


def verify_mocap(folder: str | os.PathLike[str]) -> list[Path]:
    """The clips of a fetched folder after checking every one against its ``MD5SUMS``.

    Raises :class:`FetchError` naming the folder when the manifest is missing, a listed clip is
    missing or differs, or a ``*.bvh`` there is not listed.
    """
    root = Path(folder)
    try:
        with open(root / MANIFEST, "rb") as f:
            listed = _parse_manifest(_read_bounded(f, _MAX_MANIFEST_BYTES, root / MANIFEST))
    except OSError as err:
        raise FetchError(f"{root}: no readable {MANIFEST} ({err.strerror or err})") from err
    for name, expected in sorted(listed.items()):
        try:
            got = _md5_file(root / name)
        except OSError as err:
            raise FetchError(f"{root / name}: listed in {MANIFEST} but unreadable "
                             f"({err.strerror or err})") from err
        if got != expected:
            raise FetchError(f"{root / name}: md5 {got} does not match {MANIFEST} ({expected})")
    extra = sorted(p.name for p in root.glob("*.bvh") if p.name not in listed)
    if extra:
        raise FetchError(f"{root}: {len(extra)} clips not in {MANIFEST} (first: {extra[0]})")
    return [root / name for name in sorted(listed)]
