"""What every stage of a mocap fetch shares: the dataset's identity, the bounds, small helpers."""

from __future__ import annotations

import hashlib
import lzma
import re
import struct
import tarfile
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO

from wiimocapd.errors import FetchError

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


class _Interrupted(Exception):
    """The body ended before its announced length: the connection broke."""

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
