"""`wiimocapd mocap fetch`: sources, a loopback HTTP server that breaks, hostile and damaged
archives; every failure is one FetchError and leaves --out as it was."""

from __future__ import annotations

import fcntl
import gzip
import hashlib
import http.server
import io
import lzma
import os
import socket
import tarfile
import tempfile
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiimocapd.cli import main
from wiimocapd.commands._common import ProgressBar
from wiimocapd.errors import FetchError
from wiimocapd.mocap import (DATASET_COMMIT, DATASET_REPOSITORY, DEFAULT_SOURCE, FetchLimits,
                             default_mocap_dir, fetch_mocap, verify_mocap)

TOP = f"Bandai-Namco-Research-Motiondataset-{DATASET_COMMIT}"


def bvh(tag: str, frames: int = 3) -> bytes:
    """A small, valid one-joint BVH whose motion differs per tag."""
    seed = sum(tag.encode())
    rows = "".join(f"{seed % 7} {i} {seed % 11}\n" for i in range(frames))
    return (f"HIERARCHY\nROOT Hips\n{{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition "
            f"Zposition\n  End Site\n  {{\n    OFFSET 0 1 0\n  }}\n}}\nMOTION\nFrames: {frames}\n"
            f"Frame Time: 0.0333333\n# {tag}\n{rows}").encode()


CLIPS = {name: bvh(name) for name in [
    "dataset-1_bow_active_001.bvh", "dataset-1_walk_normal_001.bvh",
    "dataset-2_run_elderly_003.bvh", "dataset-2_wave-left-hand_normal_012.bvh"]}


def md5(data: bytes) -> str:
    return hashlib.md5(data).hexdigest()


def github_members(clips: dict[str, bytes] = CLIPS) -> list[tuple[str, bytes]]:
    """The members of a GitHub archive of the dataset: clips under dataset/*/data/, with the
    JSON, README and other files the repository has beside them."""
    members = [(f"{TOP}/README.md", b"# Bandai-Namco-Research-Motiondataset\n"),
               (f"{TOP}/.gitattributes", b"data.zip filter=lfs\n")]
    for name, data in clips.items():
        ds = name.split("_")[0][-1]
        folder = f"{TOP}/dataset/Bandai-Namco-Research-Motiondataset-{ds}/data"
        members.append((f"{folder}/{name}", data))
        members.append((f"{folder}/{name[:-4]}.json", b'{"frames": 3}'))
    members.append((f"{TOP}/dataset/Bandai-Namco-Research-Motiondataset-1/data.zip",
                    b"version https://git-lfs.github.com/spec/v1\noid sha256:00\nsize 9\n"))
    return members


def make_zip(members: list[tuple[str, bytes]], *, links: dict[str, str] | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.comment = DATASET_COMMIT.encode()  # GitHub puts the commit there
        zf.writestr(zipfile.ZipInfo(f"{TOP}/"), b"")
        for name, data in members:
            zf.writestr(name, data)
        for name, target in (links or {}).items():
            info = zipfile.ZipInfo(name)
            info.create_system = 3
            info.external_attr = (0o120777 << 16)
            zf.writestr(info, target)
    return buf.getvalue()


def corrupt_first_clip(zip_bytes: bytes) -> bytes:
    """The zip with the compressed data of its first clip overwritten (CRC and deflate fail)."""
    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(".bvh"))
    name_len, extra_len = int.from_bytes(zip_bytes[info.header_offset + 26:][:2], "little"), \
        int.from_bytes(zip_bytes[info.header_offset + 28:][:2], "little")
    at = info.header_offset + 30 + name_len + extra_len
    n = info.compress_size
    return zip_bytes[:at + n // 3] + bytes(n // 3) + zip_bytes[at + 2 * (n // 3):]


def make_tar(members: list[tuple[str, bytes]], comp: str = "gz", *,
             links: dict[str, str] | None = None, **pax: str) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode=f"w:{comp}" if comp else "w",
                      format=tarfile.PAX_FORMAT, pax_headers=pax or None) as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        for name, target in (links or {}).items():
            info = tarfile.TarInfo(name)
            info.type, info.linkname = tarfile.SYMTYPE, target
            tar.addfile(info)
    return buf.getvalue()


def large_layout(clips: dict[str, bytes] = CLIPS) -> list[tuple[str, bytes]]:
    """The layout of the large-set archive (mocap-large.tar.xz): licence, MD5SUMS, clips in one
    folder."""
    manifest = "".join(f"{md5(d)}  {n}\n" for n, d in sorted(clips.items())).encode()
    return ([("mocap-large/LICENSE-CC-BY-NC-4.0.txt", b"Attribution-NonCommercial 4.0\n"),
             ("mocap-large/MD5SUMS", manifest)]
            + [(f"mocap-large/{n}", d) for n, d in sorted(clips.items())])


def assert_fetched(paths: list[Path], out: Path, clips: dict[str, bytes] = CLIPS) -> None:
    """Exactly the clips, byte-identical, flat, with a matching MD5SUMS and the licence."""
    assert [p.name for p in paths] == sorted(clips)
    assert all(p.parent == out and p.read_bytes() == clips[p.name] for p in paths)
    assert sorted(p.name for p in out.iterdir()) == sorted([*clips, "MD5SUMS", "LICENSE.md"])
    lines = (out / "MD5SUMS").read_text().splitlines()
    assert lines == [f"{md5(clips[n])}  {n}" for n in sorted(clips)]
    assert verify_mocap(out) == paths


def leftovers(out: Path) -> list[str]:
    """Anything fetch left beside --out (staging folders, partial downloads)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name != out.name)


# ---------------------------------------------------------------------------------------------
# A loopback HTTP server that can break


class ArchiveServer(http.server.ThreadingHTTPServer):
    """Serves ``payload`` at any path with an ETag and Range support; ``mode`` makes it cut the
    first response after ``cut_at`` bytes (``cut-once``), then also ignore Range (``cut-then-
    ignore-range``), cut every response (``cut-always``) or answer 503 after one cut
    (``cut-then-down``)."""

    daemon_threads = True

    def __init__(self, payload: bytes, mode: str = "normal", *, etag: str = '"v1"',
                 content_type: str = "application/zip") -> None:
        super().__init__(("127.0.0.1", 0), _Handler)
        self.payload, self.mode, self.etag, self.content_type = payload, mode, etag, content_type
        self.cut_at = len(payload) // 3
        self.requests: list[dict[str, str]] = []
        self.statuses: list[int] = []
        self.sent = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/archive/{DATASET_COMMIT}.zip"


class _Handler(http.server.BaseHTTPRequestHandler):
    server: ArchiveServer

    def log_message(self, *args: Any) -> None:  # keep pytest output clean
        pass

    def do_GET(self) -> None:
        srv = self.server
        n = len(srv.requests)
        srv.requests.append({k.lower(): v for k, v in self.headers.items()})
        if srv.mode == "404":
            return self._status(404)
        if srv.mode == "cut-then-down" and n > 0:
            return self._status(503)
        start = 0
        rng = self.headers.get("Range", "")
        honour = srv.mode != "cut-then-ignore-range" and (
            self.headers.get("If-Range") in (None, srv.etag))
        if rng.startswith("bytes=") and rng.endswith("-") and honour:
            start = int(rng[6:-1])
            if start >= len(srv.payload):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(srv.payload)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                srv.statuses.append(416)
                return
        body = srv.payload[start:]
        self.send_response(206 if start else 200)
        srv.statuses.append(206 if start else 200)
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(srv.payload) - 1}/"
                                              f"{len(srv.payload)}")
        self.send_header("Content-Type", srv.content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("ETag", srv.etag)
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        cut = srv.mode == "cut-always" or (srv.mode.startswith("cut") and n == 0)
        if cut:
            body = body[:srv.cut_at]
            self.close_connection = True
        self.wfile.write(body)
        srv.sent += len(body)
        if cut:
            self.wfile.flush()
            self.connection.shutdown(socket.SHUT_RDWR)

    def _status(self, code: int) -> None:
        self.server.statuses.append(code)
        self.send_response(code)
        self.send_header("Content-Length", "0")
        self.end_headers()


@pytest.fixture
def serve() -> Iterator[Any]:
    servers: list[ArchiveServer] = []

    def start(payload: bytes, mode: str = "normal", **kw: Any) -> ArchiveServer:
        srv = ArchiveServer(payload, mode, **kw)
        threading.Thread(target=srv.serve_forever, args=(0.05,), daemon=True).start()
        servers.append(srv)
        return srv

    yield start
    for srv in servers:
        srv.shutdown()
        srv.server_close()


def fetch(source: Any, out: Path, **kw: Any) -> list[Path]:
    kw.setdefault("retry_wait_s", 0.0)
    kw.setdefault("timeout_s", 5.0)
    return fetch_mocap(source, out, **kw)


# ---------------------------------------------------------------------------------------------
# Defaults


def test_default_source_is_the_pinned_github_archive_and_out_the_xdg_cache(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert DEFAULT_SOURCE == (f"https://github.com/{DATASET_REPOSITORY}/archive/"
                              "74ead3ba1ae4696404e6086233779f60de8bf9ef.zip")
    assert default_mocap_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "wiimocapd/mocap"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    home_cache = tmp_path / "home" / ".cache" / "wiimocapd" / "mocap"
    assert default_mocap_dir({}) == home_cache
    assert default_mocap_dir({"XDG_CACHE_HOME": "relative/cache"}) == home_cache  # XDG: ignored


# ---------------------------------------------------------------------------------------------
# Over HTTP


def test_github_zip_over_loopback_http(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members(), links={f"{TOP}/latest": "dataset"}))
    out = tmp_path / "cache" / "mocap"  # parents are created
    calls: list[tuple[str, int, int | None]] = []
    paths = fetch(srv.url, out, progress=lambda *a: calls.append(a))
    assert_fetched(paths, out)
    assert leftovers(out) == []  # the .part and its validator are gone
    license_md = (out / "LICENSE.md").read_text()
    for text in ("Bandai-Namco-Research-Motiondataset, © 2022 Bandai Namco Research Inc.",
                 "CC BY-NC 4.0", "arXiv:2306.08861", "Non-commercial", srv.url):
        assert text in license_md
    downloads = [c for c in calls if c[0] == "download"]
    assert downloads[-1] == ("download", len(srv.payload), len(srv.payload))
    assert [d for _, d, _ in downloads] == sorted(d for _, d, _ in downloads)
    assert calls[-1][0] == "unpack" and calls[-1][1] == calls[-1][2]
    assert srv.statuses == [200]


def test_broken_download_resumes_with_range(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-once")
    assert_fetched(fetch(srv.url, tmp_path / "out"), tmp_path / "out")
    assert srv.statuses == [200, 206]
    assert srv.requests[1]["range"] == f"bytes={srv.cut_at}-"
    assert srv.requests[1]["if-range"] == '"v1"'
    assert srv.sent == len(srv.payload)  # nothing downloaded twice


def test_server_that_ignores_range_restarts_cleanly(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-then-ignore-range")
    calls: list[tuple[str, int, int | None]] = []
    assert_fetched(fetch(srv.url, tmp_path / "out", progress=lambda *a: calls.append(a)),
                   tmp_path / "out")
    assert srv.statuses == [200, 200] and "range" in srv.requests[1]
    # the archive was the second body alone (a zip still opens with junk before it)
    assert calls[[c[0] for c in calls].index("unpack") - 1] == ("download", len(srv.payload),
                                                                 len(srv.payload))
    assert leftovers(tmp_path / "out") == []


def test_download_that_keeps_breaking_still_finishes(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-always")
    srv.cut_at = len(srv.payload) // 5 + 1
    assert_fetched(fetch(srv.url, tmp_path / "out"), tmp_path / "out")
    assert srv.statuses == [200, 206, 206, 206, 206]


def test_failed_download_keeps_the_part_for_the_next_run(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-then-down")
    out = tmp_path / "out"
    with pytest.raises(FetchError) as info:
        fetch(srv.url, out, attempts=2)
    msg = str(info.value)
    assert msg.startswith(srv.url) and "run again to resume" in msg and "\n" not in msg
    assert not out.exists()
    part = [tmp_path / n for n in leftovers(out) if n.endswith(".part")]
    assert len(part) == 1 and part[0].stat().st_size == srv.cut_at

    srv.mode = "normal"  # the next run resumes where the first stopped
    assert_fetched(fetch(srv.url, out), out)
    assert srv.requests[-1]["range"] == f"bytes={srv.cut_at}-"
    assert leftovers(out) == []


def test_complete_part_from_a_dead_run_is_used_without_downloading_again(
        tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-then-down")
    out = tmp_path / "out"
    with pytest.raises(FetchError):
        fetch(srv.url, out, attempts=1)
    part = next(tmp_path / n for n in leftovers(out) if n.endswith(".part"))
    part.write_bytes(srv.payload)  # as if the process died after the download
    srv.mode = "normal"
    assert_fetched(fetch(srv.url, out), out)
    assert srv.statuses[-1] == 416 and srv.requests[-1]["range"] == f"bytes={len(srv.payload)}-"


def test_part_of_another_version_is_not_spliced(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()), "cut-then-down")
    out = tmp_path / "out"
    with pytest.raises(FetchError):
        fetch(srv.url, out, attempts=1)
    new = {**CLIPS, "dataset-2_walk_normal_009.bvh": bvh("new")}
    srv.payload, srv.etag, srv.mode = make_zip(github_members(new)), '"v2"', "normal"
    calls: list[tuple[str, int, int | None]] = []
    assert_fetched(fetch(srv.url, out, progress=lambda *a: calls.append(a)), out, new)
    assert ("download", len(srv.payload), len(srv.payload)) in calls
    assert not any(c[0] == "download" and c[1] > len(srv.payload) for c in calls)
    assert srv.requests[-1]["if-range"] == '"v1"' and srv.statuses[-1] == 200


@pytest.mark.parametrize("case", ["404", "refused", "html", "damaged"])
def test_bad_url_is_one_error_and_leaves_nothing(tmp_path: Path, serve: Any, case: str) -> None:
    out = tmp_path / "out"
    if case == "refused":
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            url = f"http://127.0.0.1:{s.getsockname()[1]}/a.zip"  # closed when we connect
    else:
        payload = make_zip(github_members())
        if case == "html":
            payload = b"<!DOCTYPE html><html><body>Not here</body></html>"
        elif case == "damaged":
            payload = corrupt_first_clip(payload)
        srv = serve(payload, "404" if case == "404" else "normal")
        url = srv.url
    with pytest.raises(FetchError) as info:
        fetch(url, out)
    msg = str(info.value)
    assert msg.startswith(url) and "\n" not in msg
    assert {"404": "HTTP 404", "refused": "cannot download", "html": "not a .zip",
            "damaged": "damaged archive"}[case] in msg
    assert not out.exists() and leftovers(out) == []


def test_concurrent_download_into_the_same_out_is_refused(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()))
    out = tmp_path / "out"
    from wiimocapd.mocap.download import _part_path

    with open(_part_path(out, srv.url), "a+b") as other:
        fcntl.flock(other.fileno(), fcntl.LOCK_EX)
        with pytest.raises(FetchError, match="another wiimocapd mocap fetch"):
            fetch(srv.url, out)
    assert srv.requests == [] and not out.exists()


# ---------------------------------------------------------------------------------------------
# Local archives and folders


@pytest.mark.parametrize("kind", ["zip", "tar.gz", "tar.xz", "tar.bz2", "tar", "folder"])
def test_local_sources(tmp_path: Path, kind: str) -> None:
    members = github_members()
    if kind == "folder":
        source = tmp_path / "src"
        for name, data in members:
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            (source / name).write_bytes(data)
        (source / TOP / ".hidden.bvh").write_bytes(b"not a clip")
        os.symlink(source / TOP / "dataset", source / TOP / "loop")  # not followed
    else:
        source = tmp_path / f"src.{kind}"  # the names below lie: content decides
        data = make_zip(members) if kind == "zip" else make_tar(members, kind[4:])
        source.write_bytes(data)
    out = tmp_path / "out"
    assert_fetched(fetch(source, out), out)
    assert leftovers(out) == [source.name]


def test_large_archive_layout_is_checked_against_its_md5sums(tmp_path: Path) -> None:
    good = tmp_path / "mocap-large.tar.xz"
    good.write_bytes(make_tar(large_layout(), "xz"))
    assert_fetched(fetch(good, tmp_path / "out"), tmp_path / "out")

    wrong = dict(CLIPS)
    wrong["dataset-2_run_elderly_003.bvh"] = bvh("tampered")
    members = [(n, wrong[n.split("/")[1]]) if n.endswith(".bvh") else (n, d)
               for n, d in large_layout()]
    bad = tmp_path / "bad.tar.xz"
    bad.write_bytes(make_tar(members, "xz"))
    with pytest.raises(FetchError, match=r"dataset-2_run_elderly_003.bvh: md5 \w+ does not "
                                         r"match its MD5SUMS"):
        fetch(bad, tmp_path / "out")

    short = tmp_path / "short.tar.xz"
    short.write_bytes(make_tar([m for m in large_layout() if "walk" not in m[0]], "xz"))
    with pytest.raises(FetchError, match="1 clips listed in its MD5SUMS are not in it"):
        fetch(short, tmp_path / "out")
    assert_fetched(sorted((tmp_path / "out").glob("*.bvh")), tmp_path / "out")  # untouched


def test_earlier_fetch_is_replaced_and_a_foreign_folder_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    src = tmp_path / "a.zip"
    src.write_bytes(make_zip(github_members()))
    fetch(src, out)
    fewer = {n: d for n, d in CLIPS.items() if "walk" not in n}
    src.write_bytes(make_zip(github_members(fewer)))
    assert_fetched(fetch(src, out), out, fewer)  # the dropped clip is gone too
    assert leftovers(out) == ["a.zip"]

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    (mine / "take.bvh").write_bytes(bvh("mine"))
    with pytest.raises(FetchError, match="not empty and not written by"):
        fetch(src, mine)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt", "take.bvh"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_fetched(fetch(src, empty), empty, fewer)


def test_staging_of_a_killed_run_is_swept_and_a_running_one_kept(tmp_path: Path) -> None:
    src = tmp_path / "a.zip"
    src.write_bytes(make_zip(github_members()))
    out = tmp_path / "out"
    killed, running = tmp_path / ".out.0badc0de.tmp", tmp_path / ".out.12345678.tmp"
    for d in (killed, running):
        d.mkdir()
        (d / "dataset-1_bow_active_001.bvh").write_bytes(b"half")
    other = tmp_path / ".other.0badc0de.tmp"  # not beside this --out's name: not ours to judge
    other.mkdir()
    fd = os.open(running, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        assert_fetched(fetch(src, out), out)
    finally:
        os.close(fd)
    assert leftovers(out) == sorted([".other.0badc0de.tmp", ".out.12345678.tmp", "a.zip"])


def test_sigterm_removes_the_staging_folder(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    src = tmp_path / "a.tar.gz"
    src.write_bytes(make_tar(github_members()))
    out = tmp_path / "out"
    # the command, its progress bar stalled in the unpack stage until the signal comes
    script = ("import sys, time\n"
              "import wiimocapd.commands._common as common\n"
              "def stall(bar, stage, done, total):\n"
              "    if stage == 'unpack':\n"
              "        print('unpacking', flush=True)\n"
              "        time.sleep(60)\n"
              "common.ProgressBar.__call__ = stall\n"
              "from wiimocapd.cli import main\n"
              "sys.exit(main(sys.argv[1:]))\n")
    proc = subprocess.Popen([sys.executable, "-c", script, "mocap", "fetch", "--from", str(src),
                             "--out", str(out)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "unpacking\n"
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # mid-way
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 130
    assert not out.exists() and leftovers(out) == ["a.tar.gz"]


def test_duplicate_names_must_be_identical(tmp_path: Path) -> None:
    name = "dataset-1_bow_active_001.bvh"
    same = tmp_path / "same.tar.gz"
    same.write_bytes(make_tar([*github_members(), (f"copy/{name}", CLIPS[name])]))
    assert_fetched(fetch(same, tmp_path / "out"), tmp_path / "out")
    differ = tmp_path / "differ.tar.gz"
    differ.write_bytes(make_tar([*github_members(), (f"copy/{name}", bvh("other"))]))
    with pytest.raises(FetchError, match=f"two different clips named {name}"):
        fetch(differ, tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


# ---------------------------------------------------------------------------------------------
# Damaged, wrong and hostile sources: one error, nothing written


def damaged_sources(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    zip_bytes = make_zip(github_members())
    xz_bytes = make_tar(github_members(), "xz")
    plain = make_tar(github_members(), "")
    with tarfile.open(fileobj=io.BytesIO(plain)) as tar:
        members = tar.getmembers()
    end = members[-1].offset_data + -(-members[-1].size // 512) * 512
    bad_header = bytearray(plain)
    bad_header[members[3].offset + 100] ^= 0x55  # the mode field: checksum fails
    cases = {
        "tar without end blocks": (plain[:end], "ends early (truncated?)"),
        "tar with a bad header": (bytes(bad_header), "damaged member header"),
        "truncated zip": (zip_bytes[:len(zip_bytes) - 100], "damaged archive"),
        "corrupt zip member": (corrupt_first_clip(zip_bytes), "damaged archive"),
        "truncated tar.xz": (xz_bytes[:len(xz_bytes) // 2], "damaged archive"),
        "truncated tar.gz": (make_tar(github_members())[:200], "damaged archive"),
        "gzip of no tar": (gzip.compress(b"just text, no tar inside " * 40), "damaged archive"),
        "xz of no tar": (lzma.compress(b"\x01" * 3000), "damaged archive"),
        "text file": (b"HIERARCHY\nROOT Hips\n", "not a .zip, .tar.gz, .tar.xz or .tar"),
        "empty file": (b"", "it is empty"),
        "zip without clips": (make_zip([("x/readme.txt", b"hi")]), "no .bvh clips"),
        "LFS pointer as clip": (make_zip([(f"{TOP}/d/data/dataset-1_x_y_001.bvh",
                                           b"version https://git-lfs.github.com/spec/v1\n")]),
                                "is not a BVH file"),
        "zip traversal": (make_zip([*github_members(), ("../../evil.bvh", bvh("e"))]),
                          "points outside the archive"),
        "tar traversal": (make_tar([("a/../../evil.bvh", bvh("e")), *github_members()]),
                          "points outside the archive"),
        "tar absolute": (make_tar([*github_members(), ("/etc/evil.bvh", bvh("e"))]),
                         "points outside the archive"),
        "zip traversal non-clip": (make_zip([("../x.txt", b"x"), *github_members()]),
                                   "points outside the archive"),
        "tar link as clip": (make_tar(github_members(), links={"x/evil.bvh": "/etc/passwd"}),
                             "is a link, not a file"),
        "zip link as clip": (make_zip(github_members(), links={"x/evil.bvh": "/etc/passwd"}),
                             "is a link, not a file"),
        "huge pax header": (make_tar(github_members(), comment="x" * (2 << 20)),
                            "extended header of"),
    }
    paths = {}
    for i, (label, (data, expected)) in enumerate(cases.items()):
        p = tmp_path / f"src{i}.zip"
        p.write_bytes(data)
        paths[label] = (p, expected)
    return paths


def test_damaged_wrong_and_hostile_sources(tmp_path: Path) -> None:
    srcdir = tmp_path / "sources"
    srcdir.mkdir()
    out = tmp_path / "work" / "out"
    out.parent.mkdir()
    for label, (path, expected) in damaged_sources(srcdir).items():
        with pytest.raises(FetchError) as info:
            fetch(path, out)
        msg = str(info.value)
        assert msg.startswith(str(path)) and expected in msg and "\n" not in msg, (label, msg)
        assert not out.exists() and leftovers(out) == [], label
    with pytest.raises(FetchError, match="no such file or folder"):
        fetch(tmp_path / "nowhere.tar.xz", out)
    assert not out.exists() and leftovers(out) == []


def test_earlier_fetch_survives_a_failed_one(tmp_path: Path) -> None:
    out = tmp_path / "out"
    good = tmp_path / "good.zip"
    good.write_bytes(make_zip(github_members()))
    fetch(good, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = tmp_path / "bad.tar.xz"
    bad.write_bytes(make_tar(github_members(), "xz")[:-100])
    with pytest.raises(FetchError, match="damaged archive"):
        fetch(bad, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert leftovers(out) == ["bad.tar.xz", "good.zip"]


@pytest.mark.parametrize("kind", ["zip", "tar.gz"])
def test_size_and_member_limits(tmp_path: Path, kind: str) -> None:
    def source(members: list[tuple[str, bytes]]) -> Path:
        p = tmp_path / f"s.{kind}"
        p.write_bytes(make_zip(members) if kind == "zip" else make_tar(members))
        return p

    # a bomb: 8 MB of one byte, a few kB compressed, behind a genuine BVH head
    bomb = [(f"{TOP}/data/dataset-1_bomb_x_001.bvh", bvh("bomb") + b"0" * (8 << 20))]
    assert source(bomb).stat().st_size < 100_000
    out = tmp_path / "out"
    with pytest.raises(FetchError, match="limit for one clip"):
        fetch(source(bomb), out, limits=FetchLimits(max_clip_bytes=1 << 20))
    with pytest.raises(FetchError, match="unpacks to more than"):
        fetch(source(github_members()), out, limits=FetchLimits(max_unpacked_bytes=500))
    many = [(f"{TOP}/junk/{i}.txt", b"") for i in range(300)] + github_members()
    with pytest.raises(FetchError, match="members|over the 100 limit"):
        fetch(source(many), out, limits=FetchLimits(max_members=100))
    if kind == "zip":  # an end record that understates the count: the records are counted
        data = bytearray(source(many).read_bytes())
        at = data.rindex(b"PK\x05\x06")
        data[at + 8:at + 12] = (1).to_bytes(2, "little") * 2
        (tmp_path / "s.zip").write_bytes(bytes(data))
        with pytest.raises(FetchError, match="more than 100 members"):
            fetch(tmp_path / "s.zip", out, limits=FetchLimits(max_members=100))
    assert not out.exists() and leftovers(out) == [f"s.{kind}"]


def test_download_limit(tmp_path: Path, serve: Any) -> None:
    srv = serve(make_zip(github_members()))
    with pytest.raises(FetchError, match="download limit"):
        fetch(srv.url, tmp_path / "out", limits=FetchLimits(max_download_bytes=1000))
    assert not (tmp_path / "out").exists() and leftovers(tmp_path / "out") == []


def test_verify_finds_a_changed_clip(tmp_path: Path) -> None:
    src = tmp_path / "a.tar.gz"
    src.write_bytes(make_tar(github_members()))
    paths = fetch(src, tmp_path / "out")
    paths[1].write_bytes(bvh("edited"))
    with pytest.raises(FetchError, match=f"{paths[1].name}: md5 .* does not match MD5SUMS"):
        verify_mocap(tmp_path / "out")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["zip", "gz", "xz"]), data=st.data())
def test_fuzzed_archives_fetch_or_fail_cleanly(tmp_path: Path, kind: str, data: Any) -> None:
    """Random byte edits of a valid archive: either the clips come out right (the edit hit
    something we do not keep) or one FetchError, and never a half-written --out."""
    clean = make_zip(github_members()) if kind == "zip" else make_tar(github_members(), kind)
    edits = data.draw(st.lists(st.tuples(st.integers(0, len(clean) - 1), st.integers(0, 255)),
                               min_size=1, max_size=4))
    cut = data.draw(st.integers(len(clean) // 2, len(clean)))
    buf = bytearray(clean)
    for at, value in edits:
        buf[at] = value
    case = Path(tempfile.mkdtemp(dir=tmp_path))
    src = case / "src"
    src.write_bytes(bytes(buf[:cut]))
    out = case / "out"
    try:
        paths = fetch(src, out)
    except FetchError as err:
        assert "\n" not in str(err) and str(err).startswith(str(src))
        assert not out.exists()
    else:
        assert [p.name for p in paths] == sorted(CLIPS) or paths  # a name edit still lists
        assert verify_mocap(out) == paths
    assert leftovers(out) == ["src"]


# ---------------------------------------------------------------------------------------------
# The command


def test_command_prints_a_summary_and_errors_as_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "a.tar.xz"
    src.write_bytes(make_tar(github_members(), "xz"))
    out = tmp_path / "out"
    assert main(["mocap", "fetch", "--from", str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith(f"{out}: 4 clips (") and "MD5SUMS" in cap.out
    assert "unpack: " in cap.err  # the progress bar's closing line
    assert_fetched(sorted(out.glob("*.bvh")), out)

    src.write_bytes(b"PK\x03\x04 not really")
    assert main(["mocap", "fetch", "--from", str(src), "--out", str(out), "--quiet"]) == 1
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and cap.err.startswith(f"wiimocapd mocap: error: {src}: ")
    assert cap.out == ""
    assert_fetched(sorted(out.glob("*.bvh")), out)


def test_help_names_the_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["mocap", "fetch", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for needle in ("--from URL|ARCHIVE|DIR", "--out DIR", DATASET_COMMIT, "CC BY-NC 4.0",
                   "XDG_CACHE_HOME", "MD5SUMS"):
        assert needle in " ".join(text.split()), needle


# ---------------------------------------------------------------------------------------------
# The progress bar


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_bar_off_a_terminal_prints_few_lines() -> None:
    stream, clock = io.StringIO(), _Clock()
    bar = ProgressBar(stream, clock=clock)
    for i in range(1, 1001):  # 100 s of download in 0.1 s steps
        clock.t = i / 10
        bar("download", i * 1000, 1_000_000)
    bar("download", 1_000_000, 1_000_000)  # repeated closing call: no second summary
    bar("unpack", 0, None)
    clock.t += 2
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 13  # 10 (at 0.1, 10.1, ... 90.1 s), the summary; unpack start + summary
    assert lines[0].startswith("download [") and "0.0/1.0 MB" in lines[0]
    assert lines[-3] == "download: 1.0 MB in 99.9 s"
    assert lines[-2] == "unpack 0.0 MB" and lines[-1] == "unpack: 0.0 MB in 2.0 s"


def test_progress_bar_on_a_terminal_redraws_one_line() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream, clock = Tty(), _Clock()
    bar = ProgressBar(stream, clock=clock)
    for i in range(11):
        clock.t = i
        bar("unpack", i * 10, 100)
    text = stream.getvalue()
    assert text.count("\n") == 1 and text.count("\r\x1b[K") == 11
    assert "[############............]  50%" in text and text.endswith("unpack: 0.0 MB in "
                                                                       "10.0 s\n")
