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

import bz2
import contextlib
import fcntl
import gzip
import hashlib
import io
import json
import lzma
import os
import re
import secrets
import shutil
import stat
import struct
import tarfile
import time
import urllib.error
import urllib.request
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from http.client import HTTPException
from pathlib import Path, PurePosixPath
from typing import IO, Any, BinaryIO, Self

import structlog

from . import __version__
from .errors import FetchError

log = structlog.get_logger("wiimocapd.mocap")

DATASET_REPOSITORY = "BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
DATASET_COMMIT = "74ead3ba1ae4696404e6086233779f60de8bf9ef"
#: GitHub's archive of the pinned commit: top folder ``<repo>-<commit>/``, the clips under
#: ``dataset/Bandai-Namco-Research-Motiondataset-{1,2}/data/`` (3,077 of them).
DEFAULT_SOURCE = f"https://github.com/{DATASET_REPOSITORY}/archive/{DATASET_COMMIT}.zip"
DATASET_ATTRIBUTION = "Bandai-Namco-Research-Motiondataset, © 2022 Bandai Namco Research Inc."
DATASET_LICENSE = "CC BY-NC 4.0"
DATASET_LICENSE_URL = "https://creativecommons.org/licenses/by-nc/4.0/legalcode"
DATASET_PAPER = ("M. Kobayashi, C.-C. Liao, K. Inoue, S. Yojima, M. Takahashi, \"Motion Capture "
                 "Dataset for Practical Use of AI-based Motion Editing and Stylization\", "
                 "arXiv:2306.08861 (2023)")
#: clip names of that dataset (``dataset-1_walk_normal_001.bvh``): these get its attribution
DATASET_CLIP_NAME = re.compile(r"dataset-[12]_[^/]+\.bvh\Z")

MANIFEST = "MD5SUMS"
LICENSE_FILE = "LICENSE.md"
_LICENSE_HEADING = "# Training motion fetched by `wiimocapd mocap fetch`"

#: (stage, done, total) with stage "download" or "unpack", bytes; total None while unknown.
#: Every stage ends with a call where done == total.
Progress = Callable[[str, int, "int | None"], None]

_CHUNK = 1 << 20
_MiB = 1 << 20
_GiB = 1 << 30
#: pax / GNU long-name headers are read whole into memory by tarfile: refused above this
_MAX_TAR_HEADER_BYTES = _MiB
_MAX_MANIFEST_BYTES = 16 * _MiB
_ZIP_CENTRAL_ENTRY_BYTES = 46  # fixed part of a central directory record (APPNOTE 4.3.12)
_BVH_HEAD = re.compile(rb"\A(?:\xef\xbb\xbf)?\s*HIERARCHY\b")
#: control characters and path separators are never part of a clip name we write
_BAD_NAME_CHARS = re.compile(r"[\x00-\x1f\x7f/\\]")


@dataclass(frozen=True)
class FetchLimits:
    """Bounds on what one source may make us download, decompress and hold.

    The defaults are ~15x what the full dataset needs (its GitHub archive is a few hundred MB, its
    3,077 clips ~530 MB unpacked, the largest 2.4 MB) and far below what would exhaust a machine.
    ``max_unpacked_bytes`` counts every decompressed byte: a tar's whole stream (skipped members
    too, they are decompressed to be skipped), a zip's kept members, a folder's copied files.
    """

    max_download_bytes: int = 8 * _GiB
    max_unpacked_bytes: int = 8 * _GiB
    max_clip_bytes: int = 64 * _MiB
    max_members: int = 100_000
    xz_memlimit_bytes: int = 256 * _MiB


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


# --------------------------------------------------------------------------------------------
# Writing the clips


class _OutputError(FetchError):
    """Writing --out (or beside it) failed: not the source's fault."""


class _ClipWriter:
    """Writes one source's clips into the staging folder: flat names, md5s, size bounds, and a
    check against any ``MD5SUMS`` the source carries."""

    def __init__(self, staging: Path, source: str, limits: FetchLimits) -> None:
        self.staging, self.source, self.limits = staging, source, limits
        self.md5s: dict[str, str] = {}
        self.origin: dict[str, str] = {}
        self.listed: dict[str, str] = {}
        self.unpacked_bytes = 0

    def clip_name(self, member: str) -> str | None:
        """The file name to write ``member`` under, or None for a member that is not a clip.

        Hidden files and ``__MACOSX/`` (resource forks a Mac adds to zips) are not clips."""
        parts = PurePosixPath(member.replace("\\", "/")).parts
        name = parts[-1] if parts else ""
        if not name.lower().endswith(".bvh") or name.startswith(".") or "__MACOSX" in parts:
            return None
        if _BAD_NAME_CHARS.search(name):
            raise FetchError(f"{self.source}: member {member!r}: control characters in the name")
        try:
            name.encode("utf-8")  # tarfile keeps undecodable bytes as lone surrogates
        except UnicodeEncodeError:
            raise FetchError(f"{self.source}: member {member!r}: the name is not UTF-8") from None
        return name

    def add_clip(self, name: str, member: str, stream: IO[bytes],
                 declared_bytes: int | None) -> None:
        """Copy one clip from ``stream``, hashing it; a second clip of the same name must be
        byte-identical to the first (it is then dropped)."""
        cap = self.limits.max_clip_bytes
        if declared_bytes is not None and declared_bytes > cap:
            raise FetchError(f"{self.source}: member {member!r} is {declared_bytes:,} bytes, "
                             f"over the {cap:,}-byte limit for one clip")
        incoming = self.staging / ".incoming"
        digest = hashlib.md5()
        size = 0
        head = b""
        with self._writing(incoming) as f:
            while chunk := stream.read(_CHUNK):
                size += len(chunk)
                self.count(len(chunk), member)
                if size > cap:
                    raise FetchError(f"{self.source}: member {member!r} unpacks to more than "
                                     f"the {cap:,}-byte limit for one clip")
                if len(head) < 64:
                    head += chunk[:64]
                    if len(head) >= 64:
                        self._check_bvh(head, member)
                digest.update(chunk)
                self._write(f, chunk)
        if len(head) < 64:
            self._check_bvh(head, member)
        md5 = digest.hexdigest()
        if name in self.md5s:
            incoming.unlink()
            if self.md5s[name] != md5:
                raise FetchError(f"{self.source}: two different clips named {name} "
                                 f"({self.origin[name]!r} and {member!r})")
            return
        self._rename(incoming, self.staging / name)
        self.md5s[name], self.origin[name] = md5, member

    def add_manifest(self, member: str, stream: IO[bytes]) -> None:
        """Remember the md5s an ``MD5SUMS`` of the source lists, to check the clips against."""
        data = _read_bounded(stream, _MAX_MANIFEST_BYTES, f"{self.source}: member {member!r}")
        self.count(len(data), member)
        for name, md5 in _parse_manifest(data).items():
            if self.listed.setdefault(name, md5) != md5:
                raise FetchError(f"{self.source}: two {MANIFEST} files disagree on {name}")

    def finish(self) -> list[str]:
        """Check against the source's manifest, write ours and the licence; the clip names."""
        if not self.md5s:
            raise FetchError(f"{self.source}: no .bvh clips in it")
        for name, md5 in sorted(self.listed.items()):
            if name not in self.md5s:
                missing = sorted(set(self.listed) - set(self.md5s))
                raise FetchError(f"{self.source}: {len(missing)} clips listed in its {MANIFEST} "
                                 f"are not in it (first: {missing[0]})")
            if self.md5s[name] != md5:
                raise FetchError(f"{self.source}: {name}: md5 {self.md5s[name]} does not match "
                                 f"its {MANIFEST} ({md5})")
        names = sorted(self.md5s)
        manifest = "".join(f"{self.md5s[n]}  {n}\n" for n in names)
        with self._writing(self.staging / MANIFEST) as f:
            self._write(f, manifest.encode())
        with self._writing(self.staging / LICENSE_FILE) as f:
            self._write(f, license_text(self.source, names).encode())
        return names

    def count(self, n: int, member: str) -> None:
        """Add ``n`` decompressed bytes to the total, refused over ``max_unpacked_bytes``."""
        self.unpacked_bytes += n
        if self.unpacked_bytes > self.limits.max_unpacked_bytes:
            raise FetchError(f"{self.source}: unpacks to more than the "
                             f"{self.limits.max_unpacked_bytes:,}-byte limit (at {member!r})")

    def _check_bvh(self, head: bytes, member: str) -> None:
        # catches Git LFS pointers, HTML error pages and other files that only carry the name
        if not _BVH_HEAD.match(head):
            shown = head[:24].decode("ascii", "backslashreplace") if head else "empty"
            raise FetchError(f"{self.source}: member {member!r} is not a BVH file "
                             f"(it starts {shown!r}, not HIERARCHY)")

    # write-side failures name the output, not the source
    @contextlib.contextmanager
    def _writing(self, path: Path) -> Iterator[BinaryIO]:
        try:
            f = open(path, "wb")
        except OSError as err:
            raise self._write_error(err) from err
        with f:
            yield f

    def _write(self, f: BinaryIO, data: bytes) -> None:
        try:
            f.write(data)
        except OSError as err:
            raise self._write_error(err) from err

    def _rename(self, src: Path, dst: Path) -> None:
        try:
            os.rename(src, dst)
        except OSError as err:
            raise self._write_error(err) from err

    def _write_error(self, err: OSError) -> FetchError:
        return _OutputError(f"{self.staging.parent}: cannot write: {err.strerror or err}")


def license_text(source: str, names: list[str]) -> str:
    """``LICENSE.md`` of a fetched folder: where the clips came from and under which terms."""
    ours = [n for n in names if DATASET_CLIP_NAME.match(n)]
    lines = [_LICENSE_HEADING, "",
             f"{len(names)} BVH clips from `{source}`, unmodified; md5 of each in `{MANIFEST}` "
             f"(check with `md5sum -c {MANIFEST}`).", ""]
    if ours:
        which = "All clips" if len(ours) == len(names) else (
            f"{len(ours)} of the {len(names)} clips (those named `dataset-1_*` and `dataset-2_*`)")
        pinned = f", commit {DATASET_COMMIT}" if source == DEFAULT_SOURCE else ""
        lines += [
            f"{which} are files of the {DATASET_ATTRIBUTION}",
            f"(https://github.com/{DATASET_REPOSITORY}{pinned}),",
            f"licensed under {DATASET_LICENSE} (Creative Commons Attribution-NonCommercial 4.0",
            f"International): {DATASET_LICENSE_URL}",
            "",
            "Non-commercial use only. A model trained on these clips is a derived work under the",
            f"same terms. Cite: {DATASET_PAPER}.",
            "",
        ]
    if len(ours) < len(names):
        lines += ["The other clips carry the licence of their source; wiimocapd adds none.", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Sources


def _is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


def _archive_kind(path: Path, source: str) -> str:
    """``zip``, ``gz``, ``xz``, ``bz2`` or ``tar`` from the file's first bytes (names lie)."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError as err:
        raise FetchError(f"{source}: cannot read: {err.strerror or err}") from err
    if head[:4] in (b"PK\x03\x04", b"PK\x05\x06"):
        return "zip"
    if head[:2] == b"\x1f\x8b":
        return "gz"
    if head[:6] == b"\xfd7zXZ\x00":
        return "xz"
    if head[:3] == b"BZh":
        return "bz2"
    if head[257:262] == b"ustar":
        return "tar"
    shown = "it is empty" if not head else (
        "it starts " + repr(head[:16].decode("ascii", "backslashreplace")))
    raise FetchError(f"{source}: not a .zip, .tar.gz, .tar.xz or .tar archive, nor a folder "
                     f"({shown})")


def _check_member_path(source: str, member: str) -> None:
    """Refuse the whole archive when a member names a place outside it: such an archive was made
    to attack extractors (CVE-2007-4559 and its kin), whatever else it holds."""
    path = member.replace("\\", "/")
    parts = PurePosixPath(path).parts
    if path.startswith("/") or re.match(r"[A-Za-z]:", path) or ".." in parts:
        raise FetchError(f"{source}: member {member!r} points outside the archive "
                         f"(absolute path or '..'); refusing the archive")


def _unpack_zip(path: Path, writer: _ClipWriter, report: Progress, limits: FetchLimits) -> None:
    source = writer.source
    with open(path, "rb") as raw:
        _check_zip_directory(raw, source, limits)
        with zipfile.ZipFile(raw) as zf:
            infos = zf.infolist()
            if len(infos) > limits.max_members:
                raise FetchError(f"{source}: more than {limits.max_members:,} members")
            kept: list[tuple[zipfile.ZipInfo, str | None]] = []
            for info in infos:
                _check_member_path(source, info.filename)
                name = writer.clip_name(info.filename)
                manifest = PurePosixPath(info.filename).name == MANIFEST
                if info.is_dir() or (name is None and not manifest):
                    continue
                if stat.S_ISLNK(info.external_attr >> 16) or stat.S_ISDIR(info.external_attr >> 16):
                    if name is None:
                        continue
                    raise FetchError(f"{source}: member {info.filename!r} is a link, not a file")
                if info.flag_bits & 0x1:
                    raise FetchError(f"{source}: member {info.filename!r} is encrypted")
                # bzip2/LZMA members decompress a whole input chunk at once, unbounded: refused
                if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                    raise FetchError(f"{source}: member {info.filename!r} uses compression "
                                     f"method {info.compress_type} (only stored and deflate)")
                kept.append((info, name))
            total = sum(info.compress_size for info, _ in kept)
            done = 0
            report("unpack", 0, total)
            for info, name in kept:
                with zf.open(info) as f:
                    if name is None:
                        writer.add_manifest(info.filename, f)
                    else:
                        writer.add_clip(name, info.filename, f, info.file_size)
                done += info.compress_size
                report("unpack", done, total)


def _check_zip_directory(f: BinaryIO, source: str, limits: FetchLimits) -> None:
    """Bound the member count from the end-of-central-directory record before zipfile reads the
    whole central directory into memory (APPNOTE 4.3.14-4.3.16, zip64 included)."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    tail_len = min(size, 22 + 0xFFFF)
    f.seek(size - tail_len)
    tail = f.read(tail_len)
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or len(tail) - at < 22:
        raise FetchError(f"{source}: damaged archive: no zip end-of-central-directory record "
                         f"(truncated?)")
    entries, cd_bytes = struct.unpack("<HI", tail[at + 10:at + 16])
    if entries == 0xFFFF or cd_bytes == 0xFFFFFFFF:  # zip64: the real counts are elsewhere
        loc = tail[at - 20:at] if at >= 20 else b""
        if loc[:4] == b"PK\x06\x07":
            (eocd64_at,) = struct.unpack("<Q", loc[8:16])
            f.seek(min(eocd64_at, size))
            rec = f.read(56)
            if rec[:4] == b"PK\x06\x06" and len(rec) == 56:
                entries, cd_bytes = struct.unpack("<QQ", rec[32:48])
    if entries > limits.max_members:
        raise FetchError(f"{source}: {entries:,} members, over the {limits.max_members:,} limit")
    # zipfile parses records for as many bytes as the directory has, whatever the count says:
    # bound the bytes too (names may be 64 KiB, but 512 bytes of name, extra field and comment
    # per member on average is far more than any real archive has)
    if cd_bytes > entries * (_ZIP_CENTRAL_ENTRY_BYTES + 512) + 0xFFFF:
        raise FetchError(f"{source}: damaged archive: a {cd_bytes:,}-byte central directory for "
                         f"{entries:,} members")
    f.seek(0)


class _CountingReader(io.RawIOBase):
    """Passes reads through and reports the position: unpack progress over compressed bytes."""

    def __init__(self, raw: BinaryIO, on_read: Callable[[int], None]) -> None:
        self._raw, self._on_read, self.pos = raw, on_read, 0

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        data = self._raw.read(len(b))
        b[:len(data)] = data
        self.pos += len(data)
        self._on_read(self.pos)
        return len(data)


class _XZReader(io.RawIOBase):
    """An .xz decompressor with liblzma's memory limit (``lzma.open`` has none: a crafted header
    can ask for a 1.5 GiB dictionary) and bounded output per read. Concatenated streams are read
    in turn; anything after the last one that is not a stream ends the file, as ``xz`` does."""

    def __init__(self, raw: IO[bytes], memlimit: int) -> None:
        self._raw, self._memlimit = raw, memlimit
        self._dec = lzma.LZMADecompressor(lzma.FORMAT_XZ, memlimit=memlimit)
        self._done = False

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        while not self._done:
            if self._dec.eof:
                rest = self._dec.unused_data or self._raw.read(_CHUNK)
                if not rest.strip(b"\x00"):  # stream padding, then the end
                    self._done = True
                    break
                self._dec = lzma.LZMADecompressor(lzma.FORMAT_XZ, memlimit=self._memlimit)
                data = rest
            elif self._dec.needs_input:
                data = self._raw.read(_CHUNK)
                if not data:
                    raise EOFError("the .xz stream ends before its end marker (truncated?)")
            else:
                data = b""
            out = self._dec.decompress(data, len(b))
            if out:
                b[:len(out)] = out
                return len(out)
        return 0


class _BoundedTarInfo(tarfile.TarInfo):
    """Refuses a pax or GNU long-name header larger than 1 MiB before tarfile reads it whole
    into memory (its size is whatever the archive claims, up to 8 GiB), and an archive that
    stops before its end-of-archive blocks."""

    _EXTENDED = (tarfile.XHDTYPE, tarfile.XGLTYPE, tarfile.SOLARIS_XHDTYPE,
                 tarfile.GNUTYPE_LONGNAME, tarfile.GNUTYPE_LONGLINK)

    @classmethod
    def frombuf(cls, buf: bytes | bytearray, encoding: str, errors: str) -> Self:
        # tarfile ends the member list quietly at a short, missing or bad header block; a plain
        # .tar cut short (no compression trailer to notice) would then pass as complete
        if len(buf) != tarfile.BLOCKSIZE:
            raise tarfile.ReadError("the archive ends early (truncated?): no end-of-archive blocks")
        if not buf.strip(b"\0"):  # a zero block, the proper end: tarfile stops at it
            return super().frombuf(buf, encoding, errors)
        try:
            return super().frombuf(buf, encoding, errors)
        except tarfile.HeaderError as err:
            raise tarfile.ReadError(f"a damaged member header ({err})") from None

    def _proc_member(self, tarfile_: tarfile.TarFile) -> tarfile.TarInfo:
        if self.type in self._EXTENDED and self.size > _MAX_TAR_HEADER_BYTES:
            raise tarfile.ReadError(f"an extended header of {self.size:,} bytes "
                                    f"(limit {_MAX_TAR_HEADER_BYTES:,})")
        return super()._proc_member(tarfile_)  # type: ignore[misc]


def _unpack_tar(path: Path, kind: str, writer: _ClipWriter, report: Progress,
                limits: FetchLimits) -> None:
    """Stream a tar once, front to back (``r|``): no seeks, every byte decompressed once."""
    source = writer.source
    total = path.stat().st_size
    report("unpack", 0, total)
    with open(path, "rb") as raw:
        counted = io.BufferedReader(_CountingReader(raw, lambda pos: report("unpack", pos, total)))
        stream: io.BufferedIOBase
        if kind == "gz":
            stream = gzip.GzipFile(fileobj=counted, mode="rb")
        elif kind == "xz":
            stream = io.BufferedReader(_XZReader(counted, limits.xz_memlimit_bytes))
        elif kind == "bz2":
            stream = bz2.BZ2File(counted)
        else:
            stream = counted
        with stream, tarfile.open(fileobj=stream, mode="r|", tarinfo=_BoundedTarInfo) as tar:
            for n, member in enumerate(tar, start=1):
                if n > limits.max_members:
                    raise FetchError(f"{source}: more than {limits.max_members:,} members")
                _check_member_path(source, member.name)
                name = writer.clip_name(member.name)
                kept = member.isreg() and (
                    name is not None or PurePosixPath(member.name).name == MANIFEST)
                # a skipped member's data is decompressed all the same, to get past it
                writer.count(tarfile.BLOCKSIZE + (0 if kept else member.size), member.name)
                if not kept:
                    if name is None:
                        continue
                    what = ("link" if member.issym() or member.islnk()
                            else "folder" if member.isdir() else "special file")
                    raise FetchError(f"{source}: member {member.name!r} is a {what}, not a file")
                f = tar.extractfile(member)
                assert f is not None  # a regular member always has data
                with f:
                    if name is None:
                        writer.add_manifest(member.name, f)
                    else:
                        writer.add_clip(name, member.name, f, member.size)
    report("unpack", total, total)


def _copy_folder(root: Path, writer: _ClipWriter, report: Progress, skip: Path) -> None:
    """Copy the clips found anywhere under ``root`` (links to files followed, to folders not)."""
    source = writer.source

    def fail(err: OSError) -> None:
        raise FetchError(f"{err.filename or source}: cannot read: {err.strerror or err}")

    found: list[tuple[Path, str | None, int]] = []
    for dirpath, dirnames, filenames in os.walk(root, onerror=fail):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d != "__MACOSX"
                             and here / d != skip)
        for fn in sorted(filenames):
            name = writer.clip_name(fn)
            if name is None and fn != MANIFEST:
                continue
            p = here / fn
            try:
                st = p.stat()
            except OSError as err:
                raise FetchError(f"{p}: cannot read: {err.strerror or err}") from err
            if not stat.S_ISREG(st.st_mode):
                continue
            found.append((p, name, st.st_size))
            if len(found) > writer.limits.max_members:
                raise FetchError(f"{source}: more than {writer.limits.max_members:,} clips")
    total = sum(size for _, _, size in found)
    done = 0
    report("unpack", 0, total)
    for p, name, size in found:
        try:
            with open(p, "rb") as f:
                if name is None:
                    writer.add_manifest(str(p), f)
                else:
                    writer.add_clip(name, str(p), f, size)
        except OSError as err:
            raise FetchError(f"{p}: cannot read: {err.strerror or err}") from err
        done += size
        report("unpack", done, total)
    report("unpack", total, total)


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


class _Interrupted(Exception):
    """The body ended before its announced length: the connection broke."""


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


# --------------------------------------------------------------------------------------------
# Small helpers

#: what reading a damaged archive raises (zipfile, tarfile, gzip, lzma, bz2, zlib, struct)
_ARCHIVE_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, tarfile.TarError, lzma.LZMAError,
                   zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError,
                   struct.error, _Interrupted)


def _describe(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _read_bounded(stream: IO[bytes], limit: int, what: object) -> bytes:
    data = stream.read(limit + 1)
    if len(data) > limit:
        raise FetchError(f"{what}: larger than {limit:,} bytes")
    return data


def _parse_manifest(data: bytes) -> dict[str, str]:
    """``md5sum`` lines (``<md5>  <name>`` or ``<md5> *<name>``) for ``.bvh`` names, by base name;
    other lines are not ours to judge."""
    listed: dict[str, str] = {}
    for line in data.decode("utf-8", "replace").splitlines():
        m = re.fullmatch(r"([0-9a-fA-F]{32}) [ *](.+)", line)
        if m and m.group(2).lower().endswith(".bvh"):
            listed[PurePosixPath(m.group(2).replace("\\", "/")).name] = m.group(1).lower()
    return listed


def _md5_file(path: Path) -> str:
    digest = hashlib.md5()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()
