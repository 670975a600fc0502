"""Processing stages: what happens to a 60 Hz frame between the snapshot buffer and the model.

The tick (live) and the offline commands (``eval``, ``export``, ``capture --replay``) run the same
ordered list, built by :func:`build_stages` from the configuration, so a recording gives the poses
live capture gave. The first stage is always :class:`~wiimocapd.stages.select.SensorSelection`
(the sensors in the model's order, and which of them the model may use this frame); the stages
registered with :func:`register_stage` follow it in their ``order``.

Writing a stage (one module in this package, e.g. ``stages/calibration.py``)::

    from wiimocapd.stages import StageContext, register_stage

    @register_stage("calibration", order=10)
    class MountingCalibration:
        def __init__(self, config: Config, context: StageContext) -> None: ...
        def process(self, frame: SensorFrame) -> SensorFrame: ...   # return a new frame
        def reload(self, config: Config) -> None: ...                # SIGHUP

Every module of this package is imported when the list is built, so that module is the whole
change. The contract:

* ``process`` gets frames whose sensors are in ``context.sensor_names`` order (the model's) with
  ``frame.available`` set; it returns a frame of the same shape (``dataclasses.replace``), never
  mutating the one it was given (the daemon still publishes the captured values). It runs on the
  tick thread, once per frame: no I/O, no blocking. An exception holds the last pose for that
  frame (flagged ``no_model``) and is logged; the stream goes on.
* ``reload`` runs on the tick thread between two frames after a SIGHUP, with the new validated
  configuration; keep it short (read at most a small file). If it raises, the stage keeps its
  previous settings and the reload is reported as failed for that stage only.
* A stage is built once per start (and again only if a reload brings a model that reads the
  sensors in another order), so it may keep state across frames and reloads.
* Optional methods, used when present: ``flags()`` (pose flags for the frame just processed,
  e.g. ``calibrating``), ``status()`` (a mapping: its part of the ``status`` topic, about
  1 Hz, handed to the outputs as ``StatusFrame.stages[kind]``), ``close()`` (the daemon stops,
  or a reload replaces the chain).
* ``context.controllers()`` gives each slot's remote by address (live links, a recording's
  devices); ``context.live`` is False for replays and the offline commands, which must not
  write what the live daemon keeps.
"""

from __future__ import annotations

from .base import (
    ControllerInfo,
    Stage,
    StageChain,
    StageContext,
    build_stages,
    link_controllers,
    model_inputs,
    offline_stages,
    recording_controllers,
    register_stage,
    stage_kinds,
)

__all__ = ["ControllerInfo", "Stage", "StageChain", "StageContext", "build_stages",
           "link_controllers", "model_inputs", "offline_stages", "recording_controllers",
           "register_stage", "stage_kinds"]
