"""Calibrations kept per controller address: one human-readable TOML file each.

``<dir>/00-1F-32-AA-BB-CC.toml`` holds the rotation of the remote and of its Nunchuk (the key is
the device half, so the calibration follows the controller into whatever slot it connects to),
the sensor it was calibrated as, when, and its quality figures. Files are read with a size bound
and checked key by key; a bad file is reported (file and key) and ignored, never fatal.
"""

from __future__ import annotations

import json
import os
import re
import tomllib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import structlog
from numpy.typing import NDArray

from ..errors import ConfigError

log = structlog.get_logger("wiimocapd.mounting")

MAX_FILE_BYTES = 64 * 1024
DEVICE_HALVES = ("remote", "nunchuk")
_ADDRESS_RE = re.compile(r"[0-9A-F]{2}(:[0-9A-F]{2}){5}")


@dataclass(frozen=True)
class StoredMounting:
    """One sensor of a controller: its rotation (reading -> nominal frame) and provenance."""

    sensor: str
    rotation: NDArray[np.float64]
    quality: dict[str, float]


@dataclass(frozen=True)
class ControllerCalibration:
    """Both halves of one controller (either may be absent)."""

    address: str
    created: str
    halves: dict[str, StoredMounting]


def file_name(address: str) -> str:
    """``00:1F:32:AA:BB:CC`` -> ``00-1F-32-AA-BB-CC.toml``."""
    return address.upper().replace(":", "-") + ".toml"


def _rotation(value: Any, where: str) -> NDArray[np.float64]:
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a 3x3 array of numbers") from None
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ConfigError(f"{where}: expected a 3x3 array of numbers")
    if np.abs(m @ m.T - np.eye(3)).max() > 1e-3 or np.linalg.det(m) < 0.99:
        raise ConfigError(f"{where}: not a rotation matrix")
    u, _, vt = np.linalg.svd(m)  # re-orthonormalise the printed digits
    return np.asarray(u @ vt)


def parse_calibration(data: dict[str, Any], source: str) -> ControllerCalibration:
    """Validate one parsed file; ConfigError names the file and key."""
    address = data.get("address")
    if not isinstance(address, str) or not _ADDRESS_RE.fullmatch(address.upper()):
        raise ConfigError(f"{source}: address: expected a Bluetooth address, got {address!r}")
    created = data.get("created", "")
    if not isinstance(created, str):
        raise ConfigError(f"{source}: created: expected a string")
    unknown = set(data) - {"address", "created", *DEVICE_HALVES}
    if unknown:
        raise ConfigError(f"{source}: {min(unknown)}: unknown key")
    halves = {}
    for half in DEVICE_HALVES:
        if half not in data:
            continue
        table = data[half]
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {half}: expected a table")
        sensor = table.get("sensor")
        if not isinstance(sensor, str) or not sensor:
            raise ConfigError(f"{source}: {half}.sensor: expected a sensor name")
        quality = table.get("quality", {})
        if not isinstance(quality, dict) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in quality.values()):
            raise ConfigError(f"{source}: {half}.quality: expected a table of numbers")
        halves[half] = StoredMounting(sensor, _rotation(table.get("rotation"),
                                                        f"{source}: {half}.rotation"),
                                      {str(k): float(v) for k, v in quality.items()})
    return ControllerCalibration(address.upper(), created, halves)


def _str(x: str) -> str:
    return json.dumps(x, ensure_ascii=True)  # a JSON string is a TOML basic string


def dumps(cal: ControllerCalibration) -> str:
    """The TOML text of one controller's calibration (one matrix row per line; written here
    rather than by a TOML writer so it stays this readable; read back with tomllib)."""
    lines = ["# wiimocapd mounting calibration (wiimocapd calibrate, or hold A+B for 2 s).",
             "# rotation: device reading -> the strap's nominal frame on its bone (rows);",
             "# delete this file to go back to uncalibrated.",
             f"address = {_str(cal.address)}", f"created = {_str(cal.created)}"]
    for half, m in cal.halves.items():
        rows = ",\n".join("    [" + ", ".join(f"{float(v):+.7f}" for v in row) + "]"
                          for row in m.rotation)
        lines += ["", f"[{half}]", f"sensor = {_str(m.sensor)}", f"rotation = [\n{rows},\n]",
                  "", f"[{half}.quality]"]
        lines += [f"{k} = {float(v):g}" for k, v in m.quality.items() if k.isidentifier()]
    return "\n".join(lines) + "\n"


class CalibrationStore:
    """The folder of calibration files (``<state dir>/calibration``)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)

    def load_all(self) -> dict[str, ControllerCalibration]:
        """Every valid file, by address; bad files are logged and skipped."""
        out: dict[str, ControllerCalibration] = {}
        if not self.folder.is_dir():
            return out
        for path in sorted(self.folder.glob("*.toml")):
            try:
                cal = self.load(path)
            except ConfigError as err:
                log.warning("calibration_file_ignored", error=str(err))
                continue
            out[cal.address] = cal
        return out

    @staticmethod
    def load(path: Path) -> ControllerCalibration:
        try:
            with open(path, "rb") as f:
                raw = f.read(MAX_FILE_BYTES + 1)
        except OSError as err:
            raise ConfigError(f"{path}: cannot read: {err}") from err
        if len(raw) > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_FILE_BYTES} bytes")
        try:
            data = tomllib.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
            raise ConfigError(f"{path}: not valid TOML: {err}") from err
        return parse_calibration(data, str(path))

    def save(self, cal: ControllerCalibration) -> Path:
        """Write atomically (temp file + rename), owner read/write only."""
        self.folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        path = self.folder / file_name(cal.address)
        tmp = path.with_suffix(".toml.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(dumps(cal))
        os.replace(tmp, path)
        return path


def now_iso() -> str:
    return datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
