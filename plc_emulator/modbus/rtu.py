"""Modbus RTU framing (Modbus over serial line v1.02) on a pyserial port, in a thread of its own.

A frame's length follows from its function code (and byte count), so back-to-back requests are
split without waiting; a function we do not know ends with line silence. Line silence (3.5
characters, at least 20 ms: USB adapters and pseudo-terminals deliver a frame in chunks) also
drops a partial frame, so garbage never swallows the next valid request. A frame with a bad CRC
is dropped with whatever follows it until the line falls silent (serial line 2.5.1.1).
"""

from __future__ import annotations

import logging
import termios
import threading
import time
from dataclasses import dataclass

import serial
from pymodbus.framer import FramerRTU

from core.contract.modbus_device import RTU_SLAVE_IDS
from core.errors import UserError
from plc_emulator.modbus.device import Slave
from plc_emulator.modbus.functions import rtu_request_length

log = logging.getLogger(__name__)

MAX_FRAME_BYTES = 256


@dataclass(frozen=True)
class RtuLine:
    device: str
    baudrate: int = 19200
    parity: str = "E"
    stopbits: int = 1

    @property
    def silence_s(self) -> float:
        """Inter-frame silence that ends a frame: 3.5 characters, but never under 20 ms because USB adapters and
        pseudo-terminals deliver a frame in chunks with gaps of a few ms."""
        bits_per_char = 1 + 8 + (0 if self.parity == "N" else 1) + self.stopbits
        return max(3.5 * bits_per_char / self.baudrate, 0.02)

    @property
    def setting(self) -> str:
        return f"{self.baudrate} baud 8{self.parity}{self.stopbits}"


def parse_rtu_line(text: str) -> RtuLine:
    """DEVICE[,BAUD[,PARITY]] as on the emulator's command line."""
    parts = text.split(",")
    device = parts[0]
    if not device:
        raise UserError(f"--modbus-rtu {text!r}: expected DEVICE[,BAUD[,PARITY]], e.g. /dev/ttyUSB0,19200,E")
    try:
        baud = int(parts[1]) if len(parts) > 1 else 19200
    except ValueError:
        raise UserError(f"--modbus-rtu {text!r}: baud rate {parts[1]!r} is not a number") from None
    if baud <= 0:
        raise UserError(f"--modbus-rtu {text!r}: baud rate must be positive")
    parity = parts[2].upper() if len(parts) > 2 else "E"
    if parity not in ("N", "E", "O") or len(parts) > 3:
        raise UserError(f"--modbus-rtu {text!r}: parity must be N, E or O")
    return RtuLine(device, baud, parity)


def crc(data: bytes) -> bytes:
    """The CRC-16 of serial line v1.02 6.2.2, low byte first on the wire."""
    return FramerRTU.compute_CRC(data).to_bytes(2, "big")


def frame(unit: int, pdu: bytes) -> bytes:
    head = bytes([unit]) + pdu
    return head + crc(head)


def open_port(line: RtuLine) -> serial.Serial:
    """The port at the line's setting, or one UserError naming the device and the setting it refused."""
    try:
        return serial.Serial(line.device, line.baudrate, bytesize=8, parity=line.parity, stopbits=line.stopbits,
                             timeout=line.silence_s)
    except termios.error as exc:  # the port exists but refuses the setting (pyserial passes tcsetattr's error on)
        reason = exc.args[-1] if exc.args else exc
        hint = "; pseudo-terminals on some kernels take parity N only: DEVICE,BAUD,N" if line.parity != "N" else ""
        raise UserError(f"Modbus RTU {line.device}: the device refuses {line.setting} ({reason}){hint}") from None
    except (serial.SerialException, OSError, ValueError) as exc:
        raise UserError(f"Modbus RTU {line.device}: cannot open it at {line.setting}: {exc}") from None


class RtuServer:
    def __init__(self, slave: Slave, line: RtuLine) -> None:
        if slave.unit_id not in RTU_SLAVE_IDS:
            raise UserError(f"Modbus RTU {line.device}: unit id {slave.unit_id} is not a slave address (1..247)")
        self.slave, self.line = slave, line
        self._port = open_port(line)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="modbus-rtu", daemon=True)

    def start(self) -> RtuServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        self._port.close()

    def _run(self) -> None:
        buffer = bytearray()
        discarding = False  # after a bad CRC: until the line falls silent
        while not self._stop.is_set():
            try:
                chunk = self._port.read(max(1, self._port.in_waiting))
            except (serial.SerialException, OSError) as exc:
                log.warning("modbus rtu %s: %s; retrying", self.line.device, exc)
                time.sleep(0.5)
                continue
            if not chunk:  # line silence: the frame in hand, if any, has ended
                if buffer and not discarding:
                    self._frame_ended(bytes(buffer))
                buffer.clear()
                discarding = False
                continue
            if discarding:
                continue
            buffer += chunk
            while buffer:
                length = rtu_request_length(buffer)
                if not length or len(buffer) < length:
                    break
                request = bytes(buffer[:length])
                del buffer[:length]
                if crc(request[:-2]) != request[-2:]:
                    log.info("modbus rtu %s: CRC error; dropping the line's bytes until silence", self.line.device)
                    buffer.clear()
                    discarding = True
                    break
                self._serve(request)
            if len(buffer) > MAX_FRAME_BYTES:
                buffer.clear()
                discarding = True

    def _frame_ended(self, data: bytes) -> None:
        """Bytes ended by silence: a request whose length only silence tells (an unknown function), else a
        frame broken off."""
        if len(data) >= 4 and rtu_request_length(data) == 0 and crc(data[:-2]) == data[-2:]:
            self._serve(data)
        else:
            log.info("modbus rtu %s: dropped %d bytes of a frame broken by line silence", self.line.device, len(data))

    def _serve(self, request: bytes) -> None:
        unit, pdu = request[0], request[1:-2]
        plan = self.slave.plan(unit, pdu, rtu=True)
        if plan.delay_s:
            time.sleep(plan.delay_s)
        reply = self.slave.carry_out(plan, pdu)
        if reply is not None:
            self._port.write(frame(unit, reply))
