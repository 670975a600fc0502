"""The fixed whole-clip split of the 60-clip development set (clips of the
Bandai-Namco-Research-Motiondataset) used for every held-out number we report.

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

__all__ = ["TEST", "TEST_STYLES", "VALIDATION", "VALIDATION_STYLES", "large_split_names",
           "large_split_paths", "split_names", "split_paths"]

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


# --- the split of the whole motion set (mocap/ and mocap-large, 2,646 clips) ------------------

#: Styles held out whole: no clip of these styles is ever trained on in a held-out run, so the
#: test asks "a known motion performed in a style never seen". One style per dataset.
TEST_STYLES: dict[str, tuple[str, ...]] = {"dataset-1": ("tired",), "dataset-2": ("feminine",)}
#: Carved from training for choices (like VALIDATION above); never a test clip.
VALIDATION_STYLES: dict[str, tuple[str, ...]] = {"dataset-1": ("happy",),
                                                 "dataset-2": ("elderly",)}
#: Takes held out whole from the styles that are trained on: dataset-2 has 16-104 takes of each
#: content and style, so every tenth of them (take number divisible by 10) is a new take of a
#: known kind of motion; dataset-1 has one take each, whose held-out takes are ``TEST``.
TEST_TAKE_MODULUS = 10
VALIDATION_TAKE_REMAINDER = 5


def _parts(name: str) -> tuple[str, str, str, int] | None:
    bits = name.split("_")
    if len(bits) != 4 or not bits[3].isdigit():
        return None
    return bits[0], bits[1], bits[2], int(bits[3])


def _role(name: str) -> str:
    parts = _parts(name)
    dataset, _content, style, take = parts or ("", "", "", 0)
    if (name in TEST or style in TEST_STYLES.get(dataset, ())
            or (dataset == "dataset-2" and take % TEST_TAKE_MODULUS == 0)):
        return "test"
    if (name in VALIDATION or style in VALIDATION_STYLES.get(dataset, ())
            or (dataset == "dataset-2"
                and take % TEST_TAKE_MODULUS == VALIDATION_TAKE_REMAINDER)):
        return "validation"
    return "train"


def large_split_names(all_names: Iterable[str], per_group: int = 1) -> dict[str, list[str]]:
    """Partition clip names of the whole set into ``train`` (everything not test, validation
    included: what a held-out run trains on), ``fit`` (train minus validation), ``validation``,
    ``test`` (every held-out clip) and ``test_eval``: the held-out clips scored, the first
    ``per_group`` takes of each held-out (dataset, content, style) group plus every ``TEST``
    clip, so the score weighs each kind of motion alike instead of the second dataset's many
    arm raises. Names outside the dataset's naming are trained on."""
    names = list(all_names)
    role = {n: _role(n) for n in names}
    test = [n for n in names if role[n] == "test"]
    val = [n for n in names if role[n] == "validation"]
    train = [n for n in names if role[n] != "test"]
    taken: dict[tuple[str, str, str], int] = {}
    test_eval = []
    for n in sorted(test, key=lambda n: (_parts(n) or ("", "", "", 0))[3]):
        p = _parts(n)
        g = (p[0], p[1], p[2]) if p else (n, "", "")
        if n in TEST or taken.get(g, 0) < per_group:
            taken[g] = taken.get(g, 0) + 1
            test_eval.append(n)
    order = {n: i for i, n in enumerate(names)}
    test_eval.sort(key=order.__getitem__)
    return {"train": train, "fit": [n for n in train if role[n] != "validation"],
            "validation": val, "test": test, "test_eval": test_eval}


def large_split_paths(folders: Iterable[str | Path], per_group: int = 1
                      ) -> dict[str, list[Path]]:
    """:func:`large_split_names` over the ``*.bvh`` files of several folders (a clip name found
    twice is taken once, from the first folder)."""
    by: dict[str, Path] = {}
    for folder in folders:
        for p in sorted(Path(folder).glob("*.bvh")):
            by.setdefault(p.stem, p)
    names = sorted(by)
    return {k: [by[n] for n in v] for k, v in large_split_names(names, per_group).items()}
