"""Train a pose model from mocap clips (sensors synthesised) or recordings, or a database.

Without --hid the sensors of every BVH clip are synthesised by the simulated controllers
(--profile, --seed); with --hid each recording is paired with the BVH clip in the same position
and aligned by the fist strikes; --database DB.npz skips both. --sensors trains on a subset of
the eight sensors (comma-separated names). --param KEY=VALUE overrides a method parameter
(JSON values, e.g. --param n_nets=2 --param hidden=[128,128]; cutoff_hz and causal_cutoff_hz
set the offline and the live smoothing, lead_frames how many frames past its window each
estimate looks: limbheads' 6 make up for its 3 Hz live filter, 0 suits offline use).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from ..synthesis.profiles import PROFILES
from ._common import progress_printer


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..model.methods import DEFAULT_METHOD, METHODS

    p.add_argument("--bvh", nargs="+", metavar="CLIP.bvh", help="mocap clips")
    p.add_argument("--hid", nargs="+", metavar="REC.hid",
                   help="real recordings, one per clip in the same order")
    p.add_argument("--database", nargs="+", metavar="DB.npz",
                   help="use prebuilt database(s) instead (several are concatenated)")
    p.add_argument("--sessions", type=int, default=1, metavar="K",
                   help="synthesise K sensor sessions per clip (seeds SEED..SEED+K-1)")
    p.add_argument("--mirror", action="store_true",
                   help="also train on every clip mirrored left-right (synthesised sensors)")
    p.add_argument("--speeds", metavar="F,...",
                   help="also train on every clip played F times faster, e.g. 0.8,1.25 "
                        "(tempo augmentation)")
    p.add_argument("--recipe", choices=["quick", "full"],
                   help="a whole training recipe instead of --mirror and --speeds: 'full' is the "
                        "bundled model's, for thousands of clips (a `wiimocapd mocap fetch` "
                        "folder), 'quick' the 60-clip set's")
    p.add_argument("--cache", metavar="DIR",
                   help="keep every synthesised clip here and reuse it in later trainings")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="synthesise N clips at once (worker processes)")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="output model")
    p.add_argument("--method", default=DEFAULT_METHOD, choices=list(METHODS),
                   help=f"pose model (default: {DEFAULT_METHOD})")
    p.add_argument("--profile", default="realistic", choices=sorted(PROFILES),
                   help="sensor error model for synthesis (default: realistic)")
    p.add_argument("--seed", type=int, default=0, help="random seed (synthesis and training)")
    p.add_argument("--sensors", metavar="NAME,...", help="train on these sensors only")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="method parameter override (JSON value)")


def _params(items: list[str]) -> dict[str, object]:
    from ..errors import ConfigError

    out: dict[str, object] = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep or not key:
            raise ConfigError(f"--param: expected KEY=VALUE, got {it!r}")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out


def _speeds(text: str | None) -> list[float]:
    from ..errors import ConfigError

    out = []
    for item in (text or "").split(","):
        if not item.strip():
            continue
        try:
            v = float(item)
        except ValueError:
            raise ConfigError(f"--speeds: expected comma-separated factors, got {item!r}") from None
        if not 0.25 <= v <= 4.0:
            raise ConfigError(f"--speeds: expected factors in [0.25, 4], got {v}")
        if v != 1.0:
            out.append(v)
    return out


def run(args: argparse.Namespace) -> int:
    from ..training.dataset import Database, build_from_bvh, build_from_recordings
    from ..errors import ConfigError
    from ..training.fit import train_model

    if not args.database and not args.bvh:
        raise ConfigError("give --bvh clips (optionally with --hid recordings) or --database")
    recipe = None
    if args.recipe:
        from ..training.recipes import RECIPES, training_database

        if args.mirror or args.speeds or args.hid or args.database or args.sessions != 1:
            raise ConfigError("--recipe: give the clips with --bvh only (the recipe chooses "
                              "the variants)")
        recipe = RECIPES[args.recipe]
    if args.jobs < 1:
        raise ConfigError(f"--jobs: expected >= 1, got {args.jobs}")
    if recipe is not None:
        db = training_database(args.bvh, recipe, profile=args.profile, seed=args.seed,
                               cache=args.cache, jobs=args.jobs,
                               progress=progress_printer("database"))
    elif args.database:
        db = Database.concat([Database.load(p) for p in args.database])
    elif args.hid:
        db = build_from_recordings(args.bvh, args.hid, progress=progress_printer("database"))
    else:
        if args.sessions < 1:
            raise ConfigError(f"--sessions: expected >= 1, got {args.sessions}")
        # the clips, their mirror images, then the clips at each extra tempo (not mirrored:
        # mirrored tempo variants added nothing on the cross-validation, docs/model.md)
        variants = [(False, 1.0)] + ([(True, 1.0)] if args.mirror else [])
        variants += [(False, v) for v in _speeds(args.speeds)]
        db = Database.concat([build_from_bvh(args.bvh, profile=args.profile, seed=args.seed + k,
                                             progress=progress_printer("database"), mirror=m,
                                             speed=v, cache=args.cache, jobs=args.jobs)
                              for m, v in variants for k in range(args.sessions)])
    sensors = [s.strip() for s in args.sensors.split(",") if s.strip()] if args.sensors else None
    t0 = time.monotonic()
    params = {**(recipe.params if recipe else {}), **_params(args.param)}
    if recipe is not None and args.method != recipe.method:
        params = _params(args.param)  # another method: the recipe's clips, its own defaults
    try:
        model = train_model(db, args.method, sensors=sensors, seed=args.seed,
                            progress=progress_printer(f"train {args.method}"), **params)
    except ValueError as err:
        raise ConfigError(str(err)) from err
    dt = time.monotonic() - t0
    model.save(args.out)
    print(f"{args.out}: {args.method} on {db.n_frames} frames of {len(db.clips)} clips, "
          f"sensors {','.join(model.used_sensors)}, trained in {dt:.1f} s", file=sys.stdout)
    return 0
