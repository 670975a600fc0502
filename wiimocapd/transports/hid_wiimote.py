"""The Linux kernel's hid-wiimote driver as the second master of a simulated remote.

On a stock kernel hid-wiimote is bound to every Bluetooth Wii Remote (``hid-generic`` refuses
devices with a special driver, PROTOCOL §0.2), and it talks to the remote while wiimocapd reads
hidraw. This model sends what ``hid-wiimote-core.c`` sends, matched the way it matches replies
[K]:

* probe: 0x15 (waits for a 0x20), then with an extension 0x55 -> 0xA400F0, 0x00 -> 0xA400FB and
  a read of 0xA400FA; LED1 on (``wiimod_led_probe``); on first-generation remotes the MotionPlus
  timer (4 s);
* after every 0x20: its own 0x12, *non-continuous*, mode chosen by ``select_drm`` from the input
  nodes opened (0x30 none, 0x31 accelerometer, 0x34 Nunchuk, 0x35 both);
* hot-plug (``wiimote_init_hotplug``): 0x55 -> 0xA400F0, 0x00 -> 0xA400FB, 0x55 -> 0xA600F0
  (0x00 -> 0xA600FB if that worked), read 0xA600FA, read 0xA400FA, then 0x15. The kernel runs it
  when a 0x20 flips the extension flag; this model, as harsh as issue 18 asks, runs it on every
  0x20 that does not answer its own 0x15 (``hotplug_on="change"`` gives the kernel's rule);
* every 4 s on first-generation remotes (``wiimote_init_check`` + ``wiimote_init_poll_mp``): a
  read of 0xA400FA, then 0x55 -> 0xA600F0 and a read of 0xA600FA; without a MotionPlus both
  answer error 7 (the read's 0x21 at address 0x00FA, like the extension id's);
* at random times an input node is opened or closed (a game, a desktop's joystick probe): a new
  0x12; and a power-supply read (UPower) every ``battery_poll_s``: 0x15 -> 0x20 -> 0x12.

Commands run one at a time (the kernel's ``cmd`` mutex), each waiting up to 1 s for its reply.
A reply completes the waiting command when it has the awaited report id (0x22 for a write, any
0x20 for a status) or, for a read, the low 16 address bits; so the kernel takes other masters'
replies as its own, as the real driver does. Sans-I/O: the simulated remote feeds every input
report at its arrival time (:meth:`receive`), runs the timers (:meth:`advance`) and delivers
:meth:`outgoing` to the device.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["DRIVER_NAME", "HidWiimoteDriver"]

DRIVER_NAME = "wiimote"  # the hid_driver's name in /sys/bus/hid/drivers [K]

_EXT_NONE, _EXT_NUNCHUK, _EXT_OTHER = "none", "nunchuk", "other"
CMD_TIMEOUT_S = 1.0  # wiimote_cmd_wait: HZ [K hid-wiimote.h]
MP_POLL_S = 4.0  # "We use a 4s interval for polling MP registers" [K]


@dataclass
class _Cmd:
    """One command the worker waits for: its bytes and what completes it."""

    kind: Literal["wmem", "rmem", "sreq"]
    data: bytes
    offset: int = 0  # rmem: the low 16 address bits a 0x21 must carry
    size: int = 0


_Job = Generator[_Cmd, Any, Any]


def _wmem(address: int, value: int) -> _Cmd:
    # wiiproto_req_wmem: 22 bytes, register space flag 0x04, rumble bit clear [K]
    return _Cmd("wmem", bytes([0x16, 0x04, address >> 16 & 0xFF, address >> 8 & 0xFF,
                               address & 0xFF, 1, value]) + bytes(15))


def _rmem(address: int, size: int) -> _Cmd:
    return _Cmd("rmem", bytes([0x17, 0x04, address >> 16 & 0xFF, address >> 8 & 0xFF,
                               address & 0xFF, size >> 8, size & 0xFF]),
                offset=address & 0xFFFF, size=size)


_SREQ = bytes([0x15, 0x00])


class HidWiimoteDriver:
    """hid-wiimote's traffic to one remote.

    Parameters
    ----------
    rng : random.Random
        Its own generator (reaction delays, input-node events), apart from the remote's.
    builtin_mp : bool
        A Wii Remote Plus (``WIIMOD_BUILTIN_MP``): no MotionPlus polling.
    hotplug_on : "status" or "change"
        Run the hot-plug sequence on every status report it did not ask for (default), or only
        when the extension flag changes (the kernel source).
    evdev_rate_hz : float
        Mean rate (Poisson) at which some program opens or closes one of its input nodes.
    battery_poll_s : float or None
        Period of power-supply reads (UPower); None: never.
    reaction_s : (float, float)
        Range of the delay between a cause (a report, a finished command) and the kernel's next
        output report (workqueue scheduling).
    """

    def __init__(self, rng: random.Random, *, builtin_mp: bool = False,
                 hotplug_on: Literal["status", "change"] = "status",
                 evdev_rate_hz: float = 1 / 15, battery_poll_s: float | None = 30.0,
                 reaction_s: tuple[float, float] = (2e-4, 2e-3)) -> None:
        if hotplug_on not in ("status", "change"):
            raise ValueError(f"hotplug_on must be 'status' or 'change', got {hotplug_on!r}")
        self.rng = rng
        self.builtin_mp = builtin_mp
        self.hotplug_on = hotplug_on
        self.evdev_rate_hz = float(evdev_rate_hz)
        self.battery_poll_s = battery_poll_s
        self.reaction_s = reaction_s
        self.sent: list[bytes] = []  # everything it wrote, in order (tests)
        self.warnings: list[str] = []  # its hid_warn lines ("Remote error ...")
        self.stop()

    # -- lifecycle ----------------------------------------------------------------------------

    def stop(self) -> None:
        """The device went away: nothing runs until the next :meth:`probe`."""
        self._bound = False
        self._out: list[tuple[float, bytes]] = []
        self._jobs: deque[Callable[[], _Job]] = deque()
        self._worker_queued = False
        self._force_hotplug = False
        self._job: _Job | None = None
        self._next_cmd: _Cmd | None = None
        self._send_at = math.inf
        self._pending: _Cmd | None = None
        self._deadline = math.inf
        self._done: tuple[bool, Any] | None = None  # result of the pending command, if in
        self._mp_timer_at = math.inf
        self._evdev_at = math.inf
        self._battery_at = math.inf
        self._own_status = 0  # its 0x15s whose 0x20 has not come yet
        self._last_out_t = -math.inf
        self._now = 0.0
        self.devtype_known = False
        self.ext_plugged = False
        self.ext_active = False
        self.exttype = _EXT_NONE
        self.mp = False
        self.accel_open = False
        self.nunchuk_open = False
        self.leds_lit = 0
        self.drm = 0x30

    def probe(self, t: float) -> None:
        """The device was bound at ``t`` (a connect): detect it, as ``wiimote_hid_probe``."""
        self.stop()
        self._bound = True
        self._now = t
        self._schedule_worker(t)
        if self.battery_poll_s is not None:
            self._battery_at = t + self.battery_poll_s
        self._run(t)

    # -- the simulated device's side ---------------------------------------------------------

    def next_time(self) -> float:
        """When something next happens without new input (inf: nothing)."""
        if not self._bound:
            return math.inf
        return min(self._send_at if self._next_cmd is not None else math.inf,
                   self._deadline if self._pending is not None else math.inf,
                   self._mp_timer_at, self._evdev_at, self._battery_at)

    def outgoing(self) -> list[tuple[float, bytes]]:
        """Output reports to deliver, each with the time it reaches the device."""
        out, self._out = self._out, []
        return out

    def receive(self, data: bytes, t: float) -> None:
        """One input report as ``wiimote_hid_event`` gets it at ``t`` [K]."""
        if not self._bound or not data:
            return
        self._now = t
        rid, p = data[0], data[1:]
        # a handler runs for any report longer than its size [K wiimote_hid_event]
        if rid == 0x20 and len(p) >= 6:
            self._on_status(p, t)
        elif rid == 0x20 and len(p) >= 2:
            self._send_drm(t)  # handler_status_K
        elif rid == 0x21 and len(p) >= 21:
            offset, size, err = (p[3] << 8) | p[4], (p[2] >> 4) + 1, p[2] & 0x0F
            cmd = self._pending
            if cmd is not None and self._done is None and cmd.kind == "rmem" \
                    and cmd.offset == offset:
                self._done = (err == 0, None if err else bytes(p[5:5 + min(size, cmd.size)]))
        elif rid == 0x22 and len(p) >= 4:
            acked, err = p[2], p[3]
            cmd = self._pending
            if cmd is not None and self._done is None and cmd.data[0] == acked \
                    and cmd.kind != "rmem":  # opt 0: a read's offset never matches [K]
                self._done = (err == 0, None)
            elif err:
                self.warnings.append(f"Remote error {err} on req {acked}")
        self._run(t)

    def advance(self, t: float) -> None:
        """Run what is due at ``t`` (sends, timeouts, timers)."""
        if not self._bound:
            return
        self._now = t
        if t >= self._mp_timer_at:
            self._mp_timer_at = math.inf
            self._schedule_worker(t)  # wiimote_init_timeout
        if t >= self._evdev_at:
            self._toggle_input_node(t)
        if t >= self._battery_at:
            assert self.battery_poll_s is not None
            self._battery_at = t + self.battery_poll_s
            self._jobs.append(self._battery_read)
        self._run(t)

    # -- engine -------------------------------------------------------------------------------

    def _react(self, t: float) -> float:
        lo, hi = self.reaction_s
        return t + self.rng.uniform(lo, hi)

    def _emit(self, t: float, data: bytes) -> None:
        # one output queue, sent in order by one worker [K wiimote_queue]
        t = max(t, self._last_out_t)
        self._last_out_t = t
        self._out.append((t, data))
        self.sent.append(data)

    def _run(self, t: float) -> None:
        while True:
            if self._pending is not None:
                if self._done is None and t >= self._deadline:
                    self._done = (False, None)  # -EIO after HZ
                if self._done is None:
                    return
                ok, value = self._done
                self._pending, self._done, self._deadline = None, None, math.inf
                self._resume(t, (ok, value))
                continue
            if self._next_cmd is not None:
                if t < self._send_at:
                    return
                cmd, self._next_cmd = self._next_cmd, None
                self._emit(self._send_at, cmd.data)
                if cmd.kind == "sreq":
                    self._own_status += 1
                self._pending, self._deadline = cmd, self._send_at + CMD_TIMEOUT_S
                continue
            if self._job is None and self._jobs:
                make = self._jobs.popleft()
                if make == self._worker:
                    self._worker_queued = False
                self._job = make()
                self._resume(t, None)
                continue
            return

    def _resume(self, t: float, value: Any) -> None:
        assert self._job is not None
        try:
            cmd = self._job.send(value)
        except StopIteration:
            self._job = None
            return
        self._next_cmd, self._send_at = cmd, self._react(t)

    def _schedule_worker(self, t: float) -> None:
        if not self._worker_queued:  # schedule_work on a queued work does nothing
            self._worker_queued = True
            self._jobs.append(self._worker)

    # -- handlers -----------------------------------------------------------------------------

    def _select_drm(self) -> int:
        ext = self.nunchuk_open  # WIIPROTO_FLAG_EXT_USED
        if self.accel_open:
            return 0x35 if ext else 0x31  # DRM_KAE / DRM_KA
        return 0x34 if ext else 0x30  # DRM_KEE / DRM_K

    def _send_drm(self, t: float) -> None:
        self.drm = self._select_drm()
        self._emit(self._react(t), bytes([0x12, 0x00, self.drm]))  # cmd[1] = 0: not continuous

    def _on_status(self, p: bytes, t: float) -> None:
        self._send_drm(t)  # "on status reports the drm is reset so we need to resend the drm"
        own = self._own_status > 0
        if own:
            self._own_status -= 1
        plugged = bool(p[2] & 0x02)
        if plugged != self.ext_plugged:
            self.ext_plugged = plugged
            if not plugged:
                self.ext_active = False
            self._schedule_worker(t)
        elif self.hotplug_on == "status" and not own:
            self._force_hotplug = True
            self._schedule_worker(t)
        pending = self._pending
        if pending is not None and pending.kind == "sreq" and self._done is None:
            self._done = (True, None)

    def _toggle_input_node(self, t: float) -> None:
        self._evdev_at = t + self.rng.expovariate(self.evdev_rate_hz)
        if not self.devtype_known:
            return
        nodes = ["accel"] + (["nunchuk"] if self.exttype == _EXT_NUNCHUK else [])
        node = self.rng.choice(nodes)
        if node == "accel":
            self.accel_open = not self.accel_open  # wiimod_accel_open/close
        else:
            self.nunchuk_open = not self.nunchuk_open  # wiimod_nunchuk_open/close
        self._send_drm(t)

    # -- jobs (each command waits for its reply, one at a time) -------------------------------

    def _worker(self) -> _Job:
        """``wiimote_init_worker``: detect once, then check, and hot-plug when needed."""
        changed = False
        if not self.devtype_known:
            yield from self._init_detect()
            changed = True
        force, self._force_hotplug = self._force_hotplug, False
        if changed or force or not (yield from self._init_check()):
            yield from self._init_hotplug()

    def _battery_read(self) -> _Job:
        """``wiimod_battery_get_property``: 0x15 and wait for the 0x20."""
        yield _Cmd("sreq", _SREQ)

    def _init_detect(self) -> _Job:
        ok, _ = yield _Cmd("sreq", _SREQ)
        if ok and self.ext_plugged:
            yield from self._init_ext()
            yield from self._read_ext()
        self.devtype_known = True
        if self.leds_lit != 0x10:  # wiimod_led_probe: "enable LED1 to stop initial blinking"
            self.leds_lit = 0x10
            self._emit(self._react(self._now), bytes([0x11, 0x10]))
        if self.evdev_rate_hz > 0:
            self._evdev_at = self._now + self.rng.expovariate(self.evdev_rate_hz)
        if not self.builtin_mp:
            self._mp_timer_at = self._now + MP_POLL_S

    def _init_check(self) -> Generator[_Cmd, Any, bool]:
        typ = yield from self._read_ext()
        if self.exttype != _EXT_NONE:
            ret = typ == self.exttype and self.ext_active
        else:
            ret = typ == _EXT_NONE and not self.ext_active and not self.ext_plugged
        if ret and not self.builtin_mp:
            yield from self._init_mp()  # wiimote_init_poll_mp
            self.mp = yield from self._read_mp()
            self._mp_timer_at = self._now + MP_POLL_S
        return ret

    def _init_hotplug(self) -> _Job:
        self.ext_active = False
        yield from self._init_ext()
        yield from self._init_mp()
        self.mp = yield from self._read_mp()
        exttype = yield from self._read_ext()
        if exttype != self.exttype:
            if self.exttype == _EXT_NUNCHUK:
                self.nunchuk_open = False  # its input node goes away with the module
            self.exttype = exttype
        if not self.builtin_mp:
            self._mp_timer_at = self._now + MP_POLL_S
        if self.exttype != _EXT_NONE:
            self.ext_active = True
        self._emit(self._react(self._now), _SREQ)  # "request status report for hotplug state"
        self._own_status += 1

    def _init_ext(self) -> _Job:
        ok, _ = yield _wmem(0xA400F0, 0x55)
        if ok:
            yield _wmem(0xA400FB, 0x00)

    def _init_mp(self) -> _Job:
        ok, _ = yield _wmem(0xA600F0, 0x55)
        if ok:
            yield _wmem(0xA600FB, 0x00)

    def _read_mp(self) -> Generator[_Cmd, Any, bool]:
        ok, data = yield _rmem(0xA600FA, 6)
        return bool(ok and data is not None and len(data) == 6 and data[5] == 0x05)

    def _read_ext(self) -> Generator[_Cmd, Any, str]:
        ok, data = yield _rmem(0xA400FA, 6)
        if not ok or data is None or len(data) != 6 or all(b == 0xFF for b in data):
            return _EXT_NONE
        return _EXT_NUNCHUK if data[4:6] == b"\x00\x00" else _EXT_OTHER
