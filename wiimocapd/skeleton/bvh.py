"""BVH reader and writer for real-world files (any hierarchy, any per-joint channel list).

``parse_bvh`` keeps the file's content as read: joints in file (depth-first) order, channels as
listed, motion values as numbers in file units (usually cm and degrees). Interpretation (Euler
order, position channels, radians, quaternions) lives in ``kinematics.clip_to_motion``.

Grammar accepted (whitespace, tabs, CRLF and blank lines anywhere are fine)::

    HIERARCHY
    ROOT <name>  { OFFSET x y z  CHANNELS n <channel>*n
                   (JOINT <name> {...} | End Site { OFFSET x y z })* }
    MOTION
    Frames: <int>
    Frame Time: <seconds>
    <one row of n_channels numbers per frame>

Joint names run to the end of their line (so ``JOINT Left Arm`` is the name ``"Left Arm"``).
Channel names are case-insensitive on input and written in canonical case. A rotation axis may
repeat (proper Euler orders like ``Zrotation Xrotation Zrotation``); a position axis may not.
Every malformed input raises ``BVHError`` whose message starts with ``path:line:``.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass, field
from typing import IO

import numpy as np
from numpy.typing import NDArray

from wiimocapd.errors import BVHError

__all__ = [
    "CHANNEL_NAMES",
    "BVHJoint",
    "BVHClip",
    "parse_bvh",
    "read_bvh",
    "format_bvh",
    "write_bvh",
]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {c.lower(): c for c in CHANNEL_NAMES}
#: Largest BVH file read (an hour at 120 Hz of a 70-channel skeleton is ~200 MB).
MAX_BVH_BYTES = 512 << 20
#: ``Frame Time:`` outside this range is not a frame rate (1 MHz .. one frame a minute).
MIN_FRAME_TIME_S = 1e-6
MAX_FRAME_TIME_S = 60.0
_FRAMES_RE = re.compile(r"^Frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FTIME_RE = re.compile(r"^Frame\s+Time\s*:\s*(\S*)\s*$", re.IGNORECASE)


@dataclass(eq=False)
class BVHJoint:
    """One joint as declared in the HIERARCHY section."""

    name: str
    parent: int
    """Index of the parent joint in ``BVHClip.joints``; -1 for the root."""
    offset: NDArray[np.float64]
    """OFFSET, shape (3,), in file units."""
    channels: list[str] = field(default_factory=list)
    """Channel names in file order, canonical case (``"Zrotation"``)."""
    end_site: NDArray[np.float64] | None = None
    """End Site OFFSET, shape (3,), or None."""


@dataclass(eq=False)
class BVHClip:
    """A whole BVH file: joints in depth-first order and the MOTION table as read."""

    joints: list[BVHJoint]
    frame_time_s: float
    motion: NDArray[np.float64]
    """Shape (n_frames, n_channels): file units and degrees, columns in joint/channel order."""
    path: str = "<bvh>"

    @property
    def n_frames(self) -> int:
        """Number of motion rows."""
        return int(self.motion.shape[0])

    @property
    def n_channels(self) -> int:
        """Total number of channels (columns of ``motion``)."""
        return sum(len(j.channels) for j in self.joints)

    @property
    def joint_names(self) -> list[str]:
        """Joint names in file order."""
        return [j.name for j in self.joints]

    def channel_start(self) -> NDArray[np.intp]:
        """First motion column per joint, shape (n_joints,): ``motion[:, s[j]:s[j]+len(ch)]``."""
        counts = [len(j.channels) for j in self.joints]
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (KeyError if absent)."""
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(name)


# --------------------------------------------------------------------------------------------------
# reading


class _Tokens:
    """Whitespace tokens of the HIERARCHY section with their 1-based line numbers."""

    def __init__(self, lines: list[str], first_line: int, path: str) -> None:
        self.toks: list[tuple[str, int]] = []
        for i, line in enumerate(lines):
            for t in line.split():
                self.toks.append((t, first_line + i))
        self.pos = 0
        self.path = path
        self.names: set[str] = set()
        self.end_line = first_line + max(len(lines) - 1, 0)

    def error(self, message: str, line: int | None = None) -> BVHError:
        if line is None:
            line = self.toks[self.pos][1] if self.pos < len(self.toks) else self.end_line
        return BVHError(message, self.path, line)

    def peek(self) -> tuple[str, int] | None:
        return self.toks[self.pos] if self.pos < len(self.toks) else None

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.toks):
            raise self.error(f"unexpected end of HIERARCHY, expected {what}")
        tok = self.toks[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str, context: str = "") -> int:
        tok, line = self.next(f"'{word}'")
        if tok != word and not (word.isalpha() and tok.upper() == word.upper()):
            raise BVHError(f"unexpected token {tok!r}, expected '{word}'{context}", self.path, line)
        return line

    def rest_of_line(self, line: int) -> list[tuple[str, int]]:
        out = []
        while (
            self.pos < len(self.toks)
            and self.toks[self.pos][1] == line
            and self.toks[self.pos][0] != "{"
        ):
            out.append(self.toks[self.pos])
            self.pos += 1
        return out

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise BVHError(f"bad number {tok!r} in {what}", self.path, line) from None
        if not np.isfinite(v):
            raise BVHError(f"non-finite number {tok!r} in {what}", self.path, line)
        return v


def _parse_vec3(t: _Tokens, what: str) -> NDArray[np.float64]:
    return np.array([t.number(what) for _ in range(3)])


def _parse_joint(t: _Tokens, joints: list[BVHJoint], parent: int, kw_line: int) -> None:
    name_toks = t.rest_of_line(kw_line)
    if not name_toks:
        raise t.error("missing joint name", kw_line)
    name = " ".join(tok for tok, _ in name_toks)
    if name in t.names:
        raise t.error(f"duplicate joint name {name!r}", kw_line)
    if name.upper() in ("{", "}", "OFFSET", "CHANNELS", "JOINT", "END", "ROOT", "MOTION"):
        raise t.error(f"unexpected token {name!r}, expected a joint name", kw_line)
    open_line = t.expect("{", f" after joint {name!r}")
    index = len(joints)
    joint = BVHJoint(name=name, parent=parent, offset=np.zeros(3))
    joints.append(joint)
    t.names.add(name)
    have_offset = have_channels = False
    while True:
        peek = t.peek()
        if peek is None:
            raise t.error(f"missing '}}' for joint {name!r} opened at line {open_line}")
        tok, line = t.next("'}'")
        key = tok.upper()
        if tok == "}":
            break
        if key == "OFFSET":
            if have_offset:
                raise t.error(f"second OFFSET in joint {name!r}", line)
            joint.offset = _parse_vec3(t, f"OFFSET of {name!r}")
            have_offset = True
        elif key == "CHANNELS":
            if have_channels:
                raise t.error(f"second CHANNELS in joint {name!r}", line)
            joint.channels = _parse_channels(t, name, line)
            have_channels = True
        elif key == "JOINT":
            _parse_joint(t, joints, index, line)
        elif key == "END":
            _parse_end_site(t, joint, line)
        elif key == "ROOT":
            raise t.error(f"ROOT inside joint {name!r} (missing '}}'?)", line)
        else:
            raise t.error(f"unexpected token {tok!r} in joint {name!r}", line)
    if not have_offset:
        raise t.error(f"joint {name!r} has no OFFSET", open_line)
    if not have_channels:
        raise t.error(f"joint {name!r} has no CHANNELS", open_line)


def _parse_channels(t: _Tokens, name: str, line: int) -> list[str]:
    tok, nline = t.next("channel count")
    try:
        n = int(tok)
    except ValueError:
        raise t.error(f"bad channel count {tok!r} in joint {name!r}", nline) from None
    if n < 0:
        raise t.error(f"bad channel count {tok!r} in joint {name!r}", nline)
    channels: list[str] = []
    for _ in range(n):
        peek = t.peek()
        if peek is None:
            raise t.error(f"joint {name!r} declares {n} channels, found {len(channels)}", line)
        ctok, cline = peek
        canon = _CANONICAL.get(ctok.lower())
        if canon is None:
            if ctok in ("{", "}") or ctok.upper() in ("JOINT", "END", "OFFSET", "CHANNELS"):
                raise t.error(f"joint {name!r} declares {n} channels, found {len(channels)}", cline)
            raise t.error(f"unknown channel name {ctok!r} in joint {name!r}", cline)
        if canon.endswith("position") and canon in channels:
            raise t.error(f"duplicate channel {canon!r} in joint {name!r}", cline)
        channels.append(canon)
        t.pos += 1
    return channels


def _parse_end_site(t: _Tokens, joint: BVHJoint, line: int) -> None:
    t.expect("Site", " after 'End'")
    if joint.end_site is not None:
        raise t.error(f"second End Site in joint {joint.name!r}", line)
    t.expect("{", " after 'End Site'")
    t.expect("OFFSET", " in End Site")
    joint.end_site = _parse_vec3(t, f"End Site OFFSET of {joint.name!r}")
    t.expect("}", f" closing the End Site of {joint.name!r}")


def _parse_hierarchy(lines: list[str], path: str) -> list[BVHJoint]:
    try:
        return _parse_hierarchy_tokens(_Tokens(lines, 1, path))
    except RecursionError:
        raise BVHError("joint hierarchy nested too deeply", path, len(lines)) from None


def _parse_hierarchy_tokens(t: _Tokens) -> list[BVHJoint]:
    if t.peek() is None:
        raise t.error("empty file, expected 'HIERARCHY'", 1)
    t.expect("HIERARCHY")
    kw_line = t.expect("ROOT")
    joints: list[BVHJoint] = []
    _parse_joint(t, joints, -1, kw_line)
    extra = t.peek()
    if extra is not None:
        if extra[0].upper() == "ROOT":
            raise t.error("more than one ROOT is not supported", extra[1])
        raise t.error(
            f"unexpected token {extra[0]!r} after the ROOT joint, expected 'MOTION'", extra[1]
        )
    return joints


def _parse_motion(
    lines: list[str], first_line: int, n_channels: int, path: str
) -> tuple[float, NDArray[np.float64]]:
    """Parse ``Frames:``, ``Frame Time:`` and the rows; ``lines[0]`` is the line after MOTION."""
    i = 0
    n = len(lines)

    def next_nonblank(what: str) -> tuple[str, int]:
        nonlocal i
        while i < n and not lines[i].strip():
            i += 1
        if i >= n:
            raise BVHError(f"unexpected end of file, expected {what}", path, first_line + n - 1)
        i += 1
        return lines[i - 1].strip(), first_line + i - 1

    if not any(line.strip() for line in lines):
        raise BVHError("nothing after MOTION, expected 'Frames: <count>'", path, first_line + n - 1)
    text, line = next_nonblank("'Frames:'")
    m = _FRAMES_RE.match(text)
    if m is None:
        raise BVHError(f"unexpected {text[:40]!r}, expected 'Frames: <count>'", path, line)
    try:
        n_frames = int(m.group(1))
    except ValueError:
        raise BVHError(f"bad frame count {m.group(1)[:20]!r}", path, line) from None
    if n_frames < 0:
        raise BVHError(f"bad frame count {m.group(1)!r}", path, line)
    text, line = next_nonblank("'Frame Time:'")
    m = _FTIME_RE.match(text)
    if m is None:
        raise BVHError(f"unexpected {text[:40]!r}, expected 'Frame Time: <seconds>'", path, line)
    try:
        frame_time = float(m.group(1))
    except ValueError:
        raise BVHError(f"bad frame time {m.group(1)[:20]!r}", path, line) from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(f"frame time must be positive, got {m.group(1)!r}", path, line)
    if not MIN_FRAME_TIME_S <= frame_time <= MAX_FRAME_TIME_S:
        raise BVHError(f"frame time {m.group(1)} s is not a frame rate (expected "
                       f"{MIN_FRAME_TIME_S:g}..{MAX_FRAME_TIME_S:g} s)", path, line)

    # row by row into the array: a list of every value as text would cost ~8x the file
    values = np.empty((0, n_channels)) if n_frames == 0 else None
    rows: list[NDArray[np.float64]] = []
    row_lines: list[int] = []
    for k in range(i, n):
        parts = lines[k].split()
        if not parts:
            continue
        r = len(row_lines) + 1
        if len(parts) != n_channels:
            raise BVHError(f"motion row {r} has {len(parts)} values, expected {n_channels}",
                           path, first_line + k)
        row_lines.append(first_line + k)
        if r > n_frames:  # counted for the message below, not kept
            continue
        try:
            row = np.array(parts, dtype=np.float64)
        except ValueError:
            bad = next(tok for tok in parts if not _is_float(tok))
            raise BVHError(f"bad number {bad[:20]!r} in motion row {r}", path,
                           first_line + k) from None
        if not np.isfinite(row).all():
            bad = parts[int(np.flatnonzero(~np.isfinite(row))[0])]
            raise BVHError(f"non-finite value {bad[:20]!r} in motion row {r}", path,
                           first_line + k)
        rows.append(row)
    if len(row_lines) != n_frames:
        at = row_lines[-1] if row_lines else first_line + n - 1
        raise BVHError(
            f"'Frames: {n_frames}' but the file has {len(row_lines)} motion rows", path, at
        )
    if values is None:
        values = np.stack(rows)
    return frame_time, values


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def parse_bvh(text: str, path: str = "<bvh>") -> BVHClip:
    """Parse BVH text strictly (errors carry ``path:line``) and keep the values as written.

    Parameters
    ----------
    text : str
        Whole file content.
    path : str
        Name used in error messages and stored on the clip.

    Returns
    -------
    BVHClip
        ``motion`` has shape (n_frames, n_channels).
    """
    lines = text.split("\n")
    motion_at = None
    for k, line in enumerate(lines):
        s = line.split(None, 1)
        if s and s[0].upper() == "MOTION":
            motion_at = k
            break
    if motion_at is None:
        _parse_hierarchy(lines, path)  # reports hierarchy errors first
        raise BVHError("missing MOTION section", path, len(lines))
    if lines[motion_at].split() != [lines[motion_at].split()[0]]:
        raise BVHError(
            f"unexpected text after MOTION: {lines[motion_at].strip()[6:].strip()!r}",
            path,
            motion_at + 1,
        )
    joints = _parse_hierarchy(lines[:motion_at], path)
    n_channels = sum(len(j.channels) for j in joints)
    if n_channels == 0:
        raise BVHError("the hierarchy declares no channels", path, motion_at + 1)
    frame_time, motion = _parse_motion(lines[motion_at + 1 :], motion_at + 2, n_channels, path)
    return BVHClip(joints=joints, frame_time_s=frame_time, motion=motion, path=path)


def read_bvh(path: str | os.PathLike[str]) -> BVHClip:
    """Read and parse a BVH file (UTF-8 or Latin-1 bytes; joint names may use either).

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    BVHClip
    """
    with open(path, "rb") as fh:
        raw = fh.read(MAX_BVH_BYTES + 1)
    if len(raw) > MAX_BVH_BYTES:
        raise BVHError(f"larger than {MAX_BVH_BYTES >> 20} MiB: split the clip", os.fspath(path), 0)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return parse_bvh(text, os.fspath(path))


# --------------------------------------------------------------------------------------------------
# writing


def _fmt(v: float, precision: int) -> str:
    return f"{v:.{precision}g}"


def format_bvh(clip: BVHClip, precision: int = 6) -> str:
    """BVH text of a clip (tabs, ``precision`` significant digits) that ``parse_bvh`` reads back.

    Parameters
    ----------
    clip : BVHClip
        Joints must be in depth-first order (as ``parse_bvh`` produces) so columns line up.
    precision : int
        Significant digits for every number (``%.{precision}g``). The shared database uses 6, so
        6 reproduces its numbers exactly.

    Returns
    -------
    str
    """
    joints = clip.joints
    if not joints:
        raise ValueError("clip has no joints")
    if precision < 1:
        raise ValueError(f"precision must be >= 1, got {precision}")
    children: list[list[int]] = [[] for _ in joints]
    roots = []
    for i, j in enumerate(joints):
        if j.parent < 0:
            roots.append(i)
        elif j.parent >= i:
            raise ValueError(
                f"joint {j.name!r} comes before its parent; joints must be depth-first"
            )
        else:
            children[j.parent].append(i)
        for c in j.channels:
            if c not in CHANNEL_NAMES:
                raise ValueError(f"unknown channel name {c!r} in joint {j.name!r}")
    if roots != [0]:
        raise ValueError("clip must have exactly one root, joint 0")
    n_ch = sum(len(j.channels) for j in joints)
    motion = np.asarray(clip.motion, dtype=np.float64)
    if motion.ndim != 2 or motion.shape[1] != n_ch:
        raise ValueError(f"motion must have shape (n_frames, {n_ch}), got {motion.shape}")
    if not np.all(np.isfinite(motion)):
        raise ValueError("motion has non-finite values")
    if not (np.isfinite(clip.frame_time_s) and clip.frame_time_s > 0):
        raise ValueError(f"frame_time_s must be positive, got {clip.frame_time_s}")

    out: list[str] = ["HIERARCHY"]
    order: list[int] = []

    def vec(v: NDArray[np.float64]) -> str:
        return " ".join(_fmt(float(x), precision) for x in v)

    def emit(i: int, depth: int) -> None:
        order.append(i)
        pad = "\t" * depth
        j = joints[i]
        out.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {j.name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {vec(j.offset)}")
        out.append(f"{pad}\tCHANNELS {len(j.channels)}" + "".join(f" {c}" for c in j.channels))
        for c in children[i]:
            emit(c, depth + 1)
        if j.end_site is not None:
            out.append(f"{pad}\tEnd Site")
            out.append(f"{pad}\t{{")
            out.append(f"{pad}\t\tOFFSET {vec(j.end_site)}")
            out.append(f"{pad}\t}}")
        out.append(f"{pad}}}")

    emit(0, 0)
    if order != list(range(len(joints))):
        raise ValueError("joints are not in depth-first order; motion columns would not line up")
    out.append("MOTION")
    out.append(f"Frames:\t{motion.shape[0]}")
    out.append(f"Frame Time:\t{_fmt(clip.frame_time_s, precision)}")
    row = " ".join([f"%.{precision}g"] * n_ch)
    body = "\n".join(row % tuple(r) for r in motion.tolist())
    return "\n".join(out) + "\n" + (body + "\n" if body else "")


def write_bvh(
    clip: BVHClip, path_or_file: str | os.PathLike[str] | IO[str], precision: int = 6
) -> None:
    """Write a clip as BVH to a path or an open text file.

    Parameters
    ----------
    clip : BVHClip
    path_or_file : str, PathLike or text file object
    precision : int
        Significant digits, see ``format_bvh``.
    """
    text = format_bvh(clip, precision)
    if isinstance(path_or_file, (str, os.PathLike)):
        with open(path_or_file, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    elif isinstance(path_or_file, io.TextIOBase) or hasattr(path_or_file, "write"):
        path_or_file.write(text)
    else:
        raise TypeError(f"expected a path or a text file, got {type(path_or_file).__name__}")
