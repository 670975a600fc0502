"""Outputs: where each tick's pose goes (the ZeroMQ stream, VMC, VRChat OSC, the viewer ...).

The daemon builds one output per configured entry — ``[publish]`` is the ZeroMQ stream
(:mod:`wiimocapd.outputs.zmq`), always there; each ``[[output]]`` table adds one::

    [[output]]
    kind = "vmc"            # the module wiimocapd/outputs/vmc.py
    target = "127.0.0.1:39539"

— and per tick hands every output the same :class:`~wiimocapd.outputs.base.PoseFrame`. An
output that raises is logged (the first time, then every 600th) and the others go on; one whose
:meth:`poll` raises :class:`~wiimocapd.outputs.base.OutputFailed` is closed and dropped, and
the daemon stops only when none is left.

Writing an output (one module here, named as its kind; nothing else to edit)::

    from wiimocapd.outputs import OutputEnv, PoseFrame, StatusFrame, register_output

    @dataclass(frozen=True)
    class VmcSettings:
        target: str = "127.0.0.1:39539"

    @register_output("vmc")
    class VmcOutput:
        @staticmethod
        def parse_settings(table, problem, where) -> VmcSettings:
            # validate the table (``kind`` already taken out); problem("target", "expected
            # HOST:PORT, got 5") for each bad key: the config error then reads
            # "/etc/wiimocapd/wiimocapd.toml: 1 problem(s): output[0].target: expected ..."
            ...
        def __init__(self, settings: VmcSettings, env: OutputEnv) -> None: ...  # no I/O yet
        def open(self) -> None: ...                      # connect/bind; WiimocapError if not
        def send_skeleton(self, skeleton) -> None: ...   # at start and when a reload changes it
        def send_status(self, status: StatusFrame) -> None: ...   # ~1 Hz
        def send_pose(self, frame: PoseFrame) -> None: ...        # every tick, never blocking
        def poll(self) -> None: ...                      # once per tick, before the sends
        def close(self) -> None: ...                     # idempotent

Optional methods the daemon uses when present: ``reload(settings)`` (SIGHUP with changed
settings, called on the reload thread: apply them in place, or raise a WiimocapError and keep
the old ones; without it the daemon builds and opens a new instance and closes the old one),
``stats() -> dict`` (figures for the ``daemon_stats`` / ``daemon_stopped`` log lines) and
``wait_for_subscriber(timeout_s, stop) -> bool`` (``run --wait-subscriber``).

Threads: ``send_*``, ``poll`` and ``close`` run on the tick thread, which owns the output from
its first send; ``open`` runs there at start and on the reload thread for an output a SIGHUP
adds or rebuilds (it is handed over between two frames). A live tick has 16 ms for the model
and every output, so a send that could block queues instead (the ZeroMQ output hands its socket
to a thread of its own). ``skeleton`` is the model's
:class:`wiimocapd.skeleton.kinematics.Skeleton` (joint names, parents, offsets in metres, rest
rotations); ``frame.quat`` rows are relative to its rest pose.
"""

from __future__ import annotations

from .base import Output, OutputEnv, OutputFailed, PoseFrame, StatusFrame
from .registry import make_output, output_class, output_kinds, register_output

__all__ = ["Output", "OutputEnv", "OutputFailed", "PoseFrame", "StatusFrame", "make_output",
           "output_class", "output_kinds", "register_output"]
