"""Every configured output fed the same frames; one that raises does not stop the others."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

from ..errors import WiimocapError
from .base import Output, OutputEnv, OutputFailed, PoseFrame, StatusFrame
from .registry import make_output

if TYPE_CHECKING:
    from ..config import Config, OutputConfig
    from ..skeleton.kinematics import Skeleton

log = structlog.get_logger("wiimocapd.daemon")

#: A failing output is logged on its first error and then every this many (60 Hz: 10 s).
LOG_EVERY = 600


@dataclass
class _Slot:
    """One running output and what it was configured with."""

    config: OutputConfig
    output: Output
    errors: int = 0


@dataclass
class OutputChange:
    """A reload's outputs, built on the reload thread: swapped in by :meth:`OutputSet.apply`."""

    slots: list[_Slot] = field(default_factory=list)
    """The outputs to run from now on, in config order."""
    retire: list[_Slot] = field(default_factory=list)
    """Running outputs not in ``slots`` any more (closed when applied)."""
    built: list[_Slot] = field(default_factory=list)
    """Outputs this reload opened (closed if the reload is dropped)."""
    configs: tuple[OutputConfig, ...] = ()
    """What runs, per entry: the new settings, or the old ones where applying them failed."""


class OutputSet:
    """The daemon's outputs, ``[publish]`` first; called on the tick thread only (except
    :meth:`prepare`, the reload thread's part of a SIGHUP)."""

    def __init__(self, configs: Sequence[OutputConfig], env: OutputEnv) -> None:
        self.env = env
        self._configs = tuple(configs)
        self._slots: list[_Slot] = []
        self._skeleton: Skeleton | None = None
        self._dropped: set[int] = set()
        """Outputs :meth:`poll` closed (a reload prepared meanwhile must not bring them back)."""

    # -- life cycle --------------------------------------------------------------------------
    def open(self) -> None:
        """Build and open every output; the first that cannot open is raised (the others
        already open are closed): at start a bad output is a bad configuration."""
        try:
            for cfg in self._configs:
                self._slots.append(_Slot(cfg, self._open(cfg)))
        except BaseException:
            self.close()
            self._slots = []
            raise

    def _open(self, cfg: OutputConfig) -> Output:
        output = make_output(cfg.kind, cfg.settings, self.env)
        try:
            output.open()
        except BaseException:
            _close_quietly(output)
            raise
        return output

    def close(self) -> None:
        """Close every output (errors are logged); :meth:`stats` still reads them after."""
        for slot in self._slots:
            _close_quietly(slot.output, slot.config.key)

    @property
    def outputs(self) -> list[Output]:
        return [s.output for s in self._slots]

    @property
    def configs(self) -> tuple[OutputConfig, ...]:
        return tuple(s.config for s in self._slots)

    # -- the tick ----------------------------------------------------------------------------
    def poll(self) -> None:
        """Each output's housekeeping; one that reports itself dead is dropped, and when none
        is left OutputFailed is raised (the daemon has nowhere to send to)."""
        dead = []
        for slot in self._slots:
            try:
                slot.output.poll()
            except OutputFailed as err:
                log.error("output_failed", output=slot.config.key, kind=slot.config.kind,
                          error=str(err), effect="closed; the other outputs go on")
                dead.append(slot)
            except Exception as err:
                self._failed(slot, "poll", err)
        if dead:
            for slot in dead:
                self._slots.remove(slot)
                self._dropped.add(id(slot.output))
                _close_quietly(slot.output, slot.config.key)
            if not self._slots:
                raise OutputFailed(f"every output failed (last: {dead[-1].config.key})")

    def send_skeleton(self, skeleton: Skeleton) -> None:
        self._skeleton = skeleton
        self._each("send_skeleton", lambda o: o.send_skeleton(skeleton))

    def send_status(self, status: StatusFrame) -> None:
        self._each("send_status", lambda o: o.send_status(status))

    def send_pose(self, frame: PoseFrame) -> None:
        self._each("send_pose", lambda o: o.send_pose(frame))

    def _each(self, what: str, call: Callable[[Output], None]) -> None:
        for slot in self._slots:
            try:
                call(slot.output)
            except Exception as err:  # one output's trouble is not the others'
                self._failed(slot, what, err)

    def _failed(self, slot: _Slot, what: str, err: Exception) -> None:
        slot.errors += 1
        if slot.errors == 1 or slot.errors % LOG_EVERY == 0:
            log.error("output_error", output=slot.config.key, kind=slot.config.kind, call=what,
                      errors=slot.errors, error=f"{type(err).__name__}: {err}",
                      exc_info=not isinstance(err, WiimocapError))

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event) -> bool:
        """Wait for the first output that can tell (the ZeroMQ stream); True if none can."""
        for output in self.outputs:
            wait = getattr(output, "wait_for_subscriber", None)
            if wait is not None:
                return bool(wait(timeout_s, stop))
        return True

    def stats(self) -> dict[str, Any]:
        """The ``[publish]`` stream's figures at the top level, the others' under ``outputs``."""
        out: dict[str, Any] = {}
        others: dict[str, Any] = {}
        for i, slot in enumerate(self._slots):
            stats = getattr(slot.output, "stats", None)
            figures = dict(stats()) if stats is not None else {}
            if slot.errors:
                figures["errors"] = slot.errors
            if i == 0 and slot.config.key == "publish":
                out.update(figures)
            else:
                others[slot.config.key] = {"kind": slot.config.kind, **figures}
        if others:
            out["outputs"] = others
        return out

    # -- reload ------------------------------------------------------------------------------
    def prepare(self, configs: Sequence[OutputConfig], config: Config | None = None
                ) -> OutputChange:
        """The reload thread's part: apply changed settings in place where the output can
        (``reload``), else open a new instance (its env carrying ``config``, the reloaded
        configuration); an entry that fails keeps what runs (logged)."""
        if config is not None:
            self.env = dataclasses.replace(self.env, config=config)
        change = OutputChange()
        running = {(s.config.key, s.config.kind): s for s in self._slots}
        effective = []
        for cfg in configs:
            slot = running.pop((cfg.key, cfg.kind), None)
            if slot is not None and slot.config.settings == cfg.settings:
                change.slots.append(slot)
                effective.append(slot.config)
                continue
            reload = getattr(slot.output, "reload", None) if slot is not None else None
            try:
                if slot is not None and reload is not None:
                    reload(cfg.settings)
                    slot.config = cfg
                    change.slots.append(slot)
                else:
                    new = _Slot(cfg, self._open(cfg))
                    change.built.append(new)
                    change.slots.append(new)
                    if slot is not None:
                        change.retire.append(slot)
                effective.append(cfg)
            except WiimocapError as err:
                log.error("output_reload_failed", output=cfg.key, kind=cfg.kind, error=str(err),
                          kept="the running settings" if slot is not None else "nothing")
                if slot is not None:
                    change.slots.append(slot)
                    effective.append(slot.config)
        change.retire.extend(running.values())
        change.configs = tuple(effective)
        return change

    def apply(self, change: OutputChange, skeleton: Skeleton | None = None) -> None:
        """Swap in a prepared reload (tick thread, between two frames): retired outputs are
        closed; ``skeleton`` (the reloaded model's) goes to the new outputs, and to every output
        if it is not the one they have."""
        self._slots = [s for s in change.slots if id(s.output) not in self._dropped]
        for slot in change.retire:
            _close_quietly(slot.output, slot.config.key)
        skeleton = skeleton if skeleton is not None else self._skeleton
        if skeleton is None:
            return
        changed = not _same_skeleton(skeleton, self._skeleton)
        self._skeleton = skeleton
        built = {id(s) for s in change.built}
        for slot in self._slots:
            if changed or id(slot) in built:
                try:
                    slot.output.send_skeleton(skeleton)
                except Exception as err:
                    self._failed(slot, "send_skeleton", err)

    @staticmethod
    def discard(change: OutputChange) -> None:
        """Close what a reload that will not be applied opened."""
        for slot in change.built:
            _close_quietly(slot.output, slot.config.key)


def _same_skeleton(a: Skeleton, b: Skeleton | None) -> bool:
    return b is not None and a.names == b.names and a.parents == b.parents and \
        bool(np.array_equal(a.offsets, b.offsets))


def _close_quietly(output: Output, key: str = "") -> None:
    try:
        output.close()
    except Exception:  # closing must not stop the others from closing
        log.exception("output_close_failed", output=key)
