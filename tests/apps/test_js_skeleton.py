"""The JavaScript skeleton helper (viewer and Node client) computes what the Python client does."""

from __future__ import annotations

import json
import shutil
import subprocess
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.daemon_support import ROOT
from wiimocapd.client import StreamSkeleton

NODE = shutil.which("node")


@pytest.mark.skipif(NODE is None, reason="no node to run the JavaScript helper")
def test_node_and_python_agree_on_fk_and_tpose_rotations(
        model_skeleton_msg: dict[str, Any]) -> None:
    n = len(model_skeleton_msg["joints"])
    xyzw = Rotation.random(n, random_state=7).as_quat()
    quat = xyzw[:, [3, 0, 1, 2]].tolist()
    script = (
        "import { StreamSkeleton } from './tools/clients/node/skeleton.mjs';\n"
        "import { readFileSync } from 'node:fs';\n"
        "const [msg, quat] = JSON.parse(readFileSync(0, 'utf8'));\n"
        "const sk = StreamSkeleton.fromMessage(msg);\n"
        "const g = sk.grounded(quat, 1.1);\n"
        "console.log(JSON.stringify({local: sk.tposeLocal(quat), pos: g.positions,"
        " ends: g.ends, bones: Object.keys(sk.humanoidPose(quat))}));\n"
    )
    out = subprocess.run([NODE, "--input-type=module", "-e", script], cwd=ROOT,
                         input=json.dumps([model_skeleton_msg, quat]), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    sk = StreamSkeleton.from_message(model_skeleton_msg)
    pos, _, ends = sk.grounded(quat, 1.1)
    np.testing.assert_allclose(js["local"], sk.tpose_local(quat), atol=1e-12)
    np.testing.assert_allclose(js["pos"], pos, atol=1e-12)
    for a, b in zip(js["ends"], ends):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_allclose(a, b, atol=1e-12)
    assert js["bones"] == list(sk.humanoid_pose(quat))


@pytest.mark.skipif(NODE is None, reason="no node to check the Node client")
def test_the_node_client_parses() -> None:
    """listen.mjs (its packages are not installed here: a syntax check only)."""
    assert NODE is not None
    out = subprocess.run([NODE, "--check", str(ROOT / "tools" / "clients" / "node" / "listen.mjs")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
