"""What a user installs: the wheel carries the default model and its licences, and a non-editable
install runs `run --simulate`, `run --replay`, `eval` and `export` from an unrelated folder; the
service install puts a venv and the unit files in place under a scratch root."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from daemon_support import daemon_env, free_port

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "wiimocapd" / "data" / "default-model.npz"
DEMO_HID = ROOT / "fixtures" / "demo.hid"
DEMO_GT = ROOT / "fixtures" / "demo.gt.bvh"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a clean copy of the package sources (no stale build/ can leak in)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "wiimocapd", src / "wiimocapd",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-index",
                           "--no-build-isolation", "--disable-pip-version-check", "-q",
                           "-w", str(tmp / "dist"), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (whl,) = (tmp / "dist").glob("wiimocapd-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked as pip installs it (non-editable) into a target folder."""
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                           "--disable-pip-version-check", "-q", "--target", str(target),
                           str(wheel)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return target


def test_wheel_carries_the_model_its_licences_and_the_license_expression(wheel) -> None:
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        assert z.read("wiimocapd/data/default-model.npz") == MODEL.read_bytes()
        metadata = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        notice = z.read("wiimocapd/data/README.md").decode()
    for name in ("wiimocapd/data/wiimote_rdesc.hex", "wiimocapd/data/LICENSE-CC-BY-NC-4.0.txt",
                 "wiimocapd/data/LICENSE-xwiimote-MIT.txt"):
        assert name in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "License-Expression: MIT AND CC-BY-NC-4.0" in metadata
    assert "Bandai Namco Research Inc." in notice and "arXiv:2306.08861" in notice
    # nothing of the checkout but the package itself
    dist_info = wheel.name.split("-py3")[0] + ".dist-info"
    assert {n.split("/")[0] for n in names} == {"wiimocapd", dist_info}


def _run_installed(installed: Path, cwd: Path, *args: str, timeout: float = 600):
    """``python -m wiimocapd ARGS`` with only the installed copy importable, from ``cwd``."""
    env = dict(daemon_env(), PYTHONPATH=str(installed))
    return subprocess.run([sys.executable, "-m", "wiimocapd", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _fallback_model(stderr: str) -> str:
    for line in stderr.splitlines():
        if '"model_fallback"' in line:
            return json.loads(line[line.index("{"):])["bundled"]
    raise AssertionError(f"no model_fallback log line in:\n{stderr[-2000:]}")


@pytest.mark.parametrize("source", ["--simulate", "--replay"])
def test_installed_daemon_runs_with_the_bundled_model(installed, tmp_path, source) -> None:
    config = tmp_path / "wiimocapd.toml"  # a model.path that does not exist: the bundled one
    config.write_text(f'[model]\npath = "{tmp_path / "absent.npz"}"\n')
    src = ["--simulate"] if source == "--simulate" else ["--replay", str(DEMO_HID), "--fast"]
    proc = _run_installed(installed, tmp_path, "--log-json", "run", "--config", str(config),
                          *src, "--seconds", "2", "--pub", f"tcp://127.0.0.1:{free_port()}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert Path(_fallback_model(proc.stderr)).is_relative_to(installed)
    stopped = [json.loads(ln[ln.index("{"):]) for ln in proc.stderr.splitlines()
               if '"daemon_stopped"' in ln]
    assert stopped and stopped[-1]["seq"] >= 60, proc.stderr[-2000:]  # 2 s at 60 Hz


def test_installed_eval_and_export_default_to_the_bundled_model(installed, tmp_path) -> None:
    js = tmp_path / "eval.json"
    proc = _run_installed(installed, tmp_path, "eval", "--bvh", str(DEMO_GT), "--hid",
                          str(DEMO_HID), "--json", str(js))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "the bundled default model" in proc.stderr and "overall" in proc.stdout
    res = json.loads(js.read_text())
    assert Path(res["model"]).is_relative_to(installed) and res["method"] == "limbheads"
    assert 0.0 < res["overall"]["angle_err_deg"] < 25.0
    out = tmp_path / "poses.bvh"
    proc = _run_installed(installed, tmp_path, "export", "--hid", str(DEMO_HID), "--out",
                          str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.read_text().startswith("HIERARCHY") and "limbheads" in proc.stdout


def test_eval_without_a_bundled_model_is_one_clear_error(installed, tmp_path) -> None:
    env = dict(daemon_env(), PYTHONPATH=str(installed),
               WIIMOCAPD_BUNDLED_MODEL=str(tmp_path / "gone.npz"))
    proc = subprocess.run([sys.executable, "-m", "wiimocapd", "eval", "--bvh", str(DEMO_GT),
                           "--hid", str(DEMO_HID)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "no --model given and no bundled model" in proc.stderr
    assert str(tmp_path / "gone.npz") in proc.stderr


# ------------------------------------------------------------------------- the service install


@pytest.fixture(scope="module")
def service_root(wheel, tmp_path_factory) -> tuple[Path, str]:
    """``tools/install-service --root DIR --wheel W`` (no network: the venv gets no deps)."""
    root = tmp_path_factory.mktemp("root")
    (root / "etc" / "wiimocapd").mkdir(parents=True)
    proc = subprocess.run([str(ROOT / "tools" / "install-service"), "--root", str(root),
                           "--wheel", str(wheel), "--python", sys.executable,
                           "--pip-args", "--no-deps --no-index"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return root, proc.stdout


def test_install_service_puts_venv_unit_and_files_in_place(service_root) -> None:
    root, out = service_root
    venv = root / "opt" / "wiimocapd"
    exe = venv / "bin" / "wiimocapd"
    assert exe.is_file() and exe.stat().st_mode & 0o111
    assert exe.read_text().splitlines()[0] == f"#!{venv / 'bin' / 'python'}"
    (site,) = venv.glob("lib/python3*/site-packages")
    assert (site / "wiimocapd" / "data" / "default-model.npz").read_bytes() == MODEL.read_bytes()
    assert f"bundled default model {site / 'wiimocapd' / 'data' / 'default-model.npz'}" in out
    for installed, shipped in [
        ("etc/systemd/system/wiimocapd.service", "systemd/wiimocapd.service"),
        ("usr/lib/sysusers.d/wiimocapd.conf", "systemd/wiimocapd.sysusers"),
        ("etc/udev/rules.d/70-wiimocapd.rules", "systemd/70-wiimocapd.rules"),
        ("etc/wiimocapd/wiimocapd.toml", "systemd/wiimocapd.toml"),
        ("usr/share/doc/wiimocapd/wire-format.md", "docs/wire-format.md"),
    ]:
        assert (root / installed).read_bytes() == (ROOT / shipped).read_bytes(), installed
        assert (root / installed).stat().st_mode & 0o777 == 0o644, installed
    unit = (root / "etc/systemd/system/wiimocapd.service").read_text()
    (exec_start,) = re.findall(r"^ExecStart=(\S+)", unit, flags=re.M)
    assert exec_start == "/opt/wiimocapd/bin/wiimocapd"  # the venv, at its place on the target
    assert "scratch root: systemd-sysusers, udevadm and systemctl not run" in out


def test_install_service_keeps_an_existing_config(service_root, wheel) -> None:
    root, _ = service_root
    config = root / "etc" / "wiimocapd" / "wiimocapd.toml"
    config.write_text("[publish]\nendpoints = [\"tcp://127.0.0.1:6000\"]\n")
    proc = subprocess.run([str(ROOT / "tools" / "install-service"), "--root", str(root),
                           "--wheel", str(wheel), "--pip-args", "--no-deps --no-index"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "kept the existing" in proc.stdout and "6000" in config.read_text()


def test_install_service_refuses_bad_arguments(tmp_path) -> None:
    tool = str(ROOT / "tools" / "install-service")
    for args, message in [(["--root", str(tmp_path), "--wheel", str(tmp_path / "no.whl")],
                           "wheel not found"),
                          (["--root", str(tmp_path), "--enable"], "--enable only applies"),
                          (["--root", str(tmp_path), "--python", "/nonexistent/python3"],
                           "no such interpreter"),
                          (["--bogus"], "unknown argument")]:
        proc = subprocess.run([tool, *args], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1 and message in proc.stderr, (args, proc.stderr)
        assert not (tmp_path / "opt").exists()


def test_installed_unit_verifies_against_the_installed_venv(service_root, tmp_path) -> None:
    """``systemd-analyze verify`` of the installed unit. verify checks that ExecStart= names an
    executable, on this machine's root; ``--root`` would also look for sysinit.target, /bin/kill
    ... under the scratch root, which has none. So the unit is verified with only its ExecStart=
    moved to where the scratch venv is; every other line is the installed one."""
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze not installed")
    root, _ = service_root
    unit = (root / "etc/systemd/system/wiimocapd.service").read_text()
    moved = unit.replace("ExecStart=/opt/wiimocapd/", f"ExecStart={root}/opt/wiimocapd/")
    assert moved.count(str(root)) == 1
    copy = tmp_path / "wiimocapd.service"
    copy.write_text(moved)
    proc = subprocess.run([exe, "verify", str(copy)], capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "wiimocapd.service" not in out, out
    # and the check is real: a venv without the entry point fails it
    copy.write_text(unit.replace("ExecStart=/opt/wiimocapd/", f"ExecStart={tmp_path}/opt/"))
    proc = subprocess.run([exe, "verify", str(copy)], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "is not executable" in proc.stdout + proc.stderr

