"""A simulated Wii Remote + Nunchuk that answers output reports the way the hardware does.

This is an independent implementation of the *device* side of PROTOCOL.md §1 (it shares no
protocol code with ``wiimocapd.wiimote``, the host side, so that each tests the other; only the
device identity comes from there). It encodes input reports, decodes output reports, keeps an
EEPROM and the I²C register files of the extension, MotionPlus and IR camera, and streams data
reports from a pluggable acceleration source. Reports reach the host through a
:class:`~wiimocapd.transports.impairments.LinkImpairments`; with ``kernel="hid-wiimote"`` the
kernel driver (:mod:`wiimocapd.transports.hid_wiimote`) sees the same reports and sends its own
requests. Time comes from an injected Clock: with a VirtualClock a whole session runs instantly and
deterministically.

Modelling choices where the sources are silent are marked **[model]** in the comments.
"""

from __future__ import annotations

import heapq
import math
import random
import threading
from collections import deque
from collections.abc import Callable, Sequence

from wiimocapd.errors import TransportError
from wiimocapd.transports.base import Clock, TimedReport, VirtualClock
from wiimocapd.transports.hid_wiimote import DRIVER_NAME, HidWiimoteDriver
from wiimocapd.transports.impairments import LinkImpairments
from wiimocapd.transports.simulated_memory import SimulatedMemory
from wiimocapd.transports.simulated_reports import SimulatedDataReports
from wiimocapd.transports.simulated_state import AccelSource, ReadJob
from wiimocapd.transports.wiimote_hardware import (
    DATA_MODES,
    EEPROM_SIZE,
    ERR_OK,
    MOTIONPLUS_INACTIVE_ID,
    NUNCHUK_ID,
    NUNCHUK_ONE_G_RAW,
    NUNCHUK_ZERO_RAW,
    OUTPUT_PAYLOAD_LEN,
    REPLY_DELAY_S,
    default_accel_source,
    default_eeprom,
    nunchuk_calibration_block,
    sensor_calibration,
)
from wiimocapd.wiimote.identity import wiimote_info

#: Values of ``kernel``: the kernel HID drivers a simulated remote can have bound.
KERNEL_DRIVERS = ("none", "hid-wiimote")



class SimulatedWiimote(SimulatedMemory, SimulatedDataReports):
    """Behaves like a Wii Remote (+ Nunchuk) on hidraw: 0x15 → 0x20, 0x17 → 0x21, 0x12 → stream.

    All parameters except ``accel_source`` are keyword-only.

    Parameters
    ----------
    accel_source : AccelSource, optional
        ``t -> (wiimote_g, nunchuk_g | None)`` in g, device axes; default: at rest, +1 g on z.
    clock : Clock, optional
        Time source. Default: a fresh VirtualClock (instant, deterministic). With a VirtualClock
        ``read`` advances the clock; with MonotonicClock it really waits.
    index, serial, plus : identity. ``path`` is ``sim://<index>``; serial defaults to
        ``00:1F:32:00:00:<index>``; ``plus=True`` makes an RVL-CNT-01-TR (PID 0x0330).
    nunchuk : bool
        A Nunchuk is plugged in at power-up.
    motionplus : bool, optional
        A MotionPlus answers (inactive) at 0xA6; default: ``plus`` (the -TR has it built in).
    eeprom : bytes, optional
        EEPROM content (padded/truncated to 0x1700). Default: the genuine xwiimote blocks.
    nunchuk_calibration : bytes, optional
        The 16 bytes at 0xA40020. Default: ``nunchuk_calibration_block()``. The sensor itself
        always follows ``nunchuk_zero_raw`` / ``nunchuk_one_g_raw``.
    rate_hz : float
        Data report rate in continuous mode (about 100 Hz on PCs without sniff mode, §0.5).
    latency_s, jitter_s : float
        Mean one-way delay and its Gaussian std (arrival-time jitter).
    loss : float
        Probability that a data report (0x30..0x3f) is lost.
    burst_rate_hz, burst_ms : float
        Mean rate of link stalls (Poisson) and their length; reports due during a stall arrive
        together at its end (Bluetooth retransmission, §2.6).
    spike_rate : float
        Probability per data report that one accel axis reads garbage (0 or 1023).
    reply_loss : float
        Probability that a 0x21 read reply never arrives (tests host retries).
    noise_raw : float
        Gaussian noise std of each accel axis in raw counts.
    battery_raw : int
        Status byte VV (0..255).
    read_latency_s, read_chunk_s : float
        Time to the first 0x21 chunk and between chunks; data reports pause meanwhile.
    status_stops_reporting : bool
        Also stop data reporting after a *requested* 0x20 (the kernel's assumption, §7); by default
        only unsolicited (hot-plug) status reports stop it.
    kernel : "none", "hid-wiimote" or HidWiimoteDriver, optional
        A kernel driver bound beside the host: it sees every input report at its arrival and
        sends its own requests and modes (:mod:`~wiimocapd.transports.hid_wiimote`).
    ext_nack_rate : float
        Probability that a write to the extension's registers is refused with error 7 (NACK),
        as a loose or dirty Nunchuk plug does.
    ext_settle_s : float
        For this long after the extension is plugged (power-up included) it is half inserted:
        the flag says connected, its registers read all 0xFF and writes to it are lost, so the
        host must initialise it again once it answers [CW "partially inserted", WU].
    pad_reports_to : int, optional
        Zero-pad every input report to this many bytes (some clones send 22-byte reports).
    random_state : int or random.Random, optional
        Seed for every random fault; the same seed gives the same session.
    button_source : callable, optional
        ``t -> buttons`` (the ``BB BB`` word) at device time ``t``: a scripted person pressing
        buttons; without it ``buttons`` is whatever a test sets.

    What the host makes the remote show is kept for tests: ``leds`` (4-bit, LED1 = bit 0 after
    ``>> 4``), ``rumble``, and ``indicator_log``, every change as ``(t, leds, rumble)``.
    """

    def __init__(
        self,
        accel_source: AccelSource | None = None,
        *,
        clock: Clock | None = None,
        index: int = 0,
        serial: str | None = None,
        plus: bool = False,
        nunchuk: bool = True,
        motionplus: bool | None = None,
        eeprom: bytes | None = None,
        nunchuk_calibration: bytes | None = None,
        nunchuk_zero_raw: Sequence[int] = NUNCHUK_ZERO_RAW,
        nunchuk_one_g_raw: Sequence[int] = NUNCHUK_ONE_G_RAW,
        rate_hz: float = 100.0,
        latency_s: float = 0.004,
        jitter_s: float = 0.0,
        loss: float = 0.0,
        burst_rate_hz: float = 0.0,
        burst_ms: float = 40.0,
        spike_rate: float = 0.0,
        reply_loss: float = 0.0,
        noise_raw: float = 0.0,
        battery_raw: int = 0xC8,
        read_latency_s: float = 0.003,
        read_chunk_s: float = 0.0015,
        status_stops_reporting: bool = False,
        kernel: str | HidWiimoteDriver | None = None,
        ext_nack_rate: float = 0.0,
        ext_settle_s: float = 0.0,
        pad_reports_to: int | None = None,
        random_state: int | random.Random | None = 0,
        button_source: Callable[[float], int] | None = None,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        for name, p in (("spike_rate", spike_rate), ("ext_nack_rate", ext_nack_rate)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        if ext_settle_s < 0:
            raise ValueError(f"ext_settle_s must be >= 0, got {ext_settle_s}")
        if pad_reports_to is not None and not 1 <= pad_reports_to <= 64:
            raise ValueError(f"pad_reports_to must be 1..64, got {pad_reports_to}")
        self.accel_source: AccelSource = accel_source or default_accel_source
        self.clock: Clock = clock if clock is not None else VirtualClock()
        self._rng = (
            random_state if isinstance(random_state, random.Random) else random.Random(random_state)
        )
        self.link = LinkImpairments(self._rng, latency_s=latency_s, jitter_s=jitter_s, loss=loss,
                                    reply_loss=reply_loss, burst_rate_hz=burst_rate_hz,
                                    burst_ms=burst_ms)
        self.kernel = self._kernel_driver(kernel, plus, random_state)
        self.info = wiimote_info(
            plus=plus, path=f"sim://{index}", driver=DRIVER_NAME if self.kernel is not None else "",
            serial=serial if serial is not None else f"00:1F:32:00:00:{index & 0xFF:02X}")
        self.motionplus = plus if motionplus is None else motionplus
        self.rate_hz = float(rate_hz)
        self.spike_rate = float(spike_rate)
        self.noise_raw = float(noise_raw)
        self.battery_raw = int(battery_raw) & 0xFF
        self.battery_low = False
        self.read_latency_s, self.read_chunk_s = float(read_latency_s), float(read_chunk_s)
        self.status_stops_reporting = status_stops_reporting
        self.ext_nack_rate, self.ext_settle_s = float(ext_nack_rate), float(ext_settle_s)
        self.pad_reports_to = pad_reports_to

        # "physical" inputs the tests may change at any time
        self.buttons = 0  # core buttons, (B0 << 8) | B1 bit layout of PROTOCOL §1.4
        self.nunchuk_buttons = 0  # 0x01 = Z pressed, 0x02 = C pressed
        self.stick_raw = (0x80, 0x80)
        self.button_source = button_source
        self.written: list[bytes] = []
        self.indicator_log: deque[tuple[float, int, bool]] = deque(maxlen=100_000)

        self.eeprom = default_eeprom() if eeprom is None else bytearray(eeprom[:EEPROM_SIZE])
        self.eeprom.extend(bytes(EEPROM_SIZE - len(self.eeprom)))
        zero, one = sensor_calibration(self.eeprom)
        self._wm_zero = tuple(float(v) for v in zero)
        self._wm_scale = tuple(float(o - z) for o, z in zip(one, zero))
        self._nc_zero = tuple(float(v) for v in nunchuk_zero_raw)
        self._nc_scale = tuple(float(o - z) for o, z in zip(nunchuk_one_g_raw, nunchuk_zero_raw))
        self._nunchuk_cal = (
            nunchuk_calibration_block(nunchuk_zero_raw, nunchuk_one_g_raw)
            if nunchuk_calibration is None
            else bytes(nunchuk_calibration)
        )
        self.extension_plugged = bool(nunchuk)
        self._lock = threading.RLock()
        self._period_s = 1.0 / self.rate_hz
        self._connected = True
        self._closed = False
        self.kernel_written: list[bytes] = []  # output reports the kernel driver sent
        self._power_up(self.clock.now())

    @staticmethod
    def _kernel_driver(kernel: str | HidWiimoteDriver | None, plus: bool,
                       random_state: int | random.Random | None) -> HidWiimoteDriver | None:
        if kernel is None or kernel == "none":
            return None
        if isinstance(kernel, HidWiimoteDriver):
            return kernel
        if kernel != "hid-wiimote":
            raise ValueError(f"kernel must be one of {', '.join(KERNEL_DRIVERS)}, got {kernel!r}")
        # its own generator, so binding it leaves the remote's draws (and recordings) alone
        seed = (random_state.getrandbits(64) if isinstance(random_state, random.Random)
                else f"hid-wiimote:{random_state}")
        return HidWiimoteDriver(random.Random(seed), builtin_mp=plus)

    # link parameters, kept as attributes of the remote for callers that set or read them
    latency_s = property(lambda self: self.link.latency_s,
                         lambda self, v: setattr(self.link, "latency_s", float(v)))
    jitter_s = property(lambda self: self.link.jitter_s,
                        lambda self, v: setattr(self.link, "jitter_s", float(v)))
    loss = property(lambda self: self.link.loss,
                    lambda self, v: setattr(self.link, "loss", float(v)))
    reply_loss = property(lambda self: self.link.reply_loss,
                          lambda self, v: setattr(self.link, "reply_loss", float(v)))
    burst_rate_hz = property(lambda self: self.link.burst_rate_hz)
    burst_ms = property(lambda self: self.link.burst_ms)

    # --- state --------------------------------------------------------------------------------

    def _power_up(self, now: float) -> None:
        """Power-up state (PROTOCOL §2.5): mode 0x30 non-continuous, no LEDs, ext uninitialised."""
        self.mode = 0x30
        self.continuous = False
        self.leds = 0x00  # blinking until the first 0x11; reported as no LED set [model]
        self.rumble = False
        self.ir_enabled = False
        self.speaker_enabled = False
        self.speaker_muted = False
        self.reporting = True  # data reports allowed (cleared by hot-plug, set again by 0x12)
        self._ext_stage = 0  # 1 after 0x55 → 0xA400F0, 2 (initialised) after 0x00 → 0xA400FB
        self._ext_regs = self._fresh_ext_regs()
        self._mp_regs = bytearray(256)
        self._mp_regs[0xFA:0x100] = MOTIONPLUS_INACTIVE_ID
        self._cam_regs = bytearray(256)
        self._read: ReadJob | None = None
        self._tasks: list[tuple[float, int, bytes]] = []  # (device time, seq, report) heap
        self._seq = 0
        self._out: deque[TimedReport] = deque()  # in arrival order
        # the kernel driver's side: (time, seq, "in" report reaches it | "out" its report
        # reaches the remote, bytes)
        self._host: list[tuple[float, int, str, bytes]] = []
        self._settled_at = now + self.ext_settle_s if self.extension_plugged else now
        # non-continuous 0x30 at power-up: nothing is sent until a button changes
        self._last_payload: bytes | None = bytes((0x30, *self._buttons_bytes()))
        # free-running sample grid with a random phase; reports are taken at grid points
        self._grid_t0 = now + self._rng.random() * self._period_s
        self._next_sample_t = self._grid_t0
        self.link.reset(now)
        if self.kernel is not None:
            self.kernel.probe(now)

    def _fresh_ext_regs(self) -> bytearray:
        """Nunchuk registers: data 0x00..0x05 (live), calibration 0x20 (+ copy 0x30), ID 0xFA."""
        regs = bytearray(256)
        regs[0x20:0x30] = self._nunchuk_cal[:16].ljust(16, b"\x00")
        regs[0x30:0x40] = regs[0x20:0x30]
        regs[0xFA:0x100] = NUNCHUK_ID
        return regs

    @property
    def extension_initialised(self) -> bool:
        """True once the host ran the unencrypted init (0x55 → F0, 0x00 → FB; PROTOCOL §1.7)."""
        return self.extension_plugged and self._ext_stage == 2

    def _ext_answers(self, t: float) -> bool:
        """False while a freshly plugged extension is still half inserted (``ext_settle_s``)."""
        return t >= self._settled_at

    @property
    def connected(self) -> bool:
        """False between ``disconnect()`` and ``reconnect()``."""
        return self._connected

    # --- fault injection and hot-plug ----------------------------------------------------------

    def plug_extension(self, settle_s: float | None = None) -> None:
        """Plug a Nunchuk in: unsolicited 0x20 (ext flag set), data reporting stops (§0.4, §1.9).
        For ``settle_s`` (default ``ext_settle_s``) it is half inserted (see the class doc)."""
        with self._lock:
            self._check_usable()
            now = self.clock.now()
            self._advance(now)
            if self.extension_plugged:
                return
            self.extension_plugged = True
            self._settled_at = now + (self.ext_settle_s if settle_s is None else settle_s)
            self._hotplug(now)

    def unplug_extension(self) -> None:
        """Pull the Nunchuk out: unsolicited 0x20 (ext flag clear), data reporting stops."""
        with self._lock:
            self._check_usable()
            now = self.clock.now()
            self._advance(now)
            if not self.extension_plugged:
                return
            self.extension_plugged = False
            self._hotplug(now)

    def _hotplug(self, now: float) -> None:
        """Common part of (un)plug: ext back to uninitialised, reporting off, status queued."""
        self._ext_stage = 0
        self._ext_regs = self._fresh_ext_regs()
        self.reporting = False  # "data reporting is disabled and needs to be reset" [XP, DC]
        self._schedule(now + REPLY_DELAY_S, self._status_report())

    def disconnect(self) -> None:
        """Link lost: queued reports vanish; reads/writes raise TransportError until reconnect."""
        with self._lock:
            self._connected = False
            self._out.clear()
            self._tasks.clear()
            self._host.clear()
            self._read = None
            if self.kernel is not None:
                self.kernel.stop()

    def reconnect(self) -> None:
        """The remote comes back in its power-up state, same serial/address (PROTOCOL §2.5).

        The device side does not care whether the host still holds a handle: a host that closed
        it after the loss (as ``ControllerLink.lose`` does) calls :meth:`open` to get it back.
        """
        with self._lock:
            self._connected = True
            self._power_up(self.clock.now())

    def open(self) -> SimulatedWiimote:
        """Reopen the handle after ``close`` (the host opening the new hidraw node after a
        reconnect); TransportError while the device is disconnected. Returns ``self``."""
        with self._lock:
            if not self._connected:
                raise TransportError(f"{self.info.path}: device disconnected")
            self._closed = False
            return self

    # --- Transport ---------------------------------------------------------------------------

    def _check_usable(self) -> None:
        if self._closed:
            raise TransportError(f"{self.info.path}: transport is closed")
        if not self._connected:
            raise TransportError(f"{self.info.path}: device disconnected")

    def close(self) -> None:
        """Close the handle; later reads/writes raise TransportError."""
        with self._lock:
            self._closed = True

    def read(self, timeout_s: float) -> TimedReport | None:
        """Next input report by arrival time, waiting on the clock at most ``timeout_s``."""
        clock = self.clock
        virtual = clock if isinstance(clock, VirtualClock) else None
        # a real clock sleeps in short slices so writes from another thread are answered promptly
        max_slice_s = math.inf if virtual else 0.002
        floor = clock.now()
        deadline = floor + max(0.0, float(timeout_s))
        while True:
            now = max(clock.now(), floor)
            with self._lock:
                self._check_usable()
                self._advance(now)
                if self._out and self._out[0].t <= now:
                    return self._out.popleft()
                if now >= deadline:
                    return None
                target = min(self._next_event_time(), deadline, now + max_slice_s)
            if virtual is not None:
                virtual.advance_to(target)
            else:
                clock.sleep(target - clock.now())
            floor = target

    def write(self, data: bytes) -> None:
        """Receive one output report ``[report_id, payload...]`` and react as the hardware does."""
        data = bytes(data)
        with self._lock:
            self._check_usable()
            self.written.append(data)
            now = self.clock.now()
            self._advance(now)  # reports due before this write reflect the old state
            self._handle_output(data, now)

    # --- scheduling --------------------------------------------------------------------------

    def _next_event_time(self) -> float:
        """Earliest time at which something can arrive or happen on the device."""
        t = self._out[0].t if self._out else math.inf
        if self._tasks and self._tasks[0][0] < t:
            t = self._tasks[0][0]
        if self._read is not None and self._read.next_t < t:
            t = self._read.next_t
        if self.reporting and self._next_sample_t < t:
            t = self._next_sample_t
        return min(t, self._next_host_time())

    def _next_host_time(self) -> float:
        if self.kernel is None:
            return math.inf
        t = self._host[0][0] if self._host else math.inf
        return min(t, self.kernel.next_time())

    def _schedule(self, t_dev: float, report: bytes) -> None:
        """Send ``report`` at device time ``t_dev`` (replies, status)."""
        self._seq += 1
        heapq.heappush(self._tasks, (t_dev, self._seq, report))

    def _advance(self, t: float) -> None:
        """Run the device up to time ``t``: replies, read chunks, data samples and the kernel
        driver's traffic, in time order."""
        while True:
            t_task = self._tasks[0][0] if self._tasks else math.inf
            t_read = self._read.next_t if self._read is not None else math.inf
            if self.reporting:
                t_sample = self._next_sample_t
            else:
                t_sample = math.inf
                self._next_sample_t = self._grid_after(t)  # grid keeps running while idle
            t_host = self._next_host_time()
            t_next = min(t_task, t_read, t_sample, t_host)
            if t_next > t:
                return
            if t_task == t_next:
                t_dev, _seq, report = heapq.heappop(self._tasks)
                self._send(t_dev, report)
            elif t_read == t_next:
                self._read_chunk(t_read)
            elif t_host == t_next:
                self._run_kernel(t_host)
            else:
                self._next_sample_t = t_sample + self._period_s
                self._sample(t_sample)

    def _run_kernel(self, t: float) -> None:
        """One step of the kernel driver at ``t``: a report reaching it, its output reaching the
        remote, or one of its timers."""
        kernel = self.kernel
        assert kernel is not None
        if self._host and self._host[0][0] <= t:
            _t, _seq, kind, data = heapq.heappop(self._host)
            if kind == "in":
                kernel.receive(data, t)
            else:
                self.kernel_written.append(data)
                self._handle_output(data, t)
        else:
            kernel.advance(t)
        for t_out, data in kernel.outgoing():
            self._seq += 1
            heapq.heappush(self._host, (max(t_out, t), self._seq, "out", data))

    def _grid_after(self, t: float) -> float:
        """First sample-grid time strictly after ``t``."""
        k = math.floor((t - self._grid_t0) / self._period_s) + 1
        return self._grid_t0 + max(k, 0) * self._period_s

    def _send(self, t_dev: float, report: bytes) -> None:
        """Put a report on the link; the host's hidraw node and the kernel driver both get it."""
        if self.pad_reports_to is not None:
            report = report.ljust(self.pad_reports_to, b"\x00")
        arrival = self.link.arrival(t_dev)
        self._out.append(TimedReport(arrival, report))
        if self.kernel is not None:
            self._seq += 1
            heapq.heappush(self._host, (arrival, self._seq, "in", report))

    # --- output reports (PROTOCOL §1.2, §1.3) --------------------------------------------------

    def _handle_output(self, data: bytes, now: float) -> None:
        """Decode one output report. Unknown ids and too-short reports are ignored **[model]**;
        longer ones are accepted with the padding ignored (Windows stacks send 22-byte buffers to
        real remotes, PROTOCOL §1.10 "padding")."""
        if not data:
            return
        rid = data[0]
        need = OUTPUT_PAYLOAD_LEN.get(rid)
        if need is None or len(data) - 1 < need:
            return
        p = data[1 : 1 + need]
        shown = (self.leds, self.rumble)
        self.rumble = bool(p[0] & 0x01)  # every output report carries the rumble bit (§1.2)
        ack = bool(p[0] & 0x02)
        if rid == 0x11:
            self.leds = p[0] & 0xF0
        if (self.leds, self.rumble) != shown:
            self.indicator_log.append((now, self.leds >> 4, self.rumble))
        if rid == 0x10:
            return  # rumble only; never acknowledged [DC HandleReportRumble comment]
        if rid == 0x11:
            pass  # LEDs: set above
        elif rid == 0x12:
            self._set_mode(p[0], p[1], now)
        elif rid in (0x13, 0x1A):
            self.ir_enabled = bool(p[0] & 0x04)
        elif rid == 0x14:
            self.speaker_enabled = bool(p[0] & 0x04)
        elif rid == 0x19:
            self.speaker_muted = bool(p[0] & 0x04)
        elif rid == 0x18:
            return  # speaker data: accepted, not played, no ack
        elif rid == 0x15:
            self._schedule(now + REPLY_DELAY_S, self._status_report())
            if self.status_stops_reporting:
                self.reporting = False  # the kernel's view: every 0x20 resets the DRM [K]
            return  # answered by 0x20 only
        elif rid == 0x16:
            self._write_memory(p, now)
            return  # always answered by 0x22 (or ignored), never a second ack
        elif rid == 0x17:
            self._start_read(p, now)
            return  # answered by 0x21 only
        if ack:
            self._schedule(now + REPLY_DELAY_S, self._ack(rid, ERR_OK))

    def _set_mode(self, flags: int, mode: int, now: float) -> None:
        """0x12: data reporting mode and continuous flag; also re-enables reporting (§1.9)."""
        if mode not in DATA_MODES:
            return  # **[model]** an invalid mode byte changes nothing
        self.mode = mode
        self.continuous = bool(flags & 0x04)
        self.reporting = True
        self._last_payload = None  # the first sample after a mode set is always sent
        self._next_sample_t = self._grid_after(now)

    def _buttons_bytes(self) -> tuple[int, int]:
        """B0, B1 without the accel bits (mask ~0x6060, B0 bit 7 unused) [DW BUTTON_MASK]."""
        return (self.buttons >> 8) & 0x1F, self.buttons & 0x9F

    def _ack(self, rid: int, err: int) -> bytes:
        """0x22 ``BB BB RR EE``."""
        b0, b1 = self._buttons_bytes()
        return bytes((0x22, b0, b1, rid, err))

    def _status_report(self) -> bytes:
        """0x20 ``BB BB LF 00 00 VV`` (LF: battery low, ext, speaker, IR, LEDs)."""
        b0, b1 = self._buttons_bytes()
        lf = (
            (0x01 if self.battery_low else 0)
            | (0x02 if self.extension_plugged else 0)
            | (0x04 if self.speaker_enabled else 0)
            | (0x08 if self.ir_enabled else 0)
            | (self.leds & 0xF0)
        )
        return bytes((0x20, b0, b1, lf, 0x00, 0x00, self.battery_raw))
