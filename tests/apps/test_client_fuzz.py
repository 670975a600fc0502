"""The client's skeleton parser against any input (Hypothesis)."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.apps.test_humanoid import _random_pose
from wiimocapd.client import StreamSkeleton
from wiimocapd.errors import WireError


_JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 300) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4),
    max_leaves=30)
_KEYS = ("joints", "parents", "offsets", "joints_version", "rest", "rest_rotations",
         "end_sites", "humanoid")


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(_KEYS), _JSONISH, max_size=8),
       st.lists(st.lists(st.floats(), min_size=4, max_size=4), max_size=3))
def test_any_skeleton_message_is_read_or_refused_with_wire_error(
        msg: dict[str, Any], pose: list[list[float]]) -> None:
    """Hostile or broken skeleton messages never raise anything but WireError."""
    try:
        sk = StreamSkeleton.from_message(msg)
    except WireError:
        return
    try:
        sk.tpose_local(pose)
        sk.grounded(pose)
    except WireError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**31 - 1))
def test_any_valid_tree_reads(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, i)) for i in range(1, n)]
    msg = {"joints": [f"j{i}" for i in range(n)], "parents": parents,
           "offsets": rng.normal(size=(n, 3)).tolist(), "joints_version": seed}
    sk = StreamSkeleton.from_message(msg)
    pos, rot = sk.world(_random_pose(n, seed))
    assert len(pos) == n and all(np.isfinite(p).all() for p in pos)
