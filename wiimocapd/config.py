"""Daemon configuration: TOML file -> frozen dataclasses, CLI flags on top, all errors at once.

``load_config(path, overrides)`` reads ``/etc/wiimocapd/wiimocapd.toml`` (or ``--config``),
applies flag overrides given as dotted keys (``{"publish.endpoints": [...]}``, as python-can's
``load_config`` puts args over files), validates everything once and reports every bad key in a
single :class:`ConfigError`. Pieces are then passed down (``SlotConfig`` to a reader, an
output's settings to that output); nothing reads a config global.

``[publish]`` and every ``[[output]]`` table are validated by their output's own module, found
by kind through :mod:`wiimocapd.outputs.registry` (``[publish]`` is the ``zmq`` output), so this
module imports no output.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from wiimocapd.errors import ConfigError
from wiimocapd.layout import DEFAULT_LAYOUT, SensorLayout, slot_layout
from wiimocapd.outputs.registry import parse_settings

DEFAULT_PATH: Final = "/etc/wiimocapd/wiimocapd.toml"
DEFAULT_MODEL_PATH: Final = "/var/lib/wiimocapd/model.npz"
#: A config file is a few kB; anything much larger is not one (read no further).
MAX_CONFIG_BYTES: Final = 1 << 20
#: Tables nested deeper than this are refused before tomllib recurses into them (a TOML
#: config needs 3: ``[[controllers.slot]]``).
MAX_NESTING: Final = 32
#: ``[[output]]`` tables a config may hold (each is a socket and a few threads at most).
MAX_OUTPUTS: Final = 16

LOG_LEVELS: Final = ("debug", "info", "warning", "error", "critical")
_BDADDR_RE: Final = re.compile(r"[0-9A-Fa-f]{2}(:[0-9A-Fa-f]{2}){5}")


@dataclass(frozen=True)
class SlotConfig:
    """One Wii Remote slot: which remote (by Bluetooth address) and where its two sensors sit."""

    slot: int
    remote: str
    nunchuk: str
    address: str | None = None
    """Upper-case ``00:1F:32:AA:BB:CC``; None takes the next unassigned remote that connects."""


DEFAULT_SLOTS: Final = tuple(
    SlotConfig(slot, *(DEFAULT_LAYOUT.sensors[i].name for i in DEFAULT_LAYOUT.slot_sensors(slot)
                       if i is not None))
    for slot in DEFAULT_LAYOUT.slots()
)


@dataclass(frozen=True)
class ControllersConfig:
    """The four slots, always all present and sorted by slot number."""

    slots: tuple[SlotConfig, ...] = DEFAULT_SLOTS

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """The 8 sensor names in wire order: slot 0 remote, slot 0 nunchuk, slot 1 remote, ..."""
        return tuple(name for s in self.slots for name in (s.remote, s.nunchuk))

    @property
    def layout(self) -> SensorLayout:
        """The configured frame: each slot's sensors on the segments named, in wire order."""
        return slot_layout(self.sensor_names)


@dataclass(frozen=True)
class ModelConfig:
    """Where the trained motion model lives; the daemon falls back to the bundled one."""

    path: str = DEFAULT_MODEL_PATH
    """Left at its default, a missing file means the bundled model; any other path must exist."""
    fallback_to_bundled: bool = True


@dataclass(frozen=True)
class OutputConfig:
    """One output: its kind, its settings (the frozen dataclass its module's
    ``parse_settings`` made) and the key it was configured at (``publish``, ``output[0]``)."""

    kind: str
    settings: Any
    key: str


def _default_publish() -> Any:
    """The ``zmq`` output's settings of an empty ``[publish]``: loopback, port 5556."""
    return parse_settings("zmq", {}, lambda key, message: None, "publish")


@dataclass(frozen=True)
class SmoothingConfig:
    """The live pose stream's causal filter, on the pose vector before it is published.

    ``filter``: ``"model"`` (the model's own: a Butterworth at its ``causal_cutoff_hz``, the one
    its figures were measured with), ``"butterworth"`` (the same filter at ``cutoff_hz``, which
    is used by this filter only),
    ``"one_euro"`` (Casiez 2012: ``min_cutoff_hz`` at rest, rising by ``beta`` Hz per unit/s of
    pose-vector speed, derivative low-passed at ``d_cutoff_hz``; less lag on fast motion,
    more smoothing at rest) or ``"none"``.
    """

    filter: str = "model"
    cutoff_hz: float = 5.0
    min_cutoff_hz: float = 1.0
    beta: float = 0.1
    d_cutoff_hz: float = 1.0


@dataclass(frozen=True)
class CaptureConfig:
    """Tick rate and link watchdog timings."""

    rate_hz: float = 60.0
    stale_after_ms: float = 200.0
    reconnect_after_s: float = 2.0
    scan_interval_s: float = 1.0


@dataclass(frozen=True)
class MountingConfig:
    """Mounting calibration: where calibrations are kept ("" = ``$STATE_DIRECTORY/calibration``,
    else ``/var/lib/wiimocapd/calibration`` or ``~/.local/state/wiimocapd/calibration``) and
    whether an uncalibrated remote blinks its slot LED after it connects (the first-start
    prompt)."""

    enabled: bool = True
    """False: no calibration is applied or started (frames pass as captured)."""
    dir: str = ""
    prompt: bool = True
    prepare_s: float = 3.0
    """Seconds to get into each pose (LEDs blinking)."""
    hold_s: float = 2.0
    """Seconds each pose is held still (LEDs steady)."""


@dataclass(frozen=True)
class ControlConfig:
    """The local control socket (``wiimocapd calibrate``): a unix socket, mode 0600, peers of
    the daemon's own user only. "" = ``$RUNTIME_DIRECTORY/control.sock``, else
    ``/run/wiimocapd/control.sock`` or ``$XDG_RUNTIME_DIR/wiimocapd/control.sock``."""

    socket: str = ""
    enabled: bool = True


@dataclass(frozen=True)
class LoggingConfig:
    """structlog level and renderer; ``json=None`` means JSON when stderr is not a tty."""

    level: str = "info"
    json: bool | None = None


@dataclass(frozen=True)
class BodyConfig:
    """The wearer: ``height_m`` scales the positions the VMC and VRChat outputs compute."""

    height_m: float = 1.70


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    controllers: ControllersConfig = field(default_factory=ControllersConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    publish: Any = field(default_factory=_default_publish)
    """``[publish]``: the ZeroMQ stream's settings (:class:`wiimocapd.outputs.zmq.ZmqSettings`),
    always served."""
    output: tuple[OutputConfig, ...] = ()
    """``[[output]]``: the other outputs, in file order."""
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    mounting: MountingConfig = field(default_factory=MountingConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    source: str | None = None
    """The file it was read from, None for built-in defaults."""

    def output_configs(self) -> tuple[OutputConfig, ...]:
        """Every output the daemon feeds: the ``[publish]`` stream first, then ``[[output]]``."""
        return (OutputConfig("zmq", self.publish, "publish"), *self.output)


# ---------------------------------------------------------------------------- value checkers
# each returns (value, problem); problem "" means fine


Check = Callable[[Any], tuple[Any, str]]


def _num(lo: float, hi: float, *, lo_open: bool = False) -> Check:
    """An int or float (not bool) in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""

    def check(x: Any) -> tuple[Any, str]:
        if isinstance(x, bool) or not isinstance(x, int | float):
            return x, f"expected a number, got {x!r}"
        if not math.isfinite(x) or x < lo or (lo_open and x == lo) or x > hi:
            return x, f"expected {'>' if lo_open else '>='} {lo} and <= {hi}, got {x!r}"
        return float(x), ""

    return check


def _int(lo: int, hi: int) -> Check:
    """An int (not bool) in ``[lo, hi]``."""

    def check(x: Any) -> tuple[Any, str]:
        if isinstance(x, bool) or not isinstance(x, int):
            return x, f"expected an integer, got {x!r}"
        if not lo <= x <= hi:
            return x, f"expected {lo}..{hi}, got {x!r}"
        return x, ""

    return check


def _bool(x: Any) -> tuple[Any, str]:
    """A TOML boolean."""
    return (x, "") if isinstance(x, bool) else (x, f"expected true or false, got {x!r}")


def _path(x: Any) -> tuple[Any, str]:
    """A non-empty path string."""
    return (x, "") if isinstance(x, str) and x else (x, f"expected a file path, got {x!r}")


def _opt_path(x: Any) -> tuple[Any, str]:
    """A path string; "" or a missing key means none."""
    if x is None or x == "":
        return None, ""
    return _path(x)


def _opt_dir(x: Any) -> tuple[Any, str]:
    """A path string, "" meaning the default."""
    return (x, "") if isinstance(x, str) else (x, f"expected a path string, got {x!r}")


def _segment(x: Any) -> tuple[Any, str]:
    """A segment of the sensor layout (``DEFAULT_LAYOUT``)."""
    if x in DEFAULT_LAYOUT.names:
        return x, ""
    return x, f"not a body segment: {x!r} (expected one of {', '.join(DEFAULT_LAYOUT.names)})"


def _address(x: Any) -> tuple[Any, str]:
    """A Bluetooth address, normalised to upper case; "" means any remote."""
    if x is None or x == "":
        return None, ""
    if isinstance(x, str) and _BDADDR_RE.fullmatch(x):
        return x.upper(), ""
    return x, f"not a Bluetooth address: {x!r} (expected e.g. '00:1F:32:AA:BB:CC')"


def _level(x: Any) -> tuple[Any, str]:
    """A log level name, case-insensitive."""
    if isinstance(x, str) and x.lower() in LOG_LEVELS:
        return x.lower(), ""
    return x, f"expected one of {', '.join(LOG_LEVELS)}, got {x!r}"


def _choice(*options: str) -> Check:
    """One of ``options`` (strings)."""

    def check(x: Any) -> tuple[Any, str]:
        if isinstance(x, str) and x in options:
            return x, ""
        return x, f"expected one of {', '.join(repr(o) for o in options)}, got {x!r}"

    return check


def _json_mode(x: Any) -> tuple[Any, str]:
    """``"auto"`` (None), true or false."""
    if x == "auto" or x is None:
        return None, ""
    if isinstance(x, bool):
        return x, ""
    return x, f"expected \"auto\", true or false, got {x!r}"


#: The checkers, for the tables other modules validate (an output's settings).
check_number, check_int, check_bool, check_path, check_optional_path, check_choice = (
    _num, _int, _bool, _path, _opt_path, _choice)


def unknown_keys(given: Mapping[str, Any], known: Sequence[str],
                 problem: Callable[[str, str], None]) -> None:
    """Report each key of ``given`` not in ``known`` through ``problem``, with a did-you-mean."""
    for key in given:
        if key not in known:
            close = difflib.get_close_matches(str(key), list(known), n=1)
            problem(str(key), f"unknown key (did you mean {close[0]!r}?)" if close
                    else "unknown key")


_SECTIONS: Final[dict[str, tuple[type, dict[str, Check]]]] = {
    "model": (ModelConfig, {"path": _path, "fallback_to_bundled": _bool}),
    "smoothing": (SmoothingConfig, {
        "filter": _choice("model", "butterworth", "one_euro", "none"),
        "cutoff_hz": _num(0.0, 500.0, lo_open=True),  # and below capture.rate_hz / 2
        "min_cutoff_hz": _num(0.0, 1000.0, lo_open=True),
        "beta": _num(0.0, 1000.0),
        "d_cutoff_hz": _num(0.0, 1000.0, lo_open=True),
    }),
    "capture": (CaptureConfig, {
        "rate_hz": _num(1.0, 1000.0),
        "stale_after_ms": _num(0.0, 60_000.0, lo_open=True),
        # a remote is lost after this long without a report: below 0.5 s a bring-up (its
        # calibration reads) or a short radio fade already counts as lost
        "reconnect_after_s": _num(0.5, 3600.0),
        "scan_interval_s": _num(0.05, 3600.0),
    }),
    "logging": (LoggingConfig, {"level": _level, "json": _json_mode}),
    "body": (BodyConfig, {"height_m": _num(0.5, 2.5)}),
    "mounting": (MountingConfig, {"enabled": _bool, "dir": _opt_dir, "prompt": _bool,
                                  "prepare_s": _num(0.5, 30.0), "hold_s": _num(0.5, 10.0)}),
    "control": (ControlConfig, {"socket": _opt_dir, "enabled": _bool}),
}  # fmt: skip


# --------------------------------------------------------------------------------- validation


class _Problems:
    """Collects ``key.path: message`` lines so every mistake is reported in one go."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def add(self, key: str, message: str) -> None:
        """Record one problem at ``key``."""
        self.lines.append(f"{key}: {message}")

    def unknown(self, prefix: str, given: Mapping[str, Any], known: list[str]) -> None:
        """Report keys not in ``known``, with a did-you-mean hint."""
        unknown_keys(given, known, lambda key, message: self.add(f"{prefix}{key}", message))

    def at(self, prefix: str) -> Callable[[str, str], None]:
        """``problem(key, message)`` for keys inside the table at ``prefix``."""
        return lambda key, message: self.add(f"{prefix}.{key}", message)


def _table(p: _Problems, key: str, value: Any) -> Mapping[str, Any]:
    """A TOML table, or {} plus a problem."""
    if isinstance(value, Mapping):
        return value
    p.add(key, f"expected a table, got {value!r}")
    return {}


def _section(p: _Problems, name: str, raw: Mapping[str, Any]) -> Any:
    """Build one flat section dataclass from its table."""
    cls, checks = _SECTIONS[name]
    p.unknown(f"{name}.", raw, list(checks))
    kwargs = {}
    for key, check in checks.items():
        if key in raw:
            value, problem = check(raw[key])
            if problem:
                p.add(f"{name}.{key}", problem)
            else:
                kwargs[key] = value
    return cls(**kwargs)


def _outputs(p: _Problems, raw: Any) -> tuple[OutputConfig, ...]:
    """``[[output]]`` tables: each names its ``kind``, whose module checks the other keys."""
    if not isinstance(raw, list):
        p.add("output", "expected an array of tables ([[output]])")
        return ()
    if len(raw) > MAX_OUTPUTS:
        p.add("output", f"expected at most {MAX_OUTPUTS} [[output]] tables, got {len(raw)}")
        return ()
    outputs = []
    for i, entry in enumerate(raw):
        key = f"output[{i}]"
        entry = _table(p, key, entry)
        if "kind" not in entry:
            p.add(f"{key}.kind", "missing (the output to build, e.g. \"zmq\")")
            continue
        kind = entry["kind"]
        table = {k: v for k, v in entry.items() if k != "kind"}
        try:
            settings = parse_settings(kind, table, p.at(key), key)
        except ConfigError as err:
            p.add(f"{key}.kind", str(err))
            continue
        outputs.append(OutputConfig(kind, settings, key))
    return tuple(outputs)


def _controllers(p: _Problems, raw: Mapping[str, Any]) -> ControllersConfig:
    """Merge ``[[controllers.slot]]`` entries into the default layout, slot by slot."""
    p.unknown("controllers.", raw, ["slot"])
    entries = raw.get("slot", [])
    if not isinstance(entries, list):
        p.add("controllers.slot", "expected an array of tables ([[controllers.slot]])")
        entries = []
    slots = {s.slot: s for s in DEFAULT_SLOTS}
    seen: set[int] = set()
    for i, entry in enumerate(entries):
        key = f"controllers.slot[{i}]"
        entry = _table(p, key, entry)
        p.unknown(f"{key}.", entry, ["slot", "address", "remote", "nunchuk"])
        if "slot" not in entry:
            p.add(f"{key}.slot", "missing (0..3)")
            continue
        n, problem = _int(0, 3)(entry["slot"])
        if problem:
            p.add(f"{key}.slot", problem)
            continue
        if n in seen:
            p.add(f"{key}.slot", f"slot {n} is configured twice")
        seen.add(n)
        values: dict[str, Any] = {}
        for name, check in (("address", _address), ("remote", _segment), ("nunchuk", _segment)):
            if name in entry:
                value, problem = check(entry[name])
                if problem:
                    p.add(f"{key}.{name}", problem)
                else:
                    values[name] = value
        base = slots[n]
        slots[n] = SlotConfig(
            slot=n,
            remote=values.get("remote", base.remote),
            nunchuk=values.get("nunchuk", base.nunchuk),
            address=values.get("address", base.address),
        )
    result = ControllersConfig(tuple(slots[n] for n in sorted(slots)))
    names = result.sensor_names
    for name in sorted({s for s in names if names.count(s) > 1}):
        p.add("controllers.slot", f"segment {name!r} is assigned to more than one sensor")
    addresses = [s.address for s in result.slots if s.address]
    for addr in sorted({a for a in addresses if addresses.count(a) > 1}):
        p.add("controllers.slot", f"address {addr} is assigned to more than one slot")
    return result


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    """Set dotted keys (``"capture.rate_hz"``) in the raw TOML dict; None values are skipped.
    ``"output"`` is a list of ``[[output]]`` tables added after the file's (a ``--vmc`` flag
    adds an output; it does not take the configured ones away)."""
    for dotted, value in overrides.items():
        if value is None:  # an argparse flag that was not given
            continue
        if dotted == "output":
            have = data.get("output", [])
            data["output"] = [*(have if isinstance(have, list) else [have]), *value]
            continue
        *tables, leaf = dotted.split(".")
        node = data
        for t in tables:
            child = node.setdefault(t, {})
            if not isinstance(child, dict):
                child = node[t] = {}
            node = child
        node[leaf] = value


def parse_config(
    data: Mapping[str, Any], overrides: Mapping[str, Any] | None = None, source: str | None = None
) -> Config:
    """Validate an already-parsed TOML document (plus overrides) into a Config."""
    try:
        raw: dict[str, Any] = copy.deepcopy(dict(data))
    except RecursionError:
        raise ConfigError(f"{source or 'configuration'}: nested too deeply, not a wiimocapd "
                          f"config") from None
    _apply_overrides(raw, overrides or {})
    p = _Problems()
    names = ["controllers", "publish", *_SECTIONS]
    p.unknown("", raw, [*names, "output"])
    tables = {name: _table(p, name, raw.get(name, {})) for name in names}
    config = Config(
        controllers=_controllers(p, tables["controllers"]),
        publish=parse_settings("zmq", tables["publish"], p.at("publish"), "publish"),
        output=_outputs(p, raw.get("output", [])),
        source=source,
        **{name: _section(p, name, tables[name]) for name in _SECTIONS},
    )
    sm, rate = config.smoothing, config.capture.rate_hz
    checked = not any(ln.startswith(("smoothing.", "capture.rate_hz")) for ln in p.lines)
    if checked and sm.filter == "butterworth" and not sm.cutoff_hz < rate / 2:
        p.add("smoothing.cutoff_hz", f"expected below capture.rate_hz / 2 = {rate / 2:g} Hz "
              f"(Nyquist), got {sm.cutoff_hz:g}")
    cap = config.capture
    if not any(ln.startswith("capture.") for ln in p.lines) and \
            not cap.reconnect_after_s > cap.stale_after_ms / 1000.0:
        p.add("capture.reconnect_after_s", f"expected more than capture.stale_after_ms "
              f"({cap.stale_after_ms:g} ms): a link goes stale before it is lost, "
              f"got {cap.reconnect_after_s:g} s")
    if p.lines:
        where = source or "configuration"
        raise ConfigError(f"{where}: {len(p.lines)} problem(s):\n  " + "\n  ".join(p.lines))
    return config


def load_config(path: str | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Read the TOML file at ``path`` (default :data:`DEFAULT_PATH`) and apply ``overrides``.

    A missing default file means built-in defaults; a missing file the user named is an error.
    """
    file = Path(path if path is not None else DEFAULT_PATH)
    try:
        with open(file, "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
        text = raw.decode("utf-8")
    except FileNotFoundError:
        if path is not None:
            raise ConfigError(f"{file}: config file not found") from None
        return parse_config({}, overrides, source=None)
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{file}: cannot read config: {err}") from err
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{file}: larger than {MAX_CONFIG_BYTES >> 10} KiB, not a wiimocapd "
                          f"config")
    depth, line = _nesting(text)
    if depth > MAX_NESTING:
        raise ConfigError(f"{file}:{line}: arrays or tables nested more than {MAX_NESTING} "
                          f"deep, not a wiimocapd config")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{file}: not valid TOML: {err}") from err
    except RecursionError:  # pragma: no cover - _nesting refuses such files first
        raise ConfigError(f"{file}: nested too deeply, not a wiimocapd config") from None
    return parse_config(data, overrides, source=str(file))


def _nesting(text: str) -> tuple[int, int]:
    """The deepest nesting of a TOML text (``[``, ``{`` and the dots of a dotted key) and the
    line it is on, strings and comments skipped; an upper bound (a ``[[table]]`` header counts
    2) found without recursion."""
    depth = deepest = dots = 0
    line = deepest_line = 1
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            dots = 0
        elif c == "." and not (i and text[i - 1].isdigit()):  # a dotted key nests as deep
            dots += 1
            if depth + dots > deepest:
                deepest, deepest_line = depth + dots, line
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "\"'":
            quote = text[i:i + 3] if text[i:i + 3] in ('"""', "'''") else c
            j = i + len(quote)
            while j < n and not text.startswith(quote, j):
                if text[j] == "\n":
                    if len(quote) == 1:
                        break  # an unterminated one-line string: tomllib will say so
                    line += 1
                j += 2 if text[j] == "\\" and c == '"' else 1
            i = j + (len(quote) if text.startswith(quote, j) else 0)
            continue
        elif c in "[{":
            depth += 1
            if depth > deepest:
                deepest, deepest_line = depth, line
        elif c in "]}":
            depth = max(0, depth - 1)
        i += 1
    return deepest, deepest_line
