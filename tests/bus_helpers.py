"""Real machines and transports for the bus tests: the PLC runtime over the bench world, the emulator as a
process, pseudo-terminal pairs through socat, free TCP ports.

What stands in for the outside world here is a test instrument (the bench world feeds trays, socat is the
serial cable); the PLC behind every bus test is the product's own PlcRuntime.
"""

from __future__ import annotations

import contextlib
import os
import queue
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from core.contract.vocabulary import State
from plc_emulator.virtual import fast_config

ROOT = Path(__file__).resolve().parents[1]
TRAY_AT_STATION_S = 120.0  # emulated seconds: home, then the bench world's first tray reaches the work station


def bench_plc(seed: int = 0, **overrides):
    """The real PlcRuntime over the real bench world at speed factor 0, not scanning: the test steps it
    (runtime.run_until) between bus requests, so every check is deterministic. Returns (runtime, world)."""
    from conveyor.world import BenchWorld
    from plc_emulator.runtime import PlcRuntime

    config = fast_config(**overrides)
    world = BenchWorld(config, None, seed=seed)
    return PlcRuntime(config, world, seed=seed), world


def until_state(runtime, *states: State, timeout_s: float = TRAY_AT_STATION_S) -> None:
    """Scan until the runtime is in one of `states` (emulated time), or fail naming where it is."""
    assert runtime.run_until(lambda r: r.state in states, timeout_s), (runtime.state, runtime.status().alarm_name,
                                                                         runtime.status().command_message)


@contextlib.contextmanager
def emulator_process(*args: str, folder: Path, config_toml: str = "", ready_s: float = 60.0):
    """`cullreplant emulator ARGS` as its own process (no lab server unless asked); yields the banner lines once it
    prints "ready", and stops it (SIGTERM) at the end."""
    command = [sys.executable, "-m", "cullreplant", "emulator", "--lab-http", "", *args]
    if config_toml:
        path = folder / "emulator.toml"
        path.write_text(config_toml)
        command += ["--config", str(path)]
    errors = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a chatty emulator must never block on it
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=errors, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: queue.Queue = queue.Queue()

    def read_stdout() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)  # the emulator has exited

    threading.Thread(target=read_stdout, daemon=True).start()
    try:
        banner: list[str] = []
        deadline = time.monotonic() + ready_s
        while not banner or banner[-1].strip() != "ready":
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                line = None
            if line is not None:
                banner.append(line)
            else:
                proc.kill()
                proc.wait(5)
                errors.seek(0)
                raise AssertionError(f"emulator did not start: {banner} {errors.read()[-2000:]}") from None
        yield banner
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        errors.close()


def eventually(predicate, timeout_s: float = 5.0, poll_s: float = 0.01) -> bool:
    """Wall-clock wait for something another thread or process does (never a timing assertion)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


@contextlib.contextmanager
def pty_pair(folder):
    """Two linked serial devices (socat pty pair): a null-modem cable in software."""
    if shutil.which("socat") is None:
        pytest.skip("socat is not installed (make test installs it)")
    a, b = str(folder / "ttyA"), str(folder / "ttyB")
    proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 5
        while not (os.path.exists(a) and os.path.exists(b)):
            if time.monotonic() > deadline:
                raise RuntimeError("socat did not create the pty pair")
            time.sleep(0.02)
        yield a, b
    finally:
        proc.terminate()
        proc.wait(5)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# ---- raw Modbus frames: no Modbus library on the client side ----------------------------------------


class RawTcp:
    """A Modbus TCP master made of a socket and struct: MBAP frames out, (unit, PDU) replies back."""

    def __init__(self, address, timeout_s: float = 2.0):
        self.sock = socket.create_connection(address, timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buffer = b""
        self._tid = 0

    def frame(self, pdu: bytes, unit: int = 1, tid: int | None = None) -> bytes:
        if tid is None:
            self._tid = (self._tid + 1) & 0xFFFF
            tid = self._tid
        return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu

    def receive(self) -> tuple[int, int, bytes]:
        """One reply: (transaction id, unit, PDU); raises ConnectionError if the server closed the connection."""
        while True:
            if len(self._buffer) >= 7:
                tid, protocol, length, unit = struct.unpack_from(">HHHB", self._buffer)
                assert protocol == 0 and 2 <= length <= 254, f"malformed MBAP header {self._buffer[:7].hex()}"
                if len(self._buffer) >= 6 + length:
                    pdu, self._buffer = self._buffer[7:6 + length], self._buffer[6 + length:]
                    return tid, unit, pdu
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("the server closed the connection")
            self._buffer += data

    def ask(self, pdu: bytes, unit: int = 1) -> bytes:
        self.sock.sendall(self.frame(pdu, unit))
        tid, reply_unit, reply = self.receive()
        assert (tid, reply_unit) == (self._tid, unit), "reply to another request"
        return reply

    def close(self) -> None:
        self.sock.close()


class RawRtu:
    """A Modbus RTU master made of pyserial and the CRC: frames out, reply PDUs back (None: no reply)."""

    def __init__(self, device: str, baudrate: int = 19200, timeout_s: float = 0.3):
        import serial

        self.line = serial.Serial(device, baudrate, timeout=timeout_s)

    def send(self, pdu: bytes, unit: int = 1) -> None:
        from plc_emulator.modbus.rtu import frame

        self.line.write(frame(unit, pdu))

    def receive(self, unit: int = 1) -> bytes | None:
        """The next reply frame's PDU (its CRC and unit checked), by the length its function code gives."""
        from plc_emulator.modbus.rtu import crc

        head = self.line.read(2)
        if not head:
            return None
        assert len(head) == 2 and head[0] == unit, f"reply from unit {head[0]}, expected {unit}: {head.hex()}"
        code = head[1]
        if code & 0x80:
            rest_length = 3
        elif code in (0x05, 0x06, 0x0F, 0x10):
            rest_length = 6
        elif code == 0x2B:
            rest = self.line.read(6)
            body = rest
            for _ in range(rest[5]):
                object_head = self.line.read(2)
                body += object_head + self.line.read(object_head[1])
            tail = self.line.read(2)
            frame = head + body + tail
            assert crc(frame[:-2]) == frame[-2:], f"bad CRC in {frame.hex()}"
            return frame[1:-2]
        else:
            count = self.line.read(1)
            rest_length = count[0] + 2
            head += count
        rest = self.line.read(rest_length)
        frame = head + rest
        assert len(rest) == rest_length and crc(frame[:-2]) == frame[-2:], f"incomplete or bad frame {frame.hex()}"
        return frame[1:-2]

    def ask(self, pdu: bytes, unit: int = 1) -> bytes | None:
        self.line.reset_input_buffer()
        self.send(pdu, unit)
        return self.receive(unit)

    def close(self) -> None:
        self.line.close()
