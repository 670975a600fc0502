"""Reading a source: a zip, a tar (gz, xz, bz2) or a folder, every member bounded and checked."""

from __future__ import annotations

import bz2
import gzip
import io
import lzma
import os
import re
import stat
import struct
import tarfile
import zipfile
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import IO, Any, BinaryIO, Self

from wiimocapd.errors import FetchError
from wiimocapd.mocap.common import (
    _CHUNK,
    _MAX_TAR_HEADER_BYTES,
    _ZIP_CENTRAL_ENTRY_BYTES,
    MANIFEST,
    FetchLimits,
    Progress,
)
from wiimocapd.mocap.writer import _ClipWriter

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
        return super()._proc_member(tarfile_)  # type: ignore[misc, unused-ignore]  # private API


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
