"""Training recipes: which clip variants a model learns from and how long it trains.

A recipe is data (:class:`Recipe`), so the shipped model, the held-out benchmark of the recipe
(``tools/eval-large``) and a user's own build run the same thing. ``QUICK`` is the recipe of the
60-clip development set (every clip also mirrored and played 0.8x and 1.25x as fast, 30 epochs
per network); ``FULL`` is the shipped model's, for thousands of clips: the same augmentations
where data is scarce, i.e. for the clips whose content and style has at most
``augment_max_takes`` takes (the first dataset's one or two takes per kind; the second
dataset's 16-104 takes per kind already vary in tempo and come in both handednesses: raise
and wave left and right, turn left and right), a fixed number of optimiser steps on
minibatches balanced over contents and styles (``model.balance``), every second frame's
window.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .dataset import Database, build_from_bvh
from ..model.balance import clip_group
from ..model.runtime import PoseModel
from .fit import train_model

Progress = Callable[[int, int, str], None]

__all__ = ["FULL", "QUICK", "RECIPES", "Recipe", "train_recipe", "training_database"]


@dataclass(frozen=True)
class Recipe:
    name: str
    method: str = "limbheads"
    mirror: bool = True
    speeds: tuple[float, ...] = (0.8, 1.25)
    #: mirror and tempo variants only of clips whose (content, style) has at most this many
    #: takes in the given set; 0 = of every clip
    augment_max_takes: int = 0
    params: dict[str, Any] = field(default_factory=dict)


QUICK = Recipe("quick")
FULL = Recipe("full", augment_max_takes=2,
              params={"steps": 30000, "balance": "content-style", "frame_stride": 2})
RECIPES = {r.name: r for r in (QUICK, FULL)}


def _scarce_clips(paths: Sequence[Path], recipe: Recipe) -> list[Path]:
    if recipe.augment_max_takes <= 0:
        return list(paths)
    takes = Counter(clip_group(p.stem) for p in paths)
    return [p for p in paths if takes[clip_group(p.stem)] <= recipe.augment_max_takes]


def training_database(paths: Sequence[str | os.PathLike[str]], recipe: Recipe, *,
                      profile: str = "realistic", seed: int = 0,
                      cache: str | os.PathLike[str] | None = None, jobs: int = 1,
                      progress: Progress | None = None) -> Database:
    """Every clip variant the recipe trains on, synthesised (or read from ``cache``)."""
    clips = [Path(p) for p in paths]
    variants: list[tuple[list[Path], bool, float]] = [(clips, False, 1.0)]
    scarce = _scarce_clips(clips, recipe)
    if recipe.mirror and scarce:
        variants.append((scarce, True, 1.0))
    variants += [(scarce, False, v) for v in recipe.speeds if scarce]
    dbs = []
    for k, (ps, m, v) in enumerate(variants):
        what = "clips" + (" mirrored" if m else "") + (f" at {v:g}x" if v != 1.0 else "")

        def prog(i: int, n: int, msg: str, what: str = what, k: int = k) -> None:
            if progress:
                progress(i, n, f"{k + 1}/{len(variants)} {what}: {Path(msg).name}")

        dbs.append(build_from_bvh(ps, profile=profile, seed=seed, mirror=m, speed=v,
                                  cache=cache, jobs=jobs, progress=prog))
    return Database.concat(dbs)


def train_recipe(db: Database, recipe: Recipe, *, seed: int = 0,
                 progress: Progress | None = None, **params: Any) -> PoseModel:
    """Train the recipe's method on ``db`` (from :func:`training_database`); ``params``
    override the recipe's."""
    model = train_model(db, recipe.method, seed=seed, progress=progress,
                        **{**recipe.params, **params})
    model.header["recipe"] = recipe.name
    return model
