"""What a network sees of a large, lopsided motion set: per-frame sampling weights.

The Bandai Namco set has one take per content and style in its first dataset and dozens per
combination in its second (2,448 of its 2,646 clips: arm raises, waves, walks, runs). Drawn in
proportion to frames, the second dataset's few contents would crowd out the motions only the
first has (punch, call, slash). ``"content-style"`` gives every content the same share, every
style the same share of its content, and the frames of a style equal shares of that, so more
takes of a kind add variety without adding weight. Clip names are read as
``<dataset>_<content>_<style>_<take>`` (the dataset's own naming, ``+mirror`` and ``@0.8x``
variants belonging to their clip); a name that does not follow it is a content of its own.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["BALANCE_SCHEMES", "balanced_weights", "clip_group"]

BALANCE_SCHEMES = ("none", "content-style")
_NAME = re.compile(r"^(?P<dataset>[^_]+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)")


def clip_group(name: str) -> tuple[str, str]:
    """(content, style) of a clip name; content includes the dataset (the two datasets'
    "walk" and "run" were captured apart)."""
    base = re.split(r"[+@]", name, maxsplit=1)[0]
    m = _NAME.match(base)
    if m is None:
        return base, ""
    return f"{m['dataset']}_{m['content']}", m["style"]


def balanced_weights(clip: NDArray[np.integer], names: Sequence[str],
                     scheme: str = "content-style") -> NDArray[np.float64] | None:
    """Per-row sampling weights (summing to 1) for rows of clips ``clip`` (indices into
    ``names``), or None for ``"none"`` (uniform over rows)."""
    if scheme not in BALANCE_SCHEMES:
        raise ValueError(f"balance: expected one of {', '.join(BALANCE_SCHEMES)}, got {scheme!r}")
    if scheme == "none":
        return None
    clip = np.asarray(clip, dtype=np.int64)
    groups = [clip_group(n) for n in names]
    contents = sorted({g[0] for g in groups})
    styles = sorted(set(groups))
    cidx = {c: i for i, c in enumerate(contents)}
    sidx = {g: i for i, g in enumerate(styles)}
    row_style = np.array([sidx[g] for g in groups], dtype=np.int64)[clip]
    style_content = np.array([cidx[g[0]] for g in styles], dtype=np.int64)
    rows_per_style = np.bincount(row_style, minlength=len(styles)).astype(np.float64)
    present = rows_per_style > 0
    styles_per_content = np.bincount(style_content[present], minlength=len(contents))
    n_contents = int(np.count_nonzero(styles_per_content))
    share = 1.0 / (n_contents * styles_per_content[style_content].clip(min=1)
                   * rows_per_style.clip(min=1))
    w = share[row_style]
    return w / w.sum()
