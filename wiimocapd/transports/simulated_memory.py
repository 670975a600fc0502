"""The simulated Wii Remote's memory: its EEPROM and the I²C register files of the extension,
MotionPlus and IR camera, read and written the way the hardware answers 0x16 and 0x17."""

from __future__ import annotations

from wiimocapd.transports.simulated_state import ReadJob, SimulatedState
from wiimocapd.transports.wiimote_hardware import (
    EEPROM_SIZE,
    ERR_BUSY,
    ERR_INVALID_ADDRESS,
    ERR_INVALID_SPACE,
    ERR_NACK,
    ERR_OK,
    REPLY_DELAY_S,
    SLAVE_CAMERA,
    SLAVE_EEPROM,
    SLAVE_EXTENSION,
    SLAVE_MOTIONPLUS,
    WRITE_DELAY_S,
)


class SimulatedMemory(SimulatedState):
    """The memory half of :class:`~wiimocapd.transports.simulated.SimulatedWiimote`."""

    # --- memory (PROTOCOL §1.3 "Address detail") -----------------------------------------------

    def _write_memory(self, p: bytes, now: float) -> None:
        """0x16 ``F A2 A1 A0 SZ D×16`` → 0x22 with RR = 0x16."""
        if self._read is not None:
            self._schedule(now + REPLY_DELAY_S, self._ack(0x16, ERR_BUSY))  # [DK] one op at a time
            return
        space, a2, addr16, size = p[0] & 0x0C, p[1], (p[2] << 8) | p[3], p[4]
        if size == 0 or size > 16:
            return  # "A real wiimote silently ignores such a request" [Dolphin WriteData]
        payload = p[5 : 5 + size]
        if space == 0x00:
            err = ERR_INVALID_ADDRESS if addr16 + size > EEPROM_SIZE else ERR_OK
            if err == ERR_OK:
                self.eeprom[addr16 : addr16 + size] = payload
        elif space in (0x04, 0x08):
            err = self._i2c_write(a2 >> 1, p[3], payload, now)
        else:
            err = ERR_INVALID_SPACE
        self._schedule(now + WRITE_DELAY_S, self._ack(0x16, err))

    def _i2c_write(self, slave: int, reg: int, payload: bytes, now: float) -> int:
        """Write registers of one I²C slave (8-bit register, A1 ignored on the bus [Dolphin])."""
        if slave == SLAVE_EXTENSION and self.extension_plugged:
            if self.ext_nack_rate > 0 and self._rng.random() < self.ext_nack_rate:
                return ERR_NACK  # the plug's contact failed this time
            if not self._ext_answers(now):
                return ERR_OK  # half inserted: acknowledged by the remote, lost on the way
            for i, value in enumerate(payload):
                self._ext_write((reg + i) & 0xFF, value)
            return ERR_OK
        if slave == SLAVE_MOTIONPLUS and self.motionplus:
            # **[model]** stored but never activates (0xA600FE is not modelled; §0.6, §1.8)
            for i, value in enumerate(payload):
                self._mp_regs[(reg + i) & 0xFF] = value
            return ERR_OK
        if slave == SLAVE_CAMERA:
            for i, value in enumerate(payload):
                self._cam_regs[(reg + i) & 0xFF] = value
            return ERR_OK
        if slave == SLAVE_EEPROM:
            return ERR_INVALID_ADDRESS  # EEPROM over I²C → error 8 [Dolphin]
        return ERR_NACK  # no such slave (no extension, no MotionPlus) [DK]

    def _ext_write(self, reg: int, value: int) -> None:
        """Nunchuk register write, tracking the unencrypted init sequence (§1.7)."""
        if reg == 0xF0:
            if value == 0x55:
                self._ext_stage = max(self._ext_stage, 1)
            return
        if reg == 0xFB:
            if value == 0x00 and self._ext_stage >= 1:
                self._ext_stage = 2
            return
        if 0x06 <= reg < 0xFA:  # data (live) and ID are read-only
            self._ext_regs[reg] = value

    def _start_read(self, p: bytes, now: float) -> None:
        """0x17 ``F A2 A1 A0 S1 S0``: answered over the next milliseconds by 0x21 chunks."""
        addr = (p[1] << 16) | (p[2] << 8) | p[3]
        size = (p[4] << 8) | p[5]
        if self._read is not None:
            # busy = error 4 [DK], refused the way real remotes refuse it: 0x22 for report 0x17
            # (Dolphin's emulator ignores the second read instead)
            self._schedule(now + REPLY_DELAY_S, self._ack(0x17, ERR_BUSY))
            return
        if size == 0:
            return  # "A zero size request is just ignored, like on the real wiimote" [Dolphin]
        self._read = ReadJob(p[0] & 0x0C, addr, size, now + self.read_latency_s)

    def _read_reply(self, addr16: int, se: int, data: bytes = b"") -> bytes:
        """0x21 ``BB BB SE AH AL D×16`` (data zero-padded)."""
        b0, b1 = self._buttons_bytes()
        return bytes((0x21, b0, b1, se, addr16 >> 8, addr16 & 0xFF)) + data.ljust(16, b"\x00")

    def _read_chunk(self, t_dev: float) -> None:
        """Send the next ≤16-byte chunk of the active read, or its error."""
        job = self._read
        assert job is not None
        n = min(16, job.remaining)
        addr16 = job.addr & 0xFFFF
        err, data = self._read_memory(job, n, t_dev)
        if err != ERR_OK:
            # on error a real remote sends size nibble 0xF and stops the read [Dolphin]
            report = self._read_reply(addr16, 0xF0 | err)
            self._read = None
        else:
            report = self._read_reply(addr16, ((n - 1) << 4), data)
            job.addr += n
            job.remaining -= n
            job.next_t = t_dev + self.read_chunk_s
            if job.remaining == 0:
                self._read = None
        if self.link.drops_reply():
            return  # lost on the link: the host must time out and retry
        self._send(t_dev, report)

    def _read_memory(self, job: ReadJob, n: int, t_dev: float) -> tuple[int, bytes]:
        """``n`` bytes at the job's address, or an error code."""
        if job.space == 0x00:
            # the EEPROM repeats every 0x10000 [XE "Block 0x0000 until 0x16ff is repeated"]
            addr16 = job.addr & 0xFFFF
            if addr16 + job.remaining > EEPROM_SIZE:
                return ERR_INVALID_ADDRESS, b""  # whole request out of range → error 8 [Dolphin]
            return ERR_OK, bytes(self.eeprom[addr16 : addr16 + n])
        if job.space not in (0x04, 0x08):
            return ERR_INVALID_SPACE, b""
        slave, reg = (job.addr >> 16) >> 1, job.addr & 0xFF
        if slave == SLAVE_EXTENSION and self.extension_plugged:
            if self._ext_stage < 2 or not self._ext_answers(t_dev):
                return ERR_OK, b"\xff" * n  # not initialised: reads as 0xFF **[model]**
            regs = self._ext_regs
            regs[0:6] = self._nunchuk_bytes(t_dev)
        elif slave == SLAVE_MOTIONPLUS and self.motionplus:
            regs = self._mp_regs
        elif slave == SLAVE_CAMERA:
            regs = self._cam_regs
        elif slave == SLAVE_EEPROM:
            return ERR_INVALID_ADDRESS, b""
        else:
            return ERR_NACK, b""
        return ERR_OK, bytes(regs[(reg + i) & 0xFF] for i in range(n))

