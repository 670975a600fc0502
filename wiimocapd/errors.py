"""The project's exception tree: everything raised on purpose derives from WiimocapError."""

from __future__ import annotations


class WiimocapError(Exception):
    """Base of everything wiimocapd raises on purpose; the CLI prints it as one line."""


class TransportError(WiimocapError):
    """A device went away or a read/write failed (wraps the OSError with ``from err``)."""


class ReportError(WiimocapError, ValueError):
    """Bytes that do not decode as a Wii Remote report; carries the report id when known."""

    def __init__(self, message: str, report_id: int | None = None) -> None:
        super().__init__(message)
        self.report_id = report_id


class ShortReportError(ReportError):
    """A report shorter than its id's payload length."""


class OversizedReportError(ReportError):
    """A report longer than its id's payload length."""


class UnknownReportError(ReportError):
    """A report id the Wii Remote never sends."""


class CalibrationError(ReportError):
    """A calibration block that fails its checksum or sanity checks."""


class RecordingError(WiimocapError, ValueError):
    """A malformed hid-recorder file; the message starts with ``file:line:``."""

    def __init__(self, message: str, path: str = "<recording>", line: int = 0) -> None:
        super().__init__(f"{path}:{line}: {message}")
        self.path, self.line = path, line


class BVHError(WiimocapError, ValueError):
    """A malformed BVH file; the message starts with ``file:line:``."""

    def __init__(self, message: str, path: str = "<bvh>", line: int = 0) -> None:
        super().__init__(f"{path}:{line}: {message}")
        self.path, self.line = path, line


class ModelError(WiimocapError):
    """A model file that is corrupt, of another format version, or does not fit the sensors."""


class NotFittedError(ModelError, AttributeError):
    """predict() called on an estimator before fit()."""


class ConfigError(WiimocapError, ValueError):
    """A bad configuration value; the message names the key."""


class SyncError(WiimocapError):
    """No fist strike could be found to align mocap and sensors."""


class FetchError(WiimocapError):
    """Training motion could not be fetched: the message names the source (or --out) and why."""


class WireError(WiimocapError, ValueError):
    """ZeroMQ frames that do not decode as a wiimocapd message (bad topic, msgpack or schema)."""


class ConvergenceWarning(UserWarning):
    """A fit finished but its result may be poor (e.g. an optimiser stopped early), as sklearn."""


class CapacityWarning(UserWarning):
    """A hyperparameter was lowered because the data cannot support it (gmcluster start order)."""


class EndOfRecording(TransportError):
    """A replayed recording has no more reports: the replay equivalent of the device going away."""
