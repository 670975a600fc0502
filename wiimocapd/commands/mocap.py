"""Training motion capture: `wiimocapd mocap fetch` gets the BVH clips models are trained on."""

from __future__ import annotations

import argparse
import signal
import time

from ..mocap import (DATASET_ATTRIBUTION, DATASET_COMMIT, DATASET_LICENSE, DATASET_REPOSITORY,
                     DEFAULT_SOURCE, LICENSE_FILE, MANIFEST, fetch_mocap)
from ._common import ProgressBar

FETCH_HELP = f"""\
Get the training motion: the BVH clips of a dataset archive or folder, written flat under their
own file names into --out, with {MANIFEST} (md5 of each clip, `md5sum -c {MANIFEST}` checks them)
and {LICENSE_FILE} (source, attribution, licence).

Default source: the GitHub repository {DATASET_REPOSITORY}
at commit {DATASET_COMMIT} (3,077 clips), downloaded as its .zip archive.
{DATASET_ATTRIBUTION} Licence {DATASET_LICENSE}: non-commercial
use only; a model trained on the clips is a derived work under the same terms. Cite
arXiv:2306.08861.

--from takes a URL, a .zip (e.g. a GitHub archive, top folder <repo>-<commit>/), .tar.gz, .tar.xz,
.tar.bz2 or .tar file (recognised by content), or a folder (searched recursively). Only *.bvh
clips are kept; an {MANIFEST} in the source is checked against them.

Safe to interrupt or fail: clips are written into a hidden folder beside --out and moved into place
at the end, so --out is either the old one or the complete new one (Ctrl-C and SIGTERM remove the
hidden folder; one left by a killed run is removed by the next). A download that breaks is
retried and resumed (HTTP Range on a .part file beside --out, kept for the next run when the
server names the file's version). An --out that is not empty must be an earlier fetch; it is
replaced whole. Archives are checked: a member outside the archive ('..', absolute paths), a link
named .bvh, a clip over 64 MiB, over 8 GiB unpacked or over 100,000 members is refused.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="mocap_command", metavar="ACTION", required=True)
    f = sub.add_parser("fetch", help="download or unpack the training clips into a folder",
                       description=FETCH_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("--from", dest="source", metavar="URL|ARCHIVE|DIR",
                   help=f"where the clips come from (default: {DEFAULT_SOURCE})")
    f.add_argument("--out", metavar="DIR",
                   help="folder to fill (default: $XDG_CACHE_HOME/wiimocapd/mocap, "
                        "else ~/.cache/wiimocapd/mocap)")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(_mocap_run=run_fetch)


def run(args: argparse.Namespace) -> int:
    return int(args._mocap_run(args))


def run_fetch(args: argparse.Namespace) -> int:
    t0 = time.monotonic()
    bar = None if args.quiet else ProgressBar()
    # SIGTERM unwinds like Ctrl-C, so the staging folder is removed on the way out
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        clips = fetch_mocap(args.source, args.out, progress=bar)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if bar is not None:
            bar.close()
    out = clips[0].parent
    mb = sum(p.stat().st_size for p in clips) / 1e6
    print(f"{out}: {len(clips)} clips ({mb:.1f} MB) from {args.source or DEFAULT_SOURCE}, "
          f"with {MANIFEST} and {LICENSE_FILE}, in {time.monotonic() - t0:.1f} s")
    return 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
