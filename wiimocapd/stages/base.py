"""The :class:`Stage` protocol, the stage registry and the ordered chain the tick runs."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import structlog
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..capture.snapshot import SensorFrame
    from ..config import Config
    from ..layout import SensorLayout
    from ..transports.recording import Recording


@dataclass(frozen=True)
class ControllerInfo:
    """One controller slot as the capture knows it now."""

    slot: int
    address: str | None
    """Bluetooth address, upper case (``00:1F:32:AA:BB:CC``); None until a remote connected."""
    connected: bool


def _no_controllers() -> tuple[ControllerInfo, ...]:
    return ()


@dataclass(frozen=True)
class StageContext:
    """What a stage is built for (fixed for its life).

    ``capture_names`` is the sensor order of the frames the capture hands the chain (the
    configured slots, or a recording's layout offline); ``sensor_names`` the order of the frames
    a stage after :class:`~wiimocapd.stages.select.SensorSelection` sees (the model's), with
    ``slots[i]`` the controller slot sensor ``i`` comes from. ``controllers()`` says which
    remote is in which slot right now (live: the links; a replay: the recording's devices).
    ``live`` is True for controllers (real or simulated) on the real clock, False for replays
    and the offline commands (which must not change what the live daemon keeps).
    """

    capture_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    slots: tuple[int, ...]
    rate_hz: float = 60.0
    live: bool = False
    controllers: Callable[[], Sequence[ControllerInfo]] = _no_controllers


@runtime_checkable
class Stage(Protocol):
    """One step between the snapshot buffer and the model (see the package docstring)."""

    def process(self, frame: SensorFrame) -> SensorFrame:
        """The frame this stage makes of ``frame`` (a new one; ``frame`` is left as it is)."""
        ...

    def reload(self, config: Config) -> None:
        """Take the settings of a reloaded configuration (tick thread, between two frames)."""
        ...


log = structlog.get_logger("wiimocapd.stages")
#: A stage's failing ``flags`` or ``status`` is logged the first time and then every this many.
LOG_EVERY = 600

StageFactory = Callable[["Config", StageContext], Stage]
_REGISTRY: dict[str, tuple[int, StageFactory]] = {}
#: Modules of this package that are not stages.
_NOT_STAGES = frozenset({"base", "select"})


def register_stage(kind: str, *, order: int) -> Callable[[StageFactory], StageFactory]:
    """Class decorator: build ``kind`` into every chain, after the selection, by ``order``."""

    def register(factory: StageFactory) -> StageFactory:
        if kind in _REGISTRY and _REGISTRY[kind][1] is not factory:
            raise ValueError(f"stage kind {kind!r} is registered twice")
        _REGISTRY[kind] = (order, factory)
        return factory

    return register


def _discover() -> None:
    """Import every stage module of this package (each registers itself)."""
    from .. import stages

    for info in pkgutil.iter_modules(stages.__path__):
        if info.name not in _NOT_STAGES and not info.name.startswith("_"):
            importlib.import_module(f"{stages.__name__}.{info.name}")


def stage_kinds() -> list[str]:
    """The registered stage kinds after the selection, in the order the chain runs them."""
    _discover()
    return [k for k, _ in sorted(_REGISTRY.items(), key=lambda kv: (kv[1][0], kv[0]))]


class StageChain:
    """The ordered stages of one pipeline, run one after the other on every frame."""

    def __init__(self, stages: Sequence[Stage], context: StageContext,
                 kinds: Sequence[str] | None = None) -> None:
        self.stages = list(stages)
        self.context = context
        self.kinds = list(kinds) if kinds is not None else [type(s).__name__ for s in stages]
        self.errors = 0
        """Calls of ``flags`` / ``status`` that raised (each is skipped for that tick)."""

    def process(self, frame: SensorFrame) -> SensorFrame:
        """``frame`` through every stage; it comes out in ``context.sensor_names`` order."""
        for stage in self.stages:
            frame = stage.process(frame)
        return frame

    def reload(self, config: Config) -> list[tuple[str, Exception]]:
        """Hand a reloaded ``config`` to every stage; the (kind, error) of those that refused
        it (they keep their previous settings)."""
        failed: list[tuple[str, Exception]] = []
        for kind, stage in zip(self.kinds, self.stages, strict=True):
            try:
                stage.reload(config)
            except Exception as err:  # one stage's bad settings must not end the daemon
                failed.append((kind, err))
        return failed

    def flags(self) -> list[str]:
        """The flags the stages raise for the frame just processed (in stage order)."""
        out: list[str] = []
        for kind, stage in zip(self.kinds, self.stages, strict=True):
            flags = self._optional(kind, stage, "flags")
            out.extend(str(f) for f in flags or () if f not in out)
        return out

    def status(self) -> dict[str, Any]:
        """``{kind: status}`` of the stages that report one (a mapping each)."""
        out: dict[str, Any] = {}
        for kind, stage in zip(self.kinds, self.stages, strict=True):
            value = self._optional(kind, stage, "status")
            if isinstance(value, Mapping):
                out[kind] = dict(value)
        return out

    def indications(self) -> dict[int, tuple[int | None, bool]]:
        """``{slot: (LED mask or None, rumble)}`` the stages want the remotes to show (later
        stages win a slot)."""
        out: dict[int, tuple[int | None, bool]] = {}
        for kind, stage in zip(self.kinds, self.stages, strict=True):
            shown = self._optional(kind, stage, "indications")
            if isinstance(shown, Mapping):
                out.update(shown)
        return out

    def _optional(self, kind: str, stage: Stage, name: str) -> Any:
        """``stage.name()`` if the stage has it; None (logged) if it raised: a stage's report
        must not end the stream."""
        method = getattr(stage, name, None)
        if method is None:
            return None
        try:
            return method()
        except Exception as err:
            self.errors += 1
            if self.errors == 1 or self.errors % LOG_EVERY == 0:
                log.exception("stage_error", stage=kind, call=name, errors=self.errors,
                              error=f"{type(err).__name__}: {err}")
            return None

    def close(self) -> None:
        """Close the stages that hold something (errors are the caller's to log)."""
        errors = []
        for stage in self.stages:
            close = getattr(stage, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as err:  # the others still close
                    errors.append(err)
        if errors:
            raise errors[0]

    def unavailable(self, frame: SensorFrame) -> set[str]:
        """Names of the sensors the model may not use in ``frame`` (a processed frame)."""
        available = frame.available
        if available is None:
            return set()
        return {n for n, ok in zip(self.context.sensor_names, available, strict=True) if not ok}


def build_stages(config: Config, capture: Sequence[str] | SensorLayout,
                 model_names: Sequence[str] | None = None, *, live: bool = False,
                 controllers: Callable[[], Sequence[ControllerInfo]] = _no_controllers,
                 ) -> StageChain:
    """The chain for frames in ``capture`` order (sensor names in controller-slot order, or a
    layout giving each sensor's slot) feeding a model that reads ``model_names`` (None: no
    model, e.g. ``capture``; the order stays as captured): the selection first, then every
    registered stage by its ``order``. ``live`` and ``controllers`` go to the stages'
    :class:`StageContext`."""
    from ..layout import SensorLayout, slot_layout
    from .select import SensorSelection

    layout = capture if isinstance(capture, SensorLayout) else slot_layout(capture)
    captured = layout.names
    names = tuple(model_names) if model_names is not None else captured
    selection = SensorSelection(captured, names)
    slot_of = {s.name: s.slot for s in layout.sensors}
    context = StageContext(capture_names=captured, sensor_names=names,
                           slots=tuple(slot_of[n] for n in names),
                           rate_hz=config.capture.rate_hz, live=live, controllers=controllers)
    kinds = stage_kinds()
    stages: list[Stage] = [selection]
    stages.extend(_REGISTRY[kind][1](config, context) for kind in kinds)
    return StageChain(stages, context, ["select", *kinds])


def offline_stages(layout: SensorLayout, recording: Recording | None = None,
                   config: Config | None = None) -> StageChain:
    """The chain ``eval`` and ``export`` run over ``recording`` replayed in a model's own
    sensor layout, with ``config`` (default: the built-in one)."""
    if config is None:
        from ..config import parse_config

        config = parse_config({})
    found = recording_controllers(recording) if recording is not None else ()
    return build_stages(config, layout, layout.names, controllers=lambda: found)


def recording_controllers(recording: Recording) -> tuple[ControllerInfo, ...]:
    """The controllers of a recording: device ``i`` in slot ``i``, by its recorded address."""
    return tuple(ControllerInfo(i, (dev.info.serial or "").upper() or None, True)
                 for i, dev in enumerate(recording.devices))


def link_controllers(links: Sequence[Any]) -> Callable[[], tuple[ControllerInfo, ...]]:
    """``controllers()`` of running capture links (``ControllerLink``; the list is read at each
    call, so links a replay pass replaces are seen)."""

    def controllers() -> tuple[ControllerInfo, ...]:
        return tuple(ControllerInfo(lk.slot, (lk.serial or "").upper() or None,
                                    bool(lk.connected)) for lk in links)

    return controllers


def model_inputs(frames: Sequence[SensorFrame], chain: StageChain
                 ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``frames`` through ``chain``, one by one as live: the model's input ``X`` (n, 3 *
    sensors) and the availability (n, sensors) of a whole recording."""
    staged = [chain.process(f) for f in frames]
    X = np.stack([f.accel_g for f in staged]).reshape(len(staged), -1)
    available = np.stack([f.available for f in staged if f.available is not None])
    if len(available) != len(staged):
        raise ValueError("a stage left a frame's availability undecided")
    return X, available
