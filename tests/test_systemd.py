"""systemd/udev files: the unit verifies and keeps its hardening; rules match Bluetooth nodes."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

SYSTEMD = Path(__file__).resolve().parent.parent / "systemd"
UNIT = SYSTEMD / "wiimocapd.service"


def unit_settings() -> dict[str, list[str]]:
    """Key -> values of the unit file (comments dropped, repeated keys kept)."""
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if line and not line.startswith(("#", ";", "[")) and "=" in line:
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


def systemd_analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze not installed")
    return exe


def runnable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart pointing at an existing binary, so verify checks the rest."""
    text = re.sub(r"^ExecStart=.*$", "ExecStart=/bin/true", UNIT.read_text(), flags=re.M)
    copy = tmp_path / "wiimocapd.service"
    copy.write_text(text)
    return copy


def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    exe = systemd_analyze()
    proc = subprocess.run([exe, "verify", str(runnable_copy(tmp_path))], capture_output=True,
                          text=True, timeout=30)
    out = proc.stdout + proc.stderr
    if proc.returncode != 0 and re.search(r"Failed to (connect|initialize)|No such file.*bus", out):
        pytest.skip(f"systemd-analyze verify unusable here: {out.strip()[:200]}")
    assert proc.returncode == 0, out
    assert "wiimocapd.service" not in out, out  # no warnings about our unit either


def test_unit_exposure_is_at_most_1_5(tmp_path: Path) -> None:
    exe = systemd_analyze()
    proc = subprocess.run([exe, "security", "--offline=yes", "--no-pager",
                           str(runnable_copy(tmp_path))], capture_output=True, text=True,
                          timeout=30)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", proc.stdout + proc.stderr)
    if m is None:
        pytest.skip(f"systemd-analyze security --offline unsupported: {proc.stderr.strip()[:200]}")
    assert float(m[1]) <= 1.5, proc.stdout


def test_unit_essentials() -> None:
    s = unit_settings()
    assert s["Type"] == ["notify"] and s["WatchdogSec"] == ["5"]
    assert s["ExecStart"] == ["/opt/wiimocapd/bin/wiimocapd run --config "
                              "/etc/wiimocapd/wiimocapd.toml"]  # the venv of tools/install-service
    assert s["ExecReload"] == ["/bin/kill -HUP $MAINPID"] and s["Restart"] == ["on-failure"]
    assert (s["User"], s["Group"]) == (["wiimocapd"], ["wiimocapd"])
    # hidraw must stay reachable under the sandbox
    assert s["PrivateDevices"] == ["no"] and s["DeviceAllow"] == ["char-hidraw rw"]
    for key, value in [("ProtectSystem", "strict"), ("ProtectHome", "yes"), ("PrivateTmp", "yes"),
                       ("NoNewPrivileges", "yes"), ("CapabilityBoundingSet", ""),
                       ("AmbientCapabilities", ""),
                       ("MemoryDenyWriteExecute", "yes"),
                       ("IPAddressDeny", "any"), ("IPAddressAllow", "localhost"),
                       ("UMask", "0077"), ("RuntimeDirectory", "wiimocapd"),
                       ("StateDirectory", "wiimocapd"), ("ConfigurationDirectory", "wiimocapd")]:
        assert s[key] == [value], key
    assert s["RestrictAddressFamilies"] == ["AF_UNIX AF_INET AF_INET6 AF_NETLINK"]
    # a flood from a client or a file stays inside the unit, not on the host
    assert s["MemoryMax"] == ["1G"] and s["TasksMax"] == ["64"] and s["PrivateMounts"] == ["yes"]
    # a death by SIGHUP (before Python runs) is restarted, not taken as a clean exit
    assert s["RestartForceExitStatus"] == ["SIGHUP"]
    assert "@system-service" in s["SystemCallFilter"]


def test_udev_rule_matches_bluetooth_hid_names_not_usb_attrs() -> None:
    rules = [ln for ln in (SYSTEMD / "70-wiimocapd.rules").read_text().splitlines()
             if ln and not ln.startswith("#")]
    assert rules == [
        f'KERNEL=="hidraw*", SUBSYSTEM=="hidraw", KERNELS=="0005:057E:{pid}.*", MODE="0660", '
        f'GROUP="wiimocapd"' for pid in ("0306", "0330")
    ]


def test_sysusers_creates_the_group_the_rule_names(tmp_path: Path) -> None:
    line = next(ln for ln in (SYSTEMD / "wiimocapd.sysusers").read_text().splitlines()
                if ln.startswith("u "))
    assert line.split()[:2] == ["u", "wiimocapd"]
    exe = shutil.which("systemd-sysusers")
    if exe is None:
        return
    (tmp_path / "etc").mkdir()
    proc = subprocess.run(
        [exe, "--dry-run", f"--root={tmp_path}", str(SYSTEMD / "wiimocapd.sysusers")],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Creating group 'wiimocapd'" in proc.stdout + proc.stderr


def test_no_advice_removes_the_remotes_hidraw_node() -> None:
    # with CONFIG_HID_WIIMOTE, hid-generic refuses 057e:0306/0330: blacklisting hid_wiimote leaves
    # no driver and no /dev/hidrawN (issue 18); the kernel driver bound is the supported setup
    assert not list(SYSTEMD.glob("*modprobe*"))
    for doc in (SYSTEMD / "README.md", SYSTEMD.parent / "README.md"):
        text = " ".join(doc.read_text().split())
        assert "wiimocapd-modprobe.conf" not in text and "modprobe -r" not in text, doc
        assert "hid.ignore_special_drivers=1" in text and "Do not blacklist" in text, doc
    script = (SYSTEMD.parent / "tools" / "install-service").read_text()
    assert "modprobe.d" not in script and "modprobe -r" not in script


_UNDER_MDWE = """
import ctypes, sys
# PR_SET_MDWE(PR_MDWE_REFUSE_EXEC_GAIN): what systemd's MemoryDenyWriteExecute=yes enforces
if ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0) != 0:
    print("MDWE unsupported")
    sys.exit(0)
from wiimocapd.cli import main
rc = main(sys.argv[1:])
print("rc", rc)
sys.exit(rc)
"""


def test_daemon_runs_the_default_model_without_writable_executable_memory(tmp_path: Path) -> None:
    """The unit's MemoryDenyWriteExecute=yes holds: the daemon loads the bundled default model
    and streams a recording with the kernel refusing any page that becomes executable (no JIT
    anywhere on its path)."""
    import sys

    root = SYSTEMD.parent
    proc = subprocess.run(
        [sys.executable, "-c", _UNDER_MDWE, "--log-json", "run", "--replay",
         str(root / "fixtures" / "demo.hid"), "--fast", "--seconds", "2", "--model",
         str(root / "wiimocapd" / "data" / "default-model.npz"), "--pub", f"ipc://{tmp_path}/pose.sock"],
        capture_output=True, text=True, timeout=120, check=False, cwd=root)
    if "MDWE unsupported" in proc.stdout:
        pytest.skip("this kernel has no PR_SET_MDWE (Linux < 6.3)")
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stderr.splitlines()
    stopped = [ln for ln in lines if '"daemon_stopped"' in ln]
    assert stopped and '"seq": 120' in stopped[0], proc.stderr[-2000:]
    # nothing fell back or failed on the way (journald priorities: 6 info, 7 debug)
    assert all(ln.startswith(("<6>", "<7>")) for ln in lines), proc.stderr[-2000:]
