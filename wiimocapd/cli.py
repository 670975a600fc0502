"""The ``wiimocapd`` console script: one entry point, one subcommand per job.

Subcommand modules are imported lazily so ``wiimocapd --help`` stays instant and a broken optional
piece cannot stop the others. Every :class:`~wiimocapd.errors.WiimocapError` becomes one line on
stderr and exit status 1 (2 for usage errors, as argparse does).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import threading
from collections.abc import Sequence

from . import __version__
from .errors import WiimocapError

#: subcommand -> (module in wiimocapd.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "capture": ("capture", "stream 60 Hz sensor frames from controllers or a recording"),
    "record": ("record", "record the connected controllers to a hid-recorder file"),
    "inspect": ("inspect", "summarise a hid-recorder file: devices, calibration, rates"),
    "synth": ("synth", "synthesise Wii Remote recordings from BVH motion capture"),
    "mocap": ("mocap", "get the training motion capture clips (mocap fetch)"),
    "sync": ("sync", "align a recording with its mocap take by the fist strikes"),
    "database": ("database", "build a synchronised (sensor frame, pose) database"),
    "train": ("train", "train a pose model from mocap and recordings"),
    "eval": ("evaluate", "evaluate a model against ground-truth mocap"),
    "export": ("export", "run a model over a recording and write the poses as BVH"),
    "run": ("run", "run the daemon: capture, estimate and publish poses"),
    "calibrate": ("calibrate", "calibrate how the remotes are strapped on (running daemon)"),
    "listen": ("listen", "subscribe to a running daemon and print poses and rates"),
    "view": ("view", "serve a live 3-D view of a running daemon's stream in a browser"),
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="wiimocapd",
        description="Full-body motion capture from four Wii Remotes and four Nunchuks.",
    )
    parser.add_argument("--version", action="version", version=f"wiimocapd {__version__}")
    parser.add_argument("--log-level", default="info",
                        choices=["debug", "info", "warning", "error"], help="log verbosity")
    parser.add_argument("--log-json", action="store_true", default=None,
                        help="JSON log lines (default: only when stderr is not a terminal)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(f"wiimocapd.commands.{module_name}")
        p = sub.add_parser(name, help=help_text, description=module.__doc__)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` without parsing it (the parser imports every command)."""
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--log-level":
            skip = True
        elif not arg.startswith("-"):
            return arg
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv``, run the subcommand, and map our errors to a one-line message."""
    args_list = sys.argv[1:] if argv is None else list(argv)
    if _command_of(args_list) == "run" and threading.current_thread() is threading.main_thread():
        from .signals import hold_reloads

        hold_reloads()  # before the slow imports below: a SIGHUP now must not kill the daemon
    parser = build_parser()
    args = parser.parse_args(args_list)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from .logs import configure_logging

    configure_logging(as_json=args.log_json, level=args.log_level)
    try:
        rc = int(args._run(args) or 0)
    except WiimocapError as err:
        print(f"wiimocapd {args.command}: error: {err}", file=sys.stderr)
        return 1
    except PermissionError as err:
        print(f"wiimocapd {args.command}: error: {err} (see systemd/README.md for the udev rule)",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    if argv is None and args.command == "run":
        _exit_now(rc)
    return rc


def _exit_now(rc: int) -> None:
    """End the stopped daemon without the interpreter's teardown: the daemon has closed its
    sockets and logged ``daemon_stopped``; tearing down numpy, scipy and numba then costs
    0.3-1.5 s of CPU (more on a busy host), and a service asked to stop should be gone."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
