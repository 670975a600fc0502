"""Writing the fetched clips: flat names, md5 manifest, size bounds, the licence file."""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import IO, BinaryIO

from wiimocapd.errors import FetchError
from wiimocapd.mocap.common import (
    _BAD_NAME_CHARS,
    _BVH_HEAD,
    _CHUNK,
    _LICENSE_HEADING,
    _MAX_MANIFEST_BYTES,
    DATASET_ATTRIBUTION,
    DATASET_CLIP_NAME,
    DATASET_COMMIT,
    DATASET_LICENSE,
    DATASET_LICENSE_URL,
    DATASET_PAPER,
    DATASET_REPOSITORY,
    DEFAULT_SOURCE,
    LICENSE_FILE,
    MANIFEST,
    FetchLimits,
    _parse_manifest,
    _read_bounded,
)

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
