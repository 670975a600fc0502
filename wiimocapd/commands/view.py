"""Serve the live viewer: the daemon's pose stream drawn in 3-D in a browser.

Subscribes to ENDPOINT (default ``tcp://127.0.0.1:5556``) and serves a page on ``--http``
(default ``127.0.0.1:8765``, loopback only) that draws the skeleton live (drag to orbit, wheel to
zoom, "Reset view"), the pose rate, seq gaps, which sensors are missing or stale, and each
sensor's acceleration over the last 5 s. Everything the page needs is in the package; it works
offline. Prints the URL; ``--open`` also opens it in the default browser. Ctrl-C stops.
"""

from __future__ import annotations

import argparse
import sys
import webbrowser

from ..publish.publisher import DEFAULT_ENDPOINT
from ..viewer.server import DEFAULT_HTTP, ViewerServer


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``wiimocapd view``."""
    parser.add_argument("endpoint", nargs="?", default=DEFAULT_ENDPOINT,
                        help=f"the daemon's ZeroMQ endpoint (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--http", default=DEFAULT_HTTP, metavar="HOST:PORT",
                        help=f"where to serve the page, a loopback address (default "
                             f"{DEFAULT_HTTP}; port 0 picks a free one)")
    parser.add_argument("--open", action="store_true", help="open the page in a browser")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds (default: until Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    """Serve until interrupted (or ``--seconds``)."""
    server = ViewerServer(args.http, args.endpoint)
    print(f"wiimocapd view: {server.url}  (stream {args.endpoint})", flush=True)
    if args.open:
        webbrowser.open(server.url)
    try:
        server.serve(args.seconds)
    except KeyboardInterrupt:
        print("wiimocapd view: stopped", file=sys.stderr)
    return 0
