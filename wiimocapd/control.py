"""The daemon's local control socket: ``wiimocapd calibrate`` talks to the running daemon here.

A unix stream socket (no network), created mode 0600 in the runtime folder; every peer's
credentials (``SO_PEERCRED``) are checked and a peer of another user than the daemon's is
refused, even root's (the service user's files are its own). Requests are one JSON object per
line, at most :data:`MAX_LINE` bytes; replies are JSON lines. The server is polled by the tick
thread (non-blocking), so it shares the stage's thread and needs no lock::

    {"cmd": "status"}      -> {"ok": true, "mounting": {...}}, then closed
    {"cmd": "calibrate"}   -> {"ok": true, "event": "accepted"}, then every event of the guided
                              sequence ({"event": "prepare"|"hold", "pose": ..., ...}) up to
                              {"event": "done", ...} or {"event": "refused", "message": ...}
"""

from __future__ import annotations

import json
import os
import socket
import stat
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import structlog

from .errors import WiimocapError

log = structlog.get_logger("wiimocapd.control")

MAX_LINE = 4096
MAX_CLIENTS = 8
MAX_PENDING_OUT = 256 * 1024
SOCKET_NAME = "control.sock"


def default_socket_paths() -> list[Path]:
    """Where the daemon puts its socket when ``control.socket`` is "": systemd's
    ``$RUNTIME_DIRECTORY``, ``/run/wiimocapd``, ``$XDG_RUNTIME_DIR/wiimocapd``,
    ``/tmp/wiimocapd-<uid>``; the daemon takes the first it can create, clients try each."""
    out = []
    if os.environ.get("RUNTIME_DIRECTORY"):
        out.append(Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0]) / SOCKET_NAME)
    out.append(Path("/run/wiimocapd") / SOCKET_NAME)
    if os.environ.get("XDG_RUNTIME_DIR"):
        out.append(Path(os.environ["XDG_RUNTIME_DIR"]) / "wiimocapd" / SOCKET_NAME)
    out.append(Path(f"/tmp/wiimocapd-{os.getuid()}") / SOCKET_NAME)
    return out


def peer_uid(conn: socket.socket) -> int:
    """The connecting process's user id (Linux ``SO_PEERCRED``: pid, uid, gid)."""
    creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    _pid, uid, _gid = struct.unpack("3i", creds)
    return int(uid)


def _own_dir(folder: Path) -> None:
    """Create ``folder`` 0700 if missing; refuse one another user owns or others may write."""
    try:
        folder.mkdir(parents=True, mode=0o700)
    except FileExistsError:
        pass
    st = folder.stat()
    if st.st_uid != os.geteuid() and st.st_uid != 0:
        raise WiimocapError(f"{folder}: owned by uid {st.st_uid}, not by this user")
    if st.st_mode & stat.S_IWOTH and not st.st_mode & stat.S_ISVTX:
        raise WiimocapError(f"{folder}: writable by every user")


@dataclass
class _Client:
    sock: socket.socket
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    subscribed: bool = False
    closing: bool = False


class ControlServer:
    """Non-blocking unix socket server; :meth:`poll` once per tick.

    Parameters
    ----------
    path : Path
        Socket file; its folder is created 0700 if missing.
    handler : callable
        ``handler(request) -> (reply, subscribe)``: the reply dict, and whether the client
        stays to receive :meth:`broadcast` events.
    owner_uid : int, optional
        The only user id accepted (default: the daemon's effective uid).
    """

    def __init__(self, path: str | os.PathLike[str],
                 handler: Callable[[dict[str, Any]], tuple[dict[str, Any], bool]], *,
                 owner_uid: int | None = None) -> None:
        self.path = Path(path)
        self.handler = handler
        self.owner_uid = os.geteuid() if owner_uid is None else owner_uid
        self.clients: list[_Client] = []
        self.refused = 0
        _own_dir(self.path.parent)
        self._remove_stale()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)  # the file is created 0600: no window with wider permissions
        try:
            sock.bind(str(self.path))
        except OSError as err:
            sock.close()
            raise WiimocapError(f"{self.path}: cannot create the control socket: {err}") from err
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        sock.listen(MAX_CLIENTS)
        sock.setblocking(False)
        self.sock = sock
        log.info("control_socket_ready", path=str(self.path))

    def _remove_stale(self) -> None:
        if not self.path.exists() and not self.path.is_symlink():
            return
        if not stat.S_ISSOCK(self.path.lstat().st_mode):
            raise WiimocapError(f"{self.path}: exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(self.path))
        except OSError:
            self.path.unlink()  # left by a daemon that died
            return
        finally:
            probe.close()
        raise WiimocapError(f"{self.path}: another daemon is listening there")

    def poll(self) -> None:
        """Accept, read and write whatever is ready, without blocking."""
        self._accept()
        for c in list(self.clients):
            self._read(c)
            self._write(c)

    def broadcast(self, event: dict[str, Any]) -> None:
        """Send ``event`` to every subscribed client."""
        for c in self.clients:
            if c.subscribed:
                self._queue(c, event)

    def close(self) -> None:
        for c in self.clients:
            c.sock.close()
        self.clients.clear()
        self.sock.close()
        try:
            self.path.unlink()
        except OSError:
            pass

    # -- internals ------------------------------------------------------------------------------
    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:
                log.warning("control_accept_failed", error=str(err))
                return
            uid = peer_uid(conn)
            if uid != self.owner_uid:
                self.refused += 1
                log.warning("control_peer_refused", uid=uid, owner_uid=self.owner_uid)
                try:
                    conn.setblocking(False)
                    try:
                        conn.recv(MAX_LINE)  # read what it sent already, so closing does not reset
                    except BlockingIOError:
                        pass
                    conn.sendall(b'{"ok": false, "error": "refused: not the daemon\'s user"}\n')
                    conn.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
                conn.close()
                continue
            if len(self.clients) >= MAX_CLIENTS:
                conn.close()
                continue
            conn.setblocking(False)
            self.clients.append(_Client(conn))

    def _drop(self, c: _Client) -> None:
        c.sock.close()
        if c in self.clients:
            self.clients.remove(c)

    def _queue(self, c: _Client, msg: dict[str, Any]) -> None:
        if len(c.outbuf) > MAX_PENDING_OUT:  # a client that does not read is dropped
            self._drop(c)
            return
        c.outbuf += json.dumps(msg, separators=(",", ":")).encode() + b"\n"

    def _read(self, c: _Client) -> None:
        if c.closing:
            return
        try:
            data = c.sock.recv(MAX_LINE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        if not data:
            self._drop(c)
            return
        c.inbuf += data
        while b"\n" in c.inbuf and not c.closing:
            line, _, rest = bytes(c.inbuf).partition(b"\n")
            c.inbuf = bytearray(rest)
            self._request(c, line)
        if len(c.inbuf) > MAX_LINE:
            self._queue(c, {"ok": False, "error": f"request longer than {MAX_LINE} bytes"})
            c.closing = True

    def _request(self, c: _Client, line: bytes) -> None:
        try:
            req = json.loads(line.decode("utf-8"))
            if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
                raise TypeError("expected {\"cmd\": ...}")
        except (UnicodeDecodeError, ValueError, TypeError) as err:
            self._queue(c, {"ok": False, "error": f"bad request: {err}"})
            c.closing = True
            return
        try:
            reply, subscribe = self.handler(req)
        except Exception as err:  # a request must never take the daemon down
            log.exception("control_request_failed")
            reply, subscribe = {"ok": False, "error": f"{type(err).__name__}: {err}"}, False
        self._queue(c, reply)
        if subscribe:
            c.subscribed = True
        else:
            c.closing = True

    def _write(self, c: _Client) -> None:
        if c not in self.clients:
            return
        if c.outbuf:
            try:
                n = c.sock.send(bytes(c.outbuf))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._drop(c)
                return
            del c.outbuf[:n]
        if c.closing and not c.outbuf:
            self._drop(c)

    def finish_subscribers(self) -> None:
        """Close the subscribed clients once their events are sent (the sequence ended)."""
        for c in self.clients:
            if c.subscribed:
                c.subscribed = False
                c.closing = True


def request(path: str | os.PathLike[str], cmd: str, timeout_s: float = 60.0
            ) -> Iterator[dict[str, Any]]:
    """Client side: send one request and yield the reply lines as dicts until the daemon closes."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout_s)
    try:
        sock.connect(str(path))
    except OSError as err:
        sock.close()
        raise WiimocapError(f"{path}: cannot reach the daemon's control socket: {err}") from err
    try:
        sock.sendall(json.dumps({"cmd": cmd}).encode() + b"\n")
        buf = b""
        while True:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                raise WiimocapError(f"{path}: no answer for {timeout_s:g} s") from None
            except ConnectionResetError:
                data = b""  # closed on us; what was received is the answer
            if not data:
                break
            buf += data
            if b"\n" not in buf and len(buf) > MAX_PENDING_OUT:
                raise WiimocapError(f"{path}: reply line too long")
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                try:
                    msg = json.loads(line)
                except ValueError:
                    raise WiimocapError(f"{path}: not a JSON reply: {line[:80]!r}") from None
                if isinstance(msg, dict):
                    yield msg
    finally:
        sock.close()


def find_socket(configured: str = "") -> Path:
    """The socket a client should use: the configured one, else the first default that
    exists."""
    if configured:
        return Path(configured)
    for p in default_socket_paths():
        if p.exists():
            return p
    raise WiimocapError("no control socket found (is the daemon running? tried "
                        + ", ".join(str(p) for p in default_socket_paths()) + ")")


def open_server(configured: str,
                handler: Callable[[dict[str, Any]], tuple[dict[str, Any], bool]]
                ) -> ControlServer:
    """The server at the configured path, else the first default folder that works."""
    if configured:
        return ControlServer(configured, handler)
    errors = []
    for p in default_socket_paths():
        try:
            return ControlServer(p, handler)
        except (WiimocapError, OSError) as err:
            errors.append(str(err))
    raise WiimocapError("cannot create a control socket: " + "; ".join(errors))
