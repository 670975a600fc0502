"""The control socket: owner-only (file mode and peer credentials), bounded, never fatal."""

from __future__ import annotations

import json
import os
import socket
import stat
import time

import pytest

from wiimocapd.control import MAX_LINE, ControlServer, peer_uid, request
from wiimocapd.errors import WiimocapError


def _handler(req):
    if req["cmd"] == "boom":
        raise RuntimeError("handler failed")
    return {"ok": True, "echo": req["cmd"]}, False


def _serve(server: ControlServer, until, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not until():
        server.poll()
        time.sleep(0.005)


def _talk(server: ControlServer, payload: bytes) -> list[dict]:
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    c.connect(str(server.path))
    c.sendall(payload)
    c.setblocking(False)
    buf = b""
    done = [False]

    def got_eof() -> bool:
        nonlocal buf
        try:
            data = c.recv(65536)
        except BlockingIOError:
            return False
        except ConnectionResetError:
            data = b""
        if not data:
            done[0] = True
            return True
        buf += data
        return False

    _serve(server, got_eof)
    c.close()
    assert done[0], "server did not close the connection"
    return [json.loads(line) for line in buf.splitlines()]


def test_socket_is_created_owner_only_in_a_private_folder(tmp_path):
    server = ControlServer(tmp_path / "run" / "control.sock", _handler)
    try:
        st = os.stat(server.path)
        assert stat.S_ISSOCK(st.st_mode) and st.st_mode & 0o777 == 0o600
        assert os.stat(tmp_path / "run").st_mode & 0o777 == 0o700
        assert st.st_uid == os.geteuid()
        assert _talk(server, b'{"cmd": "status"}\n') == [{"ok": True, "echo": "status"}]
    finally:
        server.close()
    assert not server.path.exists()


def test_a_peer_of_another_user_is_refused(tmp_path):
    """SO_PEERCRED checked on every connection: a server owned by another uid than ours
    refuses us (the real credential, read from the real socket)."""
    server = ControlServer(tmp_path / "control.sock", _handler, owner_uid=os.geteuid() + 1)
    try:
        replies = _talk(server, b'{"cmd": "calibrate"}\n')
        assert replies == [{"ok": False, "error": "refused: not the daemon's user"}]
        assert server.refused == 1
    finally:
        server.close()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to become another user")
def test_another_real_user_cannot_even_connect(tmp_path):
    """As root: a child that drops to nobody cannot open the 0600 socket (the file mode), and
    if it could, its uid would be refused."""
    tmp_path.chmod(0o755)
    server = ControlServer(tmp_path / "control.sock", _handler)
    try:
        pid = os.fork()
        if pid == 0:  # child
            code = 3
            try:
                os.setgid(65534)
                os.setuid(65534)
                c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                try:
                    c.connect(str(server.path))
                    code = 1
                except PermissionError:
                    code = 0
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        assert os.WEXITSTATUS(status) == 0
    finally:
        server.close()


def test_peer_uid_reads_our_own_credentials():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with a, b:
        assert peer_uid(a) == os.getuid()


@pytest.mark.parametrize("payload, error", [
    (b"not json\n", "bad request"),
    (b'["cmd"]\n', "bad request"),
    (b'{"cmd": "boom"}\n', "RuntimeError: handler failed"),
    (b"\xff\xfe\n", "bad request"),
    (b"x" * (MAX_LINE + 10), f"longer than {MAX_LINE}"),
])
def test_bad_requests_get_one_error_and_the_server_goes_on(tmp_path, payload, error):
    server = ControlServer(tmp_path / "control.sock", _handler)
    try:
        replies = _talk(server, payload)
        assert len(replies) == 1 and replies[0]["ok"] is False and error in replies[0]["error"]
        assert _talk(server, b'{"cmd": "status"}\n') == [{"ok": True, "echo": "status"}]
    finally:
        server.close()


def test_a_stale_socket_is_replaced_and_a_live_one_is_not(tmp_path):
    path = tmp_path / "control.sock"
    first = ControlServer(path, _handler)
    with pytest.raises(WiimocapError, match="another daemon"):
        ControlServer(path, _handler)
    first.sock.close()  # died without cleaning up
    second = ControlServer(path, _handler)
    second.close()
    path.write_text("not a socket")
    with pytest.raises(WiimocapError, match="not a socket"):
        ControlServer(path, _handler)


def test_client_reports_a_missing_daemon(tmp_path):
    with pytest.raises(WiimocapError, match="cannot reach"):
        list(request(tmp_path / "none.sock", "status"))
