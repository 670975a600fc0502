"""The simulated Wii Remote's data reports: accelerometer counts through its calibration, the
Nunchuk's bytes, every data mode's layout (PROTOCOL §1.4, §1.5, §1.7)."""

from __future__ import annotations

import math
from typing import Any

from wiimocapd.transports.simulated_state import SimulatedState
from wiimocapd.transports.wiimote_hardware import IR_FILL


class SimulatedDataReports(SimulatedState):
    """The data-report half of :class:`~wiimocapd.transports.simulated.SimulatedWiimote`."""

    # --- data reports (PROTOCOL §1.4, §1.5, §1.7) ----------------------------------------------

    def _raw3(self, g: Any, zero: tuple[float, ...], scale: tuple[float, ...]) -> list[int]:
        """g → raw 10-bit counts through a calibration, with noise, clipped to 0..1023."""
        out = []
        for i in range(3):
            v = zero[i] + float(g[i]) * scale[i]
            if self.noise_raw > 0:
                v += self._rng.gauss(0.0, self.noise_raw)
            r = int(math.floor(v + 0.5))
            out.append(0 if r < 0 else 1023 if r > 1023 else r)
        return out

    def _spike(self, raw: list[int]) -> None:
        """Garbage on one axis (a rare glitch the host must reject)."""
        raw[self._rng.randrange(3)] = self._rng.choice((0, 1023))

    def _nunchuk_bytes(self, t_dev: float) -> bytes:
        """The Nunchuk's 6 data bytes at ``t_dev`` (normal mode) [K wiimod_nunchuk_in_ext]."""
        nc_g = self.accel_source(t_dev)[1]
        if nc_g is None:
            nc_g = (0.0, 0.0, 1.0)
        ax, ay, az = self._raw3(nc_g, self._nc_zero, self._nc_scale)
        return self._pack_nunchuk(ax, ay, az)

    def _pack_nunchuk(self, ax: int, ay: int, az: int) -> bytes:
        """E0 E1 stick, E2..E4 accel bits 9..2, E5 = Z<1:0> Y<1:0> X<1:0> C Z (0 = pressed)."""
        sx, sy = self.stick_raw
        e5 = ((az & 3) << 6) | ((ay & 3) << 4) | ((ax & 3) << 2)
        e5 |= 0 if self.nunchuk_buttons & 0x02 else 0x02  # C
        e5 |= 0 if self.nunchuk_buttons & 0x01 else 0x01  # Z
        return bytes((sx & 0xFF, sy & 0xFF, ax >> 2, ay >> 2, az >> 2, e5))

    def _sample(self, t_dev: float) -> None:
        """Take one data-report sample at grid time ``t_dev`` and send it if due."""
        if self._read is not None:
            return  # "Input reporting is disabled during those reads" [XP]
        mode = self.mode
        if self.button_source is not None:
            self.buttons = int(self.button_source(t_dev))
        b0, b1 = self._buttons_bytes()
        if mode == 0x30:
            reports: tuple[bytes, ...] = (bytes((0x30, b0, b1)),)
        else:
            reports = self._build_data(mode, b0, b1, t_dev)
        if not self.continuous:
            # without the continuous flag reports come only when data changes (§1.3 0x12)
            if reports[0] == self._last_payload:
                return
            self._last_payload = reports[0]
        if self.link.drops_data():
            return
        for report in reports:
            self._send(t_dev, report)

    def _build_data(self, mode: int, b0: int, b1: int, t_dev: float) -> tuple[bytes, ...]:
        """Report bytes for one data mode other than 0x30 (layouts: PROTOCOL §1.4 table)."""
        wm_g, nc_g = self.accel_source(t_dev)
        n_ext = {0x32: 8, 0x34: 19, 0x35: 16, 0x36: 9, 0x37: 6, 0x3D: 21}.get(mode, 0)
        nunchuk = n_ext > 0 and self.extension_initialised
        spike_on = ""
        if self.spike_rate > 0 and self._rng.random() < self.spike_rate:
            spike_on = "nunchuk" if nunchuk and self._rng.random() < 0.5 else "wiimote"
        raw = self._raw3(wm_g, self._wm_zero, self._wm_scale)
        if spike_on == "wiimote":
            self._spike(raw)
        x, y, z = raw
        if mode in (0x3E, 0x3F):
            return self._interleaved(b0, b1, x, y, z)
        # §1.5: x bits 1..0 in B0 bits 6..5; y bit 1 in B1 bit 5; z bit 1 in B1 bit 6
        a0 = b0 | ((x & 3) << 5)
        a1 = b1 | (((y >> 1) & 1) << 5) | (((z >> 1) & 1) << 6)
        accel = bytes((a0, a1, x >> 2, y >> 2, z >> 2))
        ext = b""
        if nunchuk:
            nraw = self._raw3(nc_g if nc_g is not None else (0.0, 0.0, 1.0), self._nc_zero,
                              self._nc_scale)
            if spike_on == "nunchuk":
                self._spike(nraw)
            # **[model]** bytes after the Nunchuk's 6 read as 0x00 (its registers 0x06..)
            ext = self._pack_nunchuk(*nraw).ljust(n_ext, b"\x00")[:n_ext]
        elif n_ext:
            ext = b"\xff" * n_ext  # no extension, or not initialised (§1.4)
        if mode == 0x31:
            return (bytes((0x31,)) + accel,)
        if mode == 0x32:
            return (bytes((0x32, b0, b1)) + ext,)
        if mode == 0x33:
            return (bytes((0x33,)) + accel + bytes((IR_FILL,)) * 12,)
        if mode == 0x34:
            return (bytes((0x34, b0, b1)) + ext,)
        if mode == 0x35:
            return (bytes((0x35,)) + accel + ext,)
        if mode == 0x36:
            return (bytes((0x36, b0, b1)) + bytes((IR_FILL,)) * 10 + ext,)
        if mode == 0x37:
            return (bytes((0x37,)) + accel + bytes((IR_FILL,)) * 10 + ext,)
        return (bytes((0x3D,)) + ext,)  # 0x3d: E×21, no buttons

    def _interleaved(self, b0: int, b1: int, x: int, y: int, z: int) -> tuple[bytes, ...]:
        """0x3e + 0x3f pair: 8-bit X in 0x3e, Y in 0x3f, Z split over the spare button bits
        (inverse of K handler_drm_SKAI1/2); IR bytes 0xFF."""
        z8 = z >> 2
        r1 = bytes(
            (0x3E, b0 | (((z8 >> 4) & 3) << 5), b1 | (((z8 >> 6) & 3) << 5), x >> 2)
        ) + bytes((IR_FILL,)) * 18
        r2 = bytes(
            (0x3F, b0 | ((z8 & 3) << 5), b1 | (((z8 >> 2) & 3) << 5), y >> 2)
        ) + bytes((IR_FILL,)) * 18
        return r1, r2
