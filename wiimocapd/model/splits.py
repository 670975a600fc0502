"""The fixed whole-clip split of ``../shared/mocap/`` used for every held-out number we report.

Whole clips only: adjacent 60 Hz frames are near-duplicates, so a frame-level split would leak.
``TEST`` (12 clips) spans the motion types and both datasets (bow, wave goodbye small and big,
dash, guide, run x2, walk back/straight/turn, raise a hand, wave); every test motion type also
has other takes in training, so the test asks "a new performance of a known kind of motion",
which is what the paper's database approach can answer. Motions that exist only once (kick,
punch, slash, dance, call, respond) stay in training. ``VALIDATION`` (6 clips) is carved from
the training clips for tuning (smoothing cutoffs, k, network size); the test clips were never
used for any choice.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = ["TEST", "VALIDATION", "split_names", "split_paths"]

TEST: tuple[str, ...] = (
    "dataset-1_bow_tired_001",
    "dataset-1_bye_happy_001",
    "dataset-1_byebye_childish_001",
    "dataset-1_dash_proud_001",
    "dataset-1_guide_old_001",
    "dataset-1_run_giant_001",
    "dataset-1_walk-back_angry_001",
    "dataset-1_walk_tired_001",
    "dataset-2_raise-up-right-hand_active_001",
    "dataset-2_run_feminine_001",
    "dataset-2_walk-turn-right_masculine_001",
    "dataset-2_wave-left-hand_feminine_001",
)

VALIDATION: tuple[str, ...] = (
    "dataset-1_bow_angry_001",
    "dataset-1_byebye_tired_001",
    "dataset-1_walk_happy_001",
    "dataset-1_run_active_001",
    "dataset-2_wave-right-hand_elderly_001",
    "dataset-2_walk-turn-left_active_001",
)


def split_names(all_names: Iterable[str]) -> dict[str, list[str]]:
    """Partition clip names (stems) into ``train`` (incl. validation), ``fit`` (train minus
    validation), ``validation`` and ``test``, keeping the given order."""
    names = list(all_names)
    test = [n for n in names if n in TEST]
    val = [n for n in names if n in VALIDATION]
    train = [n for n in names if n not in TEST]
    fit = [n for n in train if n not in VALIDATION]
    return {"train": train, "fit": fit, "validation": val, "test": test}


def split_paths(mocap_dir: str | Path) -> dict[str, list[Path]]:
    """:func:`split_names` over the ``*.bvh`` files of a directory (sorted)."""
    paths = sorted(Path(mocap_dir).glob("*.bvh"))
    by = {p.stem: p for p in paths}
    return {k: [by[n] for n in v] for k, v in split_names(by).items()}
