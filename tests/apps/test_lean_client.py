"""The Python client in a venv holding only pyzmq and msgpack: the README's example runs."""

from __future__ import annotations

import re
import subprocess
import sys
import venv
from pathlib import Path

import msgpack
import zmq

from tests.daemon_support import ROOT, free_port, start_daemon, stop


def _lean_venv(where: Path) -> Path:
    """A venv whose site-packages holds pyzmq, msgpack and wiimocapd (as ``pip install
    --no-deps`` would put them), nothing else: the files of this environment, linked."""
    venv.EnvBuilder(with_pip=False, symlinks=True).create(where)
    site = next((where / "lib").glob("python3*/site-packages"))
    for module in (zmq, msgpack):
        pkg = Path(module.__file__).parent
        (site / pkg.name).symlink_to(pkg)
        for extra in pkg.parent.glob(f"{'py' if pkg.name == 'zmq' else ''}{pkg.name}*"):
            if extra.name != pkg.name and not (site / extra.name).exists():
                (site / extra.name).symlink_to(extra)  # pyzmq.libs, *.dist-info
    (site / "wiimocapd").symlink_to(ROOT / "wiimocapd")
    return where / "bin" / "python"


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    return next(b for b in blocks if "wiimocapd.client" in b)


def test_the_readme_client_runs_with_only_pyzmq_and_msgpack(tmp_path: Path) -> None:
    python = _lean_venv(tmp_path / "lean")
    probe = subprocess.run([str(python), "-c", "import numpy"], capture_output=True, text=True)
    assert probe.returncode != 0 and "No module named 'numpy'" in probe.stderr
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    proc = start_daemon("--replay", str(ROOT / "fixtures" / "demo.hid"), "--pub", endpoint,
                        "--wait-subscriber", "30", "--seconds", "6",
                        stderr_path=tmp_path / "daemon.log")
    script = _readme_example().replace("tcp://127.0.0.1:5556", endpoint)
    script += ("\nimport sys\nheavy = sorted(m for m in ('numpy', 'scipy', 'structlog', 'hid')"
               " if m in sys.modules)\nprint('HEAVY', heavy)\n")
    try:
        run = subprocess.run([str(python), "-c", script], capture_output=True, text=True,
                             timeout=60, cwd=tmp_path)
    finally:
        stop(proc)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.splitlines()
    assert lines[-1] == "HEAVY []"
    poses = [ln for ln in lines[:-1] if ln.split()[0].isdigit()]
    assert len(poses) >= 60, run.stdout[-500:]
    assert sys.executable != str(python)
