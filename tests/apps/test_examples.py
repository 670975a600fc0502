"""The engine examples in tools/clients/examples, where they can run here."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.daemon_support import ROOT
from wiimocapd.client import StreamSkeleton, qmul
from wiimocapd.outputs.vmc import VmcEncoder, unity_rotation

EXAMPLES = ROOT / "tools" / "clients" / "examples"
MCS, MONO = shutil.which("mcs"), shutil.which("mono")
needs_mono = pytest.mark.skipif(MCS is None or MONO is None,
                                reason="no Mono C# compiler (apt-get install mono-mcs)")

_UNITY_STUBS = (Path(__file__).parent / "unity_stubs.cs").read_text()


@needs_mono
def test_the_unity_example_reads_the_daemons_vmc_datagrams(
        tmp_path: Path, model_skeleton: StreamSkeleton) -> None:
    assert MCS is not None and MONO is not None
    exe = tmp_path / "check.exe"
    build = subprocess.run([MCS, f"-out:{exe}", str(EXAMPLES / "unity" / "VmcPose.cs"),
                            str(EXAMPLES / "unity" / "VmcPoseCheck.cs")],
                           capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stdout + build.stderr
    sk = model_skeleton
    xyzw = Rotation.random(len(sk.joints), random_state=5).as_quat()
    quat = xyzw[:, [3, 0, 1, 2]].tolist()
    packets = VmcEncoder(sk).packets(quat, 3.25)
    files = []
    for i, p in enumerate(packets):
        files.append(tmp_path / f"frame-{i}.osc")
        files[-1].write_bytes(p)
    run = subprocess.run([MONO, str(exe), *map(str, files)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0] == "tracking True time 3.25"
    got = {}
    for line in lines[1:]:
        name, rest = line.split(" ", 1)
        pos, local, world = (np.array(part.split(), dtype=float) for part in rest.split(" | "))
        got[name] = (pos, local, world)
    assert set(got) == {h for h in sk.humanoid if h}
    # the world delta C# composes from the local rotations is the daemon's T-pose delta
    for h, d in zip(sk.humanoid, sk.tpose_world(quat), strict=True):
        want = np.array(unity_rotation(d))
        assert abs(abs(float(np.dot(got[h][2], want))) - 1.0) < 1e-5, h


@needs_mono
def test_the_unity_component_type_checks_against_unityengine_stand_ins(tmp_path: Path) -> None:
    assert MCS is not None
    stubs = tmp_path / "UnityStubs.cs"
    stubs.write_text(_UNITY_STUBS)
    build = subprocess.run([MCS, "-target:library", f"-out:{tmp_path / 'example.dll'}",
                            str(stubs), str(EXAMPLES / "unity" / "VmcPose.cs"),
                            str(EXAMPLES / "unity" / "WiimocapdVmcReceiver.cs")],
                           capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stdout + build.stderr


def _blender_module() -> Any:
    spec = importlib.util.spec_from_file_location(
        "wiimocapd_blender", EXAMPLES / "blender" / "wiimocapd_blender.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _q(r: Rotation) -> list[float]:
    x, y, z, w = r.as_quat()
    return [w, x, y, z]


def test_the_blender_example_turns_each_bone_by_its_tpose_delta() -> None:
    """Blender composes M = M_parent R_parent^-1 R basis; the example's basis must give
    M = D R for a named bone and follow the parent for a bone the stream does not know."""
    bl = _blender_module()
    names = [("Hips", None), ("Spine", "Hips"), ("Extra", "Spine"), ("LeftUpperLeg", "Hips")]
    rest = {n: _q(Rotation.random(random_state=i)) for i, (n, _) in enumerate(names)}
    deltas = {n: _q(Rotation.random(random_state=10 + i))
              for i, (n, _) in enumerate(names) if n != "Extra"}
    basis = bl.basis_rotations([(n, p, rest[n]) for n, p in names], deltas)
    m: dict[str, list[float]] = {}
    for n, p in names:
        r = rest[n]
        local_rest = r if p is None else qmul([rest[p][0], *(-np.array(rest[p][1:]))], r)
        m[n] = qmul(qmul(m[p], local_rest) if p else local_rest, basis[n])
    for n, p in names:
        want = qmul(deltas.get(n, deltas.get(p or "", [1.0, 0, 0, 0])), rest[n])
        assert abs(abs(float(np.dot(m[n], want))) - 1.0) < 1e-9, n


def test_blender_axes_are_z_up_facing_minus_y() -> None:
    bl = _blender_module()
    # a quarter turn about the stream's up (+Y) is a quarter turn about Blender's up (+Z)
    q = _q(Rotation.from_rotvec([0.0, np.pi / 2, 0.0]))
    got = Rotation.from_quat(np.array(bl.to_blender(q))[[1, 2, 3, 0]])
    np.testing.assert_allclose(got.as_rotvec(), [0.0, 0.0, np.pi / 2], atol=1e-12)
