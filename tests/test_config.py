"""Configuration: TOML files in tmp dirs -> frozen dataclasses; every bad key reported at once."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from wiimocapd import config as cfg
from wiimocapd.config import Config, SlotConfig, load_config, parse_config
from wiimocapd.errors import ConfigError


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "wiimocapd.toml"
    path.write_text(text)
    return str(path)


def test_missing_default_file_gives_defaults(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cfg, "DEFAULT_PATH", str(tmp_path / "absent.toml"))
    c = load_config(None, {})
    assert c == Config()
    assert c.source is None
    assert c.publish.endpoints == ("tcp://127.0.0.1:5556",) and c.publish.allow_remote is False
    assert c.controllers.sensor_names == (
        "forearm_l", "upperarm_l", "forearm_r", "upperarm_r", "shin_l", "thigh_l", "shin_r",
        "thigh_r")
    assert (c.capture.rate_hz, c.capture.stale_after_ms, c.capture.reconnect_after_s,
            c.capture.scan_interval_s) == (60, 200, 2, 1)
    assert (c.logging.level, c.logging.json) == ("info", None)
    assert c.model.path == "/var/lib/wiimocapd/model.npz" and c.model.fallback_to_bundled


def test_explicit_missing_file_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(str(tmp_path / "nope.toml"), {})


def test_full_file_is_read_into_frozen_dataclasses(tmp_path: Path) -> None:
    path = write(tmp_path, """
[[controllers.slot]]
slot = 2
address = "00:1f:32:aa:bb:cc"

[[controllers.slot]]
slot = 3
remote = "thigh_r"
nunchuk = "shin_r"

[model]
path = "/srv/model.npz"

[publish]
endpoints = ["tcp://127.0.0.1:6000", "ipc:///run/wiimocapd/pose.sock", "tcp://0.0.0.0:6001"]
allow_remote = true
curve_secret_key_file = "/etc/wiimocapd/server.key_secret"
curve_client_keys_file = "/etc/wiimocapd/clients.keys"
sndhwm = 20

[smoothing]
filter = "one_euro"
min_cutoff_hz = 0.5
beta = 0.02
d_cutoff_hz = 2

[capture]
rate_hz = 50
stale_after_ms = 150

[logging]
level = "DEBUG"
json = "auto"
""")
    c = load_config(path, {})
    assert c.source == path
    assert c.controllers.slots[2] == SlotConfig(2, "shin_l", "thigh_l", "00:1F:32:AA:BB:CC")
    assert c.controllers.slots[3] == SlotConfig(3, "thigh_r", "shin_r", None)
    assert c.controllers.slots[0] == cfg.DEFAULT_SLOTS[0]
    assert c.publish.endpoints[2] == "tcp://0.0.0.0:6001" and c.publish.sndhwm == 20
    assert c.publish.curve_secret_key_file == "/etc/wiimocapd/server.key_secret"
    assert c.publish.curve_client_keys_file == "/etc/wiimocapd/clients.keys"
    assert c.smoothing == cfg.SmoothingConfig(filter="one_euro", min_cutoff_hz=0.5, beta=0.02,
                                              d_cutoff_hz=2.0)
    assert isinstance(c.smoothing.d_cutoff_hz, float)
    assert c.capture.rate_hz == 50.0 and c.capture.reconnect_after_s == 2.0
    assert c.logging == cfg.LoggingConfig("debug", None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.capture.rate_hz = 1  # type: ignore[misc]


def test_cli_overrides_win_over_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, '[logging]\nlevel = "warning"\n[capture]\nrate_hz = 50\n')
    c = load_config(path, {"logging.level": "debug", "logging.json": True,
                           "publish.endpoints": "tcp://127.0.0.1:7000", "capture.rate_hz": None})
    assert c.logging.level == "debug" and c.logging.json is True
    assert c.publish.endpoints == ("tcp://127.0.0.1:7000",)
    assert c.capture.rate_hz == 50.0  # None = flag not given


def test_remote_endpoint_needs_allow_remote_also_via_override(tmp_path: Path) -> None:
    path = write(tmp_path, '[publish]\nendpoints = ["tcp://0.0.0.0:5556"]\n')
    with pytest.raises(ConfigError, match=r"publish.endpoints\[0\]: .*allow_remote"):
        load_config(path, {})
    assert load_config(path, {"publish.allow_remote": True}).publish.allow_remote


def test_all_errors_are_reported_together_with_key_paths(tmp_path: Path) -> None:
    path = write(tmp_path, """
colour = "red"

[[controllers.slot]]
slot = 0

[[controllers.slot]]
slot = 1
remote = "forearm_l"

[[controllers.slot]]
slot = 2
address = "xyz"

[[controllers.slot]]
slot = 7
nunchuk = "head"

[publish]
endpoint = "tcp://127.0.0.1:1"
sndhwm = 0
allow_remote = "yes"

[capture]
rate_hz = 0
stale_after_ms = "fast"

[logging]
level = "loud"
json = 1
""")
    with pytest.raises(ConfigError) as info:
        load_config(path, {})
    msg = str(info.value)
    for expected in [
        f"{path}: 11 problem(s)",
        "colour: unknown key",
        "controllers.slot[2].address: not a Bluetooth address: 'xyz'",
        "controllers.slot[3].slot: expected 0..3, got 7",
        "controllers.slot: segment 'forearm_l' is assigned to more than one sensor",
        "publish.endpoint: unknown key (did you mean 'endpoints'?)",
        "publish.sndhwm: expected 1..1000000, got 0",
        "publish.allow_remote: expected true or false, got 'yes'",
        "capture.rate_hz: expected >= 1.0",
        "capture.stale_after_ms: expected a number, got 'fast'",
        "logging.level: expected one of debug, info, warning, error, critical, got 'loud'",
        "logging.json: expected \"auto\", true or false, got 1",
    ]:
        assert expected in msg
    # the nunchuk 'head' is in a slot-7 entry that was skipped: one error per entry is enough
    assert "head" not in msg


@pytest.mark.parametrize("text, match", [
    ("[controllers]\nslot = 3\n", "controllers.slot: expected an array of tables"),
    ("[[controllers.slot]]\nremote = 'shin_l'\n", r"controllers.slot\[0\].slot: missing"),
    ("[[controllers.slot]]\nslot = 1\n[[controllers.slot]]\nslot = 1\n", "configured twice"),
    ("[[controllers.slot]]\nslot = 0\naddress = '00:1F:32:AA:BB:CC'\n"
     "[[controllers.slot]]\nslot = 1\naddress = '00:1f:32:aa:bb:cc'\n", "more than one slot"),
    ("[[controllers.slot]]\nslot = 0\nbattery = 1\n", r"controllers.slot\[0\].battery: unknown"),
    ("[[controllers.slot]]\nslot = true\n", "expected an integer, got True"),
    ("[[controllers.slot]]\nslot = 0\naddress = '00:1F:32:AA:BB'\n", "not a Bluetooth address"),
    ("[publish]\nendpoints = []\n", "non-empty list"),
    ("[publish]\nendpoints = ['udp://127.0.0.1:1']\n", "not supported"),
    ("[publish]\nendpoints = ['ipc:///a', 'ipc:///a']\n", "twice"),
    ("[model]\npath = ''\n", "model.path: expected a file path"),
    ("[publish]\ncurve_client_keys_file = '/k'\n", "needs publish.curve_secret_key_file"),
    ("model = 3\n", "model: expected a table"),
    ("[smoothing]\nmin_cutoff_hz = 0\n", "smoothing.min_cutoff_hz: expected > 0.0"),
    ("[smoothing]\nfilter = \"kalman\"\n", "smoothing.filter: expected one of"),
    ("[smoothing]\nfilter = 'butterworth'\ncutoff_hz = 30\n",
     r"smoothing.cutoff_hz: expected below capture.rate_hz / 2 = 30 Hz"),
    ("[smoothing]\nfilter = 'butterworth'\ncutoff_hz = 20\n[capture]\nrate_hz = 30\n",
     "smoothing.cutoff_hz: expected below"),
    ("[smoothing]\ncutoff_hz = 'fast'\n", "smoothing.cutoff_hz: expected a number"),
    ("[capture]\nrate_hz = true\n", "capture.rate_hz: expected a number"),
    ("this is = not toml", "not valid TOML"),
    # silently accepted before: NaN passed every range check (1,498 poses/s); 0 s lost every
    # controller at once, forever
    ("[capture]\nrate_hz = nan\n", "capture.rate_hz: expected >= 1.0 and <= 1000.0, got nan"),
    ("[smoothing]\nbeta = nan\n", "smoothing.beta: expected >= 0.0"),
    ("[capture]\nreconnect_after_s = 0\n", "capture.reconnect_after_s: expected >= 0.5"),
    ("[capture]\nreconnect_after_s = 0.6\nstale_after_ms = 900\n",
     "capture.reconnect_after_s: expected more than capture.stale_after_ms"),
    ("[capture]\nscan_interval_s = 0.000001\n", "capture.scan_interval_s: expected >= 0.05"),
    ("[publish]\nmax_subscribers = 0\n", "publish.max_subscribers: expected 1..1024"),
    # a RecursionError traceback before
    ("x = " + "[" * 5000 + "]" * 5000 + "\n", r":1: arrays or tables nested more than 32 deep"),
    ("a = " + "{b = " * 100 + "1" + "}" * 100 + "\n", "nested more than 32 deep"),
])
def test_bad_values(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config(write(tmp_path, text), {})


def test_brackets_in_strings_and_comments_are_not_nesting(tmp_path: Path) -> None:
    text = ('# [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[\n[model]\npath = "/m/[' + "[" * 40
            + ']].npz"\n[logging]\nlevel = \'\'\'info\'\'\'\n')
    c = load_config(write(tmp_path, text), {})
    assert c.model.path.startswith("/m/[[[") and c.logging.level == "info"


def test_a_huge_file_is_refused_without_reading_it_all(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * (2 << 20) + "\n")
    with pytest.raises(ConfigError, match="larger than 1024 KiB"):
        load_config(str(path), {})


def test_unreadable_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(str(tmp_path), {})  # a directory


def test_parse_config_works_on_plain_dicts() -> None:
    c = parse_config({"capture": {"rate_hz": 100}})
    assert c.capture.rate_hz == 100.0 and c.source is None


def test_the_example_config_is_every_default() -> None:
    """systemd/wiimocapd.toml documents every section; it must parse to the built-in defaults
    (so it cannot drift from the code)."""
    example = Path(__file__).resolve().parent.parent / "systemd" / "wiimocapd.toml"
    c = load_config(str(example), {})
    assert dataclasses.replace(c, source=None) == parse_config({})
    text = example.read_text()
    assert "[[output]]" in text and 'kind = "zmq"' in text  # arrays of tables: an example
    for f in dataclasses.fields(cfg.Config):
        if f.name not in ("source", "controllers", "output"):
            assert f"[{f.name}]" in text, f.name
            for g in dataclasses.fields(getattr(c, f.name)):
                assert g.name in text, f"{f.name}.{g.name}"
