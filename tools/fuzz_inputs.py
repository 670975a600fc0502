"""Fuzz every file the project reads (tools/fuzz-inputs): a generated corpus of malformed
recordings, model files, databases, TOML configs and BVH clips, each run through the commands
that read it, one process per run with a timeout and a memory cap.

The corpus is generated from the fixtures by a seeded set of mutators (byte flips, truncation,
structure-aware edits: timestamps, gaps, lengths, devices; archive members, dtypes, shapes,
header fields, zip bombs; TOML values and nesting; BVH frame counts, frame times, offsets,
nesting). Each input runs through its consumers (``wiimocapd inspect``, ``capture --replay
--fast``, ``run``, ``export``, ``train --database``, ``synth``, ``database``, the config
loader, the SIGHUP reload path) in a forked child of a process that has imported wiimocapd once
(so a run costs the work, not the imports): ``RLIMIT_AS`` caps its address space, a timeout
kills it, ``wait4`` gives its peak RSS. A run ends as

* ``ok``: exit 0 (the input was still valid);
* ``clean error``: exit 1/2 with one ``wiimocapd ...: error:`` line and no traceback;
* ``traceback``: a Python traceback, another exit status or a signal;
* ``hang``: still running at the timeout;
* ``over-memory``: peak RSS over the limit, or a MemoryError.

Usage: tools/fuzz-inputs [--n-per-kind N] [--seed S] [--timeout S] [--memory-mib M]
[--keep DIR] [--only KIND,...]; prints the counts per kind and every input that was not ok or
a clean error.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "fixtures"
MODEL = ROOT / "wiimocapd" / "data" / "default-model.npz"
HID = FIX / "sim-4x-swing.hid"
DEMO_HID = FIX / "demo.hid"
CONFIG = ROOT / "systemd" / "wiimocapd.toml"
BVHS = sorted((FIX / "mocap").glob("*.bvh"))
KINDS = ("recording", "model", "database", "config", "bvh")


# --------------------------------------------------------------------------------- mutators

def flip_bytes(rng: random.Random, data: bytes, n: int | None = None) -> bytes:
    b = bytearray(data)
    for _ in range(n or rng.randint(1, 20)):
        if b:
            b[rng.randrange(len(b))] = rng.randrange(256)
    return bytes(b)


def truncate(rng: random.Random, data: bytes) -> bytes:
    return data[: rng.randrange(max(1, len(data)))]


def splice(rng: random.Random, data: bytes) -> bytes:
    if len(data) < 4:
        return data * 2
    a, b = sorted(rng.randrange(len(data)) for _ in range(2))
    c = rng.randrange(len(data))
    return data[:c] + data[a:b] + data[c:]


def byte_mutation(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    kind = rng.choice(["flip", "truncate", "splice", "flip-many", "junk-prefix", "junk-suffix"])
    if kind == "flip":
        return kind, flip_bytes(rng, data)
    if kind == "flip-many":
        return kind, flip_bytes(rng, data, max(1, len(data) // 50))
    if kind == "truncate":
        return kind, truncate(rng, data)
    if kind == "splice":
        return kind, splice(rng, data)
    junk = rng.randbytes(rng.randint(1, 4096))
    return kind, (junk + data) if kind == "junk-prefix" else (data + junk)


# -- recordings (hid-recorder text) ----------------------------------------------------------

def recording_seed(seconds: float = 2.0) -> list[str]:
    """The first ``seconds`` of sim-4x-swing.hid (4 remotes): every structure, few lines."""
    out = []
    for line in HID.read_text().splitlines():
        if line.startswith("E:"):
            sec, usec = line.split()[1].split(".")
            if int(sec) + int(usec) / 1e6 > seconds:
                continue
        out.append(line)
    return out


def _e_lines(lines: list[str]) -> list[int]:
    return [i for i, line in enumerate(lines) if line.startswith("E:")]


def _set_ts(line: str, ts: str) -> str:
    parts = line.split()
    parts[1] = ts
    return " ".join(parts)


def _ts(t: float) -> str:
    sec, usec = divmod(round(t * 1e6), 1_000_000)
    return f"{sec:06d}.{usec:06d}"


def _time_of(line: str) -> float:
    s, u = line.split()[1].split(".")
    return int(s) + int(u) / 1e6


def recording_mutations() -> list[tuple[str, Callable[[random.Random, list[str]], str | bytes]]]:
    def lines_out(lines: list[str]) -> str:
        return "\n".join(lines) + "\n"

    def huge_timestamp(r, L):
        i = r.choice(_e_lines(L))
        L[i] = _set_ts(L[i], "9" * r.choice([11, 20, 400, 5000]) + ".000000")
        return lines_out(L)

    def gap(r, L):  # everything after a point jumps by days
        es = _e_lines(L)
        cut = r.choice(es[len(es) // 4:])
        shift = r.choice([3.0, 60.0, 3600.0, 11 * 86400.0, 1e8])
        for i in es:
            if i >= cut:
                L[i] = _set_ts(L[i], _ts(_time_of(L[i]) + shift))
        return lines_out(L)

    def scale_time(r, L):  # the whole recording in slow motion
        k = r.choice([10.0, 1000.0, 1e6])
        for i in _e_lines(L):
            L[i] = _set_ts(L[i], _ts(_time_of(L[i]) * k))
        return lines_out(L)

    def back_in_time(r, L):
        i = r.choice(_e_lines(L)[10:])
        L[i] = _set_ts(L[i], "000000.000000")
        return lines_out(L)

    def bad_ts(r, L):
        i = r.choice(_e_lines(L))
        L[i] = _set_ts(L[i], r.choice(["-1.000000", "1.5", "abc", "1.0000001", "1e9.000000",
                                       "٣.000000", "0x10.000000", ""]))
        return lines_out(L)

    def bad_length(r, L):
        i = r.choice([k for k, line in enumerate(L) if line.startswith(("E:", "R:"))])
        parts = L[i].split()
        k = 2 if parts[0] == "E:" else 1
        if len(parts) > k:
            parts[k] = r.choice(["0", "99999999", "-3", "1" * 50, "x", str(int(parts[k]) + 1)])
        L[i] = " ".join(parts)
        return lines_out(L)

    def bad_hex(r, L):
        i = r.choice(_e_lines(L))
        parts = L[i].split()
        parts[-1] = r.choice(["zz", "123", "", "0x1", "ff" * 40000])
        L[i] = " ".join(parts)
        return lines_out(L)

    def other_device(r, L):  # the I: lines of a keyboard, a gamepad, a Pro Controller
        ids = r.choice(["3 046d c31c", "5 057e 0330", "5 057e 2009", "3 054c 05c4", "0 0 0"])
        name = r.choice(["Some Keyboard", "Nintendo RVL-CNT-01-UC", "Pro Controller", ""])
        which = r.random() < 0.5
        for i, line in enumerate(L):
            if line.startswith("I:") and (which or r.random() < 0.5):
                L[i] = f"I: {ids}"
            if line.startswith("N:") and (which or r.random() < 0.5):
                L[i] = f"N: {name}"
        return lines_out(L)

    def many_devices(r, L):
        extra = []
        for d in range(r.choice([5, 63, 64, 1000])):
            extra += [f"D: {d}", "R: 1 00", "N: x", "I: 5 057e 0306"]
        return lines_out(extra + L)

    def device_index(r, L):
        return lines_out([f"D: {r.choice(['-1', '99999999999', '4294967296', 'a', ''])}"] + L)

    def drop_lines(r, L):
        kind = r.choice(["R:", "I:", "N:", "D:"])
        return lines_out([line for line in L if not line.startswith(kind) or r.random() < 0.3])

    def shuffle_lines(r, L):
        es = _e_lines(L)
        seg = es[r.randrange(len(es) - 50):][:50]
        vals = [L[i] for i in seg]
        r.shuffle(vals)
        for i, v in zip(seg, vals, strict=True):
            L[i] = v
        return lines_out(L)

    def header_after_events(r, L):
        return lines_out(L + ["R: 2 05 01", "I: 5 057e 0306"])

    def long_line(r, L):
        n = r.choice([70_000, 1_000_000, 20_000_000])
        return lines_out(L[: r.randrange(len(L))]) + ("# " + "x" * n if r.random() < 0.5
                                                      else "E: 000001.000000 1 " + "00 " * (n // 3))

    def comments_flood(r, L):
        return lines_out(L[:5] + ["# " + "c" * 200] * r.choice([1000, 200_000]) + L[5:])

    def empty(r, L):
        return r.choice(["", "\n\n\n", "# only a comment\n", "#\n" * 100])

    def header_only(r, L):
        return lines_out([line for line in L if not line.startswith("E:")])

    def one_event(r, L):
        es = _e_lines(L)
        keep = set(es[:1])
        return lines_out([line for i, line in enumerate(L) if i not in es or i in keep])

    def same_instant(r, L):
        for i in _e_lines(L):
            L[i] = _set_ts(L[i], "000005.000000")
        return lines_out(L)

    def binary(r, L):
        return r.randbytes(r.choice([10, 1000, 100_000]))

    def utf(r, L):
        text = lines_out(L)
        return r.choice([text.encode("utf-16"), b"\xff\xfe" + text.encode(), text.encode()[:-3]
                         + b"\xc3\x28\n", text.replace("\n", "\r\n").encode(),
                         text.encode().replace(b"\n", b"\x00\n", 7)])

    def reports_garbage(r, L):  # well-formed lines carrying nonsense reports
        for i in r.sample(_e_lines(L), 100):
            n = r.choice([1, 2, 6, 22, 23, 200])
            data = bytes([r.choice([0x20, 0x21, 0x22, 0x30, 0x31, 0x35, 0x3d, 0x3f, 0xff])]) + \
                r.randbytes(n - 1)
            parts = L[i].split()
            L[i] = " ".join(parts[:2] + [str(n), data.hex(" ")])
        return lines_out(L)

    def bytes_level(r, L):
        return byte_mutation(r, lines_out(L).encode())[1]

    return [(f.__name__, f) for f in (
        huge_timestamp, gap, scale_time, back_in_time, bad_ts, bad_length, bad_hex, other_device,
        many_devices, device_index, drop_lines, shuffle_lines, header_after_events, long_line,
        comments_flood, empty, header_only, one_event, same_instant, binary, utf,
        reports_garbage, bytes_level, bytes_level, bytes_level)]


# -- model and database archives ---------------------------------------------------------------

def read_archive(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def write_raw(path: Path, members: dict[str, np.ndarray | bytes], *, compress: bool = True
              ) -> None:
    """An archive exactly as given (any dtype, any bytes), as a hostile tool would write."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, arr in members.items():
            if isinstance(arr, bytes):
                zf.writestr(name, arr)
            else:
                buf = io.BytesIO()
                np.save(buf, arr, allow_pickle=True)
                zf.writestr(name if name.endswith(".npy") else f"{name}.npy", buf.getvalue())


def unhashed(r: random.Random, members: dict[str, Any]) -> dict[str, Any]:
    """Half the time, the members with the header's content hash removed (a file from before
    hashes existed), so that the checks behind the hash are reached too."""
    if r.random() < 0.5 or "__header__" not in members:
        return members
    try:
        h = header_of(members)
    except (ValueError, UnicodeDecodeError):
        return members
    h.pop("content_sha256", None)
    return with_header(members, h)


def header_of(members: dict[str, Any]) -> dict[str, Any]:
    return json.loads(bytes(members["__header__"]).decode())


def with_header(members: dict[str, Any], header: dict[str, Any]) -> dict[str, Any]:
    raw = json.dumps(header).encode()
    return {**members, "__header__": np.frombuffer(raw, dtype=np.uint8)}


def archive_mutations(kind: str) -> list[tuple[str, Callable[[random.Random, dict, Path], None]]]:
    """Each writes a damaged archive to ``out`` from the seed's members."""

    def header_edit(field_path: list[str], values: list[Any], resign: bool):
        def mut(r, m, out):
            h = header_of(m)
            node = h
            for k in field_path[:-1]:
                node = node.setdefault(k, {}) if isinstance(node, dict) else node
            if isinstance(node, dict):
                node[field_path[-1]] = r.choice(values)
            members = unhashed(r, with_header(m, h))
            if resign:  # a valid content hash: only the loader's own checks can refuse it
                from wiimocapd.model.io import HASH_KEY, save_model
                h.pop(HASH_KEY, None)
                save_model(out, {k: v for k, v in members.items() if k != "__header__"}, h)
            else:
                write_raw(out, members)
        return mut

    def array_edit(mut_arr: Callable[[random.Random, np.ndarray], np.ndarray], resign: bool):
        def mut(r, m, out):
            keys = [k for k in m if k != "__header__"]
            k = r.choice(keys)
            members = unhashed(r, {**m, k: mut_arr(r, m[k])})
            if resign:
                from wiimocapd.model.io import HASH_KEY, save_model
                h = header_of(m)
                h.pop(HASH_KEY, None)
                try:
                    save_model(out, {a: b for a, b in members.items() if a != "__header__"}, h)
                    return
                except ValueError:  # save_model refuses what it cannot write: write raw
                    pass
            write_raw(out, members)
        return mut

    def as_dtype(dtype: str):
        def f(r, a):
            try:
                return a.astype(dtype)
            except (TypeError, ValueError):
                return np.zeros(a.shape, dtype=dtype)
        return f

    def scale(r, a):
        return (a * r.choice([1e30, -1e30, 1e-300, 0.0])) if a.dtype.kind == "f" else a

    def nonfinite(r, a):
        if a.dtype.kind != "f" or a.size == 0:
            return a
        b = a.copy()
        b.flat[r.randrange(b.size)] = r.choice([np.nan, np.inf, -np.inf])
        return b

    def reshape(r, a):
        if a.size == 0:
            return np.zeros((3, 3))
        return r.choice([a.reshape(-1), a.reshape(-1)[:-1], np.concatenate([a.reshape(-1)] * 2),
                         a.reshape(-1)[:, None], np.zeros((0,) + a.shape[1:], a.dtype)])

    def obj(r, a):
        return np.array([{"x": 1}], dtype=object)

    def text_array(r, a):
        return np.array(["hello", "world"])

    def structured(r, a):
        return np.zeros(3, dtype=[("a", "f8"), ("b", "i4")])

    def non_npy_member(r, m, out):
        write_raw(out, {**m, r.choice(["notes.txt", "dir/", "../up.npy", "a b.npy", "x.npz"]):
                        b"hello"})

    def drop_member(r, m, out):
        keys = list(m)
        k = r.choice(keys)
        write_raw(out, {a: b for a, b in unhashed(r, m).items() if a != k})

    def duplicate_member(r, m, out):
        import warnings

        warnings.filterwarnings("ignore", "Duplicate name", UserWarning)
        with zipfile.ZipFile(out, "w") as zf:
            for name, arr in [*m.items(), *list(m.items())[:2]]:
                buf = io.BytesIO()
                np.save(buf, arr)
                zf.writestr(f"{name}.npy", buf.getvalue())

    def zip_bomb(r, m, out):
        n = r.choice([256 << 20, 1 << 30, 4 << 30])
        target = r.choice([k for k in m if k != "__header__"])
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, arr in unhashed(r, m).items():
                if name != target:
                    buf = io.BytesIO()
                    np.save(buf, arr)
                    zf.writestr(f"{name}.npy", buf.getvalue())
            with zf.open(f"{target}.npy", "w", force_zip64=True) as fh:
                hd = np.lib.format.header_data_from_array_1_0(np.zeros(1))
                hd["shape"] = (n // 8,)
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, hd)
                fh.write(buf.getvalue())
                block = bytes(1 << 20)
                real = n <= 1 << 30 and r.random() < 0.5  # all its zeros, or a lying header
                for _ in range(n >> 20 if real else 8):
                    fh.write(block)

    def lying_header(r, m, out):  # the .npy header declares more or less than the data
        k = r.choice([k for k in m if k != "__header__"])
        a = np.asarray(m[k])
        buf = io.BytesIO()
        np.save(buf, a)
        data = buf.getvalue()
        data = data.replace(str(a.shape).encode(), str((a.size * 3,)).encode(), 1) \
            if r.random() < 0.5 else data[: len(data) - max(1, a.nbytes // 2)]
        members = {n: v for n, v in unhashed(r, m).items() if n != k}
        write_raw(out, {**members, f"{k}.npy": data})

    def header_bytes(r, m, out):
        raw = r.choice([b"{not json", b"\xff\xfe\x00", b"[1,2,3]", b"{}", b"null",
                        b'{"format": "wiimocapd.pose_model", "version": 1}',
                        b"[" * 100_000 + b"]" * 100_000, b'{"a": "' + b"x" * 20_000_000 + b'"}'])
        write_raw(out, {**m, "__header__": np.frombuffer(raw, dtype=np.uint8)})

    def header_dtype(r, m, out):
        write_raw(out, {**m, "__header__": np.zeros((4, 4), dtype=r.choice(["f8", "u1"]))})

    def encrypted_flag(r, m, out):
        write_raw(out, m)
        blob = bytearray(out.read_bytes())
        at = blob.rfind(b"PK\x01\x02")
        blob[at + 8] |= 0x01
        out.write_bytes(bytes(blob))

    def raw_bytes(r, m, out):
        write_raw(out, m)
        out.write_bytes(byte_mutation(r, out.read_bytes())[1])

    def not_zip(r, m, out):
        out.write_bytes(r.choice([b"", b"PK", r.randbytes(1000), MODEL.read_bytes()[:22],
                                  b"\x93NUMPY\x01\x00" + r.randbytes(100)]))

    muts: list[tuple[str, Callable[[random.Random, dict, Path], None]]] = [
        ("non-npy-member", non_npy_member), ("drop-member", drop_member),
        ("duplicate-member", duplicate_member), ("zip-bomb", zip_bomb),
        ("lying-npy-header", lying_header), ("header-bytes", header_bytes),
        ("header-dtype", header_dtype), ("encrypted-flag", encrypted_flag),
        ("bytes", raw_bytes), ("bytes", raw_bytes), ("bytes", raw_bytes), ("not-zip", not_zip),
    ]
    for resign in (False, True):
        tag = "+hash" if resign else ""
        muts += [
            (f"dtype-int8{tag}", array_edit(as_dtype("i1"), resign)),
            (f"dtype-f2{tag}", array_edit(as_dtype("f2"), resign)),
            (f"dtype-c16{tag}", array_edit(as_dtype("c16"), resign)),
            (f"dtype-bool{tag}", array_edit(as_dtype("?"), resign)),
            (f"scale{tag}", array_edit(scale, resign)),
            (f"nonfinite{tag}", array_edit(nonfinite, resign)),
            (f"reshape{tag}", array_edit(reshape, resign)),
            ("object-array", array_edit(obj, False)),
            ("text-array", array_edit(text_array, False)),
            ("structured-array", array_edit(structured, False)),
        ]
        if kind == "model":
            muts += [
                (f"lags{tag}", header_edit(["lags"], [[0, 1_000_000], [-1], [], list(range(200)),
                                                      [0, 601], [0.5], "x", None, [True]],
                                           resign)),
                (f"params-lags{tag}", header_edit(["params", "lags"],
                                                  [[0, 1_000_000], [0, 3], "bad", None], resign)),
                (f"method{tag}", header_edit(["method"], ["nope", 3, None, "knn", "xie2008"],
                                             resign)),
                (f"joints{tag}", header_edit(["jointset", "joints"],
                                             [[], ["a"], ["x"] * 1000, 5, None], resign)),
                (f"parents{tag}", header_edit(["jointset", "parents"],
                                              [[5] * 18, [-1] * 18, [], "p"], resign)),
                (f"layout{tag}", header_edit(["layout"], [{}, [], None, "x", {"sensors": 3}],
                                             resign)),
                (f"used-sensors{tag}", header_edit(["used_sensors"],
                                                   [[], ["nope"], None, ["forearm_l"] * 50],
                                                   resign)),
                (f"smoothing{tag}", header_edit(["smoothing", "cutoff_hz"],
                                                [1e9, -1, "x", None, 29.99, 0], resign)),
                (f"rate{tag}", header_edit(["rate_hz"], [0, -60, 1e-300, 1e300, "x"], resign)),
                (f"params{tag}", header_edit(["params"], [None, [], {"hidden": [10 ** 9]},
                                                          {"n_nets": -1}], resign)),
                (f"version{tag}", header_edit(["version"], [2, 0, True, "1", None], resign)),
            ]
        else:
            muts += [
                (f"clips{tag}", header_edit(["clips"], [None, "x", [{}] * 3, []], resign)),
                (f"layout{tag}", header_edit(["layout"], [{}, None, "x"], resign)),
                (f"rate{tag}", header_edit(["rate_hz"], [0, -1, "x", None, 1e300], resign)),
                (f"joints{tag}", header_edit(["jointset", "joints"], [[], None, ["a"] * 500],
                                             resign)),
                (f"seed{tag}", header_edit(["seed"], ["x", None, 1e300], resign)),
            ]
    return muts


# -- configs (TOML) ----------------------------------------------------------------------------

CONFIG_VALUES = ["nan", "inf", "-inf", "-0.0", "0", "-1", "1e308", "99999999999999999999",
                 "true", '""', '"x"', "[]", "{}", '"' + "x" * 10_000 + '"', "0.5", "2",
                 "1979-05-27T07:32:00Z", "[1, [2, [3]]]", '"tcp://0.0.0.0:5556"',
                 '["tcp://*:5556"]', '["ipc:///tmp/\\u0000x"]', '["tcp://[::1]:*"]',
                 '"/var/lib/wiimocapd/modle.npz"', '"../../../etc/passwd"', "0x10", "1_000"]
CONFIG_KEYS = {
    "capture": ["rate_hz", "stale_after_ms", "reconnect_after_s", "scan_interval_s", "x"],
    "smoothing": ["filter", "cutoff_hz", "min_cutoff_hz", "beta", "d_cutoff_hz"],
    "publish": ["endpoints", "allow_remote", "sndhwm", "max_subscribers",
                "curve_secret_key_file", "curve_client_keys_file"],
    "model": ["path", "fallback_to_bundled"],
    "logging": ["level", "json"],
}


def config_mutations() -> list[tuple[str, Callable[[random.Random, str], str | bytes]]]:
    def value(r, text):
        sec = r.choice(list(CONFIG_KEYS))
        keys = CONFIG_KEYS[sec]
        lines = [f"[{sec}]"] + [f"{k} = {r.choice(CONFIG_VALUES)}"
                                for k in r.sample(keys, r.randint(1, min(3, len(keys))))]
        return "\n".join(lines) + "\n"

    def on_example(r, text):
        out = []
        for line in text.splitlines():
            if "=" in line and not line.lstrip().startswith("#") and r.random() < 0.3:
                k = line.split("=")[0]
                line = f"{k}= {r.choice(CONFIG_VALUES)}"
            out.append(line)
        return "\n".join(out) + "\n"

    def nesting(r, text):
        n = r.choice([33, 500, 5000, 100_000])
        return r.choice(["x = " + "[" * n + "]" * n, "x = " + "{a = " * n + "1" + "}" * n,
                         "[" + ".".join(["a"] * n) + "]\nk = 1", "x = " + "[" * n]) + "\n"

    def slots(r, text):
        out = []
        slots = ["0", "1", "3", "4", "-1", "true", "1e9", '"0"']
        addresses = ['"00:1F:32:AA:BB:CC"', '"zz"', "1", '""']
        remotes = ['"forearm_l"', '"head"', "[]", '"shin_r"']
        for _ in range(r.choice([1, 5, 1000])):
            out.append("[[controllers.slot]]")
            out.append(f"slot = {r.choice(slots)}")
            out.append(f"address = {r.choice(addresses)}")
            out.append(f"remote = {r.choice(remotes)}")
        return "\n".join(out) + "\n"

    def duplicate_keys(r, text):
        return "[capture]\nrate_hz = 60\nrate_hz = 30\n[capture]\nx = 1\n"

    def big(r, text):
        return "# " + "x" * r.choice([10_000, 2_000_000]) + "\n" + text

    def junk(r, text):
        return r.choice([r.randbytes(500), b"\xff\xfe[x]", "[capture]\nrate_hz = \u00e9\n",
                         "\x00" * 100, "=\n" * 1000])

    def bytes_level(r, text):
        return byte_mutation(r, text.encode())[1]

    return [(f.__name__, f) for f in (value, value, value, on_example, on_example, nesting,
                                      slots, duplicate_keys, big, junk, bytes_level, bytes_level)]


# -- BVH -------------------------------------------------------------------------------------

def bvh_mutations() -> list[tuple[str, Callable[[random.Random, str], str | bytes]]]:
    def split(text: str) -> tuple[str, list[str], list[str]]:
        head, motion = text.split("MOTION", 1)
        lines = motion.strip().splitlines()
        return head, lines[:2], lines[2:]

    def join(head: str, hdr: list[str], rows: list[str]) -> str:
        return head + "MOTION\n" + "\n".join(hdr + rows) + "\n"

    def frames(r, text):
        head, hdr, rows = split(text)
        counts = ["1", "0", "-1", str(len(rows) + 1), "1" + "0" * 30, "x", "9" * 5000]
        hdr[0] = f"Frames: {r.choice(counts)}"
        return join(head, hdr, rows)

    def frame_time(r, text):
        head, hdr, rows = split(text)
        times = ["0", "-1", "nan", "inf", "1e-300", "10", "1e6", "0.2", "60", "x"]
        hdr[1] = f"Frame Time: {r.choice(times)}"
        return join(head, hdr, rows)

    def few_rows(r, text):
        head, hdr, rows = split(text)
        n = r.choice([0, 1, 2, 3])
        return join(head, [f"Frames: {n}", hdr[1]], rows[:n])

    def zero_offsets(r, text):
        import re
        head, hdr, rows = split(text)
        return join(re.sub(r"OFFSET\s+\S+\s+\S+\s+\S+", "OFFSET 0 0 0", head), hdr, rows)

    def rotations_only(r, text):
        from wiimocapd.skeleton.bvh import BVHClip, format_bvh, parse_bvh
        c = parse_bvh(text)
        cols = []
        for j, (jt, s) in enumerate(zip(c.joints, c.channel_start(), strict=True)):
            keep = [k for k, ch in enumerate(jt.channels) if j == 0 or ch.endswith("rotation")]
            cols += [int(s) + k for k in keep]
            jt.channels = [jt.channels[k] for k in keep]
            if r.random() < 0.7:
                jt.offset = np.zeros(3)
        return format_bvh(BVHClip(c.joints, c.frame_time_s, c.motion[:, cols]))

    def bad_values(r, text):
        head, hdr, rows = split(text)
        i = r.randrange(len(rows))
        parts = rows[i].split()
        parts[r.randrange(len(parts))] = r.choice(["nan", "inf", "x", "1e400", "--1", ""])
        rows[i] = " ".join(parts)
        return join(head, hdr, rows)

    def channels(r, text):
        count = r.choice(["100000000", "-1", "7", "0", "x"])
        return text.replace("CHANNELS 6", f"CHANNELS {count}", 1)

    def nesting(r, text):
        n = r.choice([200, 5000, 50_000])
        rot = "CHANNELS 3 Zrotation Xrotation Yrotation\n"
        body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n{rot}" for i in range(n)) + "}\n" * n
        return ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition "
                "Zrotation Xrotation Yrotation\n" + body
                + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n" + " ".join(["0"] * (6 + 3 * n)) + "\n")

    def wide(r, text):  # thousands of joints side by side
        n = r.choice([1000, 20_000])
        rot = "CHANNELS 3 Zrotation Xrotation Yrotation\n"
        body = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n{rot}}}\n" for i in range(n))
        rows = "\n".join(" ".join(["0"] * (3 + 3 * n)) for _ in range(r.choice([2, 40])))
        return ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
                + body + f"}}\nMOTION\nFrames: {rows.count(chr(10)) + 1}\nFrame Time: 0.01\n"
                + rows + "\n")

    def many_rows(r, text):  # valid, only long: up to ~1 minute of take (synthesis is linear,
        head, hdr, rows = split(text)  # ~0.2 s per second of take: longer would only be slow)
        k = r.choice([5, 10])
        return join(head, [f"Frames: {len(rows) * k}", hdr[1]], rows * k)

    def structure(r, text):
        return r.choice([text.replace("{", "", 1), text.replace("}", "", 2), text.replace(
            "MOTION", "", 1), text.replace("ROOT", "JOINT", 1), text.replace("HIERARCHY", "", 1),
            text.replace("End Site", "End Sight", 1), text + "ROOT again\n{\n}\n", ""])

    def junk(r, text):
        return r.choice([r.randbytes(1000), text.encode("utf-16"), text.encode("latin-1",
                         "replace") + b"\xff" * 10, "\x00".join(text[:2000])])

    def bytes_level(r, text):
        return byte_mutation(r, text.encode())[1]

    return [(f.__name__, f) for f in (frames, frame_time, few_rows, zero_offsets, rotations_only,
                                      bad_values, channels, nesting, wide, many_rows, structure,
                                      junk, bytes_level, bytes_level)]


# ---------------------------------------------------------------------------------- corpus

@dataclass
class Input:
    kind: str
    mutation: str
    path: Path


def build_corpus(out: Path, n_per_kind: int, seed: int, kinds: tuple[str, ...]) -> list[Input]:
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    corpus: list[Input] = []

    def emit(kind: str, mutation: str, data: str | bytes, ext: str) -> None:
        path = out / f"{kind}-{len(corpus):04d}-{mutation}.{ext}"
        path.write_bytes(data.encode("utf-8", "surrogateescape") if isinstance(data, str)
                         else data)
        corpus.append(Input(kind, mutation, path))

    if "recording" in kinds:
        seed_lines = recording_seed()
        muts = recording_mutations()
        for i in range(n_per_kind):
            name, f = muts[i % len(muts)]
            emit("recording", name, f(rng, list(seed_lines)), "hid")
    for kind, src in (("model", MODEL), ("database", out / "seed-database.npz")):
        if kind not in kinds:
            continue
        if kind == "database":
            make_seed_database(src)
        members = read_archive(src)
        muts = archive_mutations(kind)
        for i in range(n_per_kind):
            name, f = muts[i % len(muts)]
            path = out / f"{kind}-{len(corpus):04d}-{name}.npz"
            try:
                f(rng, dict(members), path)
            except Exception as err:  # noqa: BLE001 - a mutator that cannot apply: raw bytes
                path.write_bytes(flip_bytes(rng, src.read_bytes()))
                name += f"(fallback:{type(err).__name__})"
            corpus.append(Input(kind, name, path))
    if "config" in kinds:
        text = CONFIG.read_text()
        muts = config_mutations()
        for i in range(n_per_kind):
            name, f = muts[i % len(muts)]
            emit("config", name, f(rng, text), "toml")
    if "bvh" in kinds:
        small = [p for p in BVHS if p.stat().st_size < 150_000] or BVHS
        muts = bvh_mutations()
        for i in range(n_per_kind):
            name, f = muts[i % len(muts)]
            emit("bvh", name, f(rng, rng.choice(small).read_text()), "bvh")
    return corpus


def make_seed_database(path: Path) -> None:
    if path.exists():
        return
    import structlog

    from wiimocapd.training.dataset import build_from_bvh

    with structlog.testing.capture_logs():
        build_from_bvh([min(BVHS, key=lambda p: p.stat().st_size)]).save(path)


# ------------------------------------------------------------------------------------ runner

def consumers(inp: Input, work: Path, i: int) -> list[tuple[str, list[str] | Callable[[], int]]]:
    """The commands that read this kind of file (argv for ``wiimocapd``, or a function)."""
    f = str(inp.path)
    ipc = f"ipc://{work}/fuzz-{i}.sock"
    if inp.kind == "recording":
        out = [("inspect", ["inspect", "--json", f]),
               ("capture", ["capture", "--replay", f, "--fast", "--jsonl"])]
        if i % 5 == 0:
            out.append(("run", ["run", "--replay", f, "--fast", "--model", str(MODEL),
                                "--pub", ipc]))
        if i % 5 == 1:
            out.append(("export", ["export", "--model", str(MODEL), "--hid", f, "--out",
                                   str(work / f"x{i}.bvh")]))
        return out
    if inp.kind == "model":
        out = [("run", ["run", "--replay", str(DEMO_HID), "--fast", "--seconds", "0.5",
                        "--model", f, "--pub", ipc]),
               ("reload", lambda: reload_path(f))]
        if i % 3 == 0:
            out.append(("export", ["export", "--model", f, "--hid", str(DEMO_HID), "--out",
                                   str(work / f"x{i}.bvh")]))
        return out
    if inp.kind == "database":
        return [("train", ["train", "--database", f, "--method", r, "--out",
                           str(work / f"m{i}.npz")]) for r in (("ridge",) if i % 2 else
                                                               ("ridge", "mean"))]
    if inp.kind == "config":
        return [("load_config", lambda: load_config_path(f)),
                ("run", ["run", "--config", f, "--replay", str(DEMO_HID), "--fast", "--seconds",
                         "0.5", "--model", str(MODEL), "--pub", ipc])]
    return [("synth", ["synth", "--out", str(work / f"s{i}"), f]),
            ("database", ["database", "--bvh", f, "--out", str(work / f"d{i}.npz")])]


def reload_path(path: str) -> int:
    """What the daemon's reload thread does with a new model file: load, check, build the
    live estimator and run it once. WiimocapError is the clean refusal it logs."""
    from wiimocapd.config import parse_config
    from wiimocapd.daemon import load_fitted_model
    from wiimocapd.errors import WiimocapError

    try:
        from wiimocapd.daemon import ready_stream
    except ImportError:  # an older tree (comparing against it): what its tick thread did
        def ready_stream(fitted: Any, config: Any) -> Any:
            est = fitted.new_stream(config)
            n = len(fitted.perm)
            est.step(np.zeros((n, 3)), np.ones(n, dtype=bool))
            return est

    config = parse_config({})
    try:
        fitted = load_fitted_model(config, path, config.controllers.sensor_names)
        ready_stream(fitted, config)
    except WiimocapError as err:
        print(f"wiimocapd reload: error: {err}", file=sys.stderr)
        return 1
    return 0


def load_config_path(path: str) -> int:
    from wiimocapd.config import load_config
    from wiimocapd.errors import WiimocapError

    try:
        load_config(path)
    except WiimocapError as err:
        print(f"wiimocapd config: error: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1
    return 0


@dataclass
class Result:
    inp: Input
    consumer: str
    outcome: str
    seconds: float
    peak_mib: float
    detail: str


def run_one(inp: Input, name: str, what: list[str] | Callable[[], int], work: Path,
            timeout_s: float, memory_mib: int) -> Result:
    err_path = work / "stderr.txt"
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # child: cap, redirect, run, report by exit status
        try:
            os.setpgid(0, 0)
            cap = memory_mib * 2 << 20  # address space; peak RSS is judged from wait4 below
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
            fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(fd, 2)
            sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
            sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115
            if callable(what):
                rc = what()
            else:
                from wiimocapd.cli import main

                rc = main(list(what))
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 1
        except MemoryError:
            traceback.print_exc()
            rc = 97
        except BaseException:  # noqa: BLE001 - anything else escaping is what we count
            traceback.print_exc()
            rc = 98
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc if isinstance(rc, int) else 1)
    deadline = t0 + timeout_s
    status = rusage = None
    while True:
        got, st, ru = os.wait4(pid, os.WNOHANG)
        if got == pid:
            status, rusage = st, ru
            break
        if time.monotonic() > deadline:
            os.killpg(pid, signal.SIGKILL)
            _, status, rusage = os.wait4(pid, 0)
            break
        time.sleep(0.01)
    seconds = time.monotonic() - t0
    peak = rusage.ru_maxrss / 1024 if rusage else float("nan")
    stderr = err_path.read_text(errors="replace") if err_path.exists() else ""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("wiimocapd ") and ": error:" in ln]
    if seconds >= timeout_s:
        outcome, detail = "hang", f"killed after {timeout_s:g} s"
    elif peak > memory_mib or "MemoryError" in stderr:
        outcome, detail = "over-memory", f"peak {peak:.0f} MiB"
    elif os.WIFSIGNALED(status):
        outcome, detail = "traceback", f"signal {os.WTERMSIG(status)}"
    elif "Traceback (most recent call last)" in stderr:
        outcome, detail = "traceback", stderr.strip().splitlines()[-1][:200]
    else:
        rc = os.WEXITSTATUS(status)
        if rc == 0:
            outcome, detail = "ok", ""
        elif rc in (1, 2) and len(errors) == 1:
            outcome, detail = "clean error", errors[0][:200]
        elif rc in (1, 2) and rc == 2 and any("usage:" in ln for ln in lines):
            outcome, detail = "clean error", lines[-1][:200]
        else:
            outcome, detail = "traceback", f"exit {rc}: " + (" | ".join(lines[-3:])[:200])
    return Result(inp, name, outcome, seconds, peak, detail)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-per-kind", type=int, default=110, help="inputs per kind (default 110)")
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds per run (default 30)")
    ap.add_argument("--memory-mib", type=int, default=1024,
                    help="peak RSS limit per run (default 1024; the address space is capped "
                         "at twice that)")
    ap.add_argument("--keep", metavar="DIR", help="write the corpus and results here")
    ap.add_argument("--corpus", metavar="DIR",
                    help="run an existing corpus (a --keep DIR's corpus/) instead of generating "
                         "one, e.g. to run the same inputs against another checkout")
    ap.add_argument("--only", default=",".join(KINDS), help="kinds, comma-separated")
    ap.add_argument("--json", metavar="FILE", help="every run as JSON lines")
    args = ap.parse_args()
    kinds = tuple(k for k in args.only.split(",") if k)
    unknown = set(kinds) - set(KINDS)
    if unknown:
        ap.error(f"unknown kinds {sorted(unknown)}; known: {', '.join(KINDS)}")
    tmp = tempfile.mkdtemp(prefix="fuzz-inputs-")
    base = Path(args.keep) if args.keep else Path(tmp)
    corpus_dir, work = base / "corpus", base / "work"
    work.mkdir(parents=True, exist_ok=True)
    if args.corpus:
        corpus = [Input(p.name.split("-")[0], p.stem.split("-", 2)[2], p)
                  for p in sorted(Path(args.corpus).iterdir())
                  if p.name.split("-")[0] in kinds and not p.name.startswith("seed-")]
        print(f"{len(corpus)} inputs from {args.corpus}", flush=True)
    else:
        print(f"generating {args.n_per_kind} inputs per kind ({', '.join(kinds)}), seed "
              f"{args.seed}, in {corpus_dir}", flush=True)
        corpus = build_corpus(corpus_dir, args.n_per_kind, args.seed, kinds)
    import threading

    # imported once here, forked into every run
    import wiimocapd.cli
    import wiimocapd.commands.capture
    import wiimocapd.daemon
    import wiimocapd.model.runtime  # noqa: F401

    if threading.active_count() > 1:  # a fork copies only the calling thread
        print(f"warning: {threading.active_count()} threads before forking", flush=True)

    results: list[Result] = []
    t_start = time.monotonic()
    n_runs = sum(len(consumers(inp, work, i)) for i, inp in enumerate(corpus))
    print(f"{len(corpus)} inputs, {n_runs} runs, timeout {args.timeout:g} s, memory "
          f"{args.memory_mib} MiB", flush=True)
    for i, inp in enumerate(corpus):
        for name, what in consumers(inp, work, i):
            r = run_one(inp, name, what, work, args.timeout, args.memory_mib)
            results.append(r)
            if r.outcome not in ("ok", "clean error"):
                print(f"  {r.outcome.upper():12s} {name:11s} {inp.path.name}: {r.detail}",
                      flush=True)
        if (i + 1) % 50 == 0:
            c = Counter(r.outcome for r in results)
            print(f"  [{i + 1}/{len(corpus)} inputs, {time.monotonic() - t_start:.0f} s] "
                  + ", ".join(f"{k} {v}" for k, v in sorted(c.items())), flush=True)
        for p in work.iterdir():  # outputs of the run (files, dirs)
            if p.name != "stderr.txt":
                shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    elapsed = time.monotonic() - t_start
    print()
    cols = ("ok", "clean error", "traceback", "hang", "over-memory")
    print(f"{'kind':10s} {'inputs':>6s} {'runs':>5s} " + " ".join(f"{c:>11s}" for c in cols)
          + f" {'max s':>6s} {'max MiB':>8s}")
    for kind in (*kinds, "all"):
        rs = [r for r in results if kind == "all" or r.inp.kind == kind]
        if not rs:
            continue
        c = Counter(r.outcome for r in rs)
        print(f"{kind:10s} {len({id(r.inp) for r in rs}):6d} {len(rs):5d} "
              + " ".join(f"{c.get(k, 0):11d}" for k in cols)
              + f" {max(r.seconds for r in rs):6.1f} {max(r.peak_mib for r in rs):8.0f}")
    slow = max(results, key=lambda r: r.seconds)
    big = max(results, key=lambda r: r.peak_mib)
    print(f"\ntried {len(corpus)} inputs in {len(results)} runs ({elapsed:.0f} s); "
          f"clean error {sum(r.outcome == 'clean error' for r in results)}, "
          f"ok {sum(r.outcome == 'ok' for r in results)}, "
          f"traceback {sum(r.outcome == 'traceback' for r in results)}, "
          f"hang {sum(r.outcome == 'hang' for r in results)}, "
          f"over-memory {sum(r.outcome == 'over-memory' for r in results)}")
    print(f"slowest: {slow.seconds:.1f} s ({slow.consumer} {slow.inp.path.name}); largest: "
          f"{big.peak_mib:.0f} MiB ({big.consumer} {big.inp.path.name})")
    if args.json:
        with open(args.json, "w") as fh:
            for r in results:
                fh.write(json.dumps({"kind": r.inp.kind, "mutation": r.inp.mutation,
                                     "file": r.inp.path.name, "consumer": r.consumer,
                                     "outcome": r.outcome, "seconds": round(r.seconds, 3),
                                     "peak_mib": round(r.peak_mib, 1), "detail": r.detail})
                         + "\n")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    bad = sum(r.outcome in ("traceback", "hang", "over-memory") for r in results)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
