"""Bus figures against `cullreplant emulator` as its own process (the real PlcRuntime over the bench world):
Modbus TCP round trip, job hand-over to acceptance (with and without a cull order), writing the longest cull order
(1024 entries: 9 Modbus requests, one segmented SDO), status polling rate, CANopen SDO latency, and the read
latency (median, p99, max) at speed factors 0, 1 and 10 with one client and with 20 clients polling at once.

The emulator runs at speed factor 20 to home and bring a tray to the work station and for the job hand-overs
(each hand-over is stopped with STOP, which leaves the tray at the work station for the next one), then at
factor 1 (real time, as on the line) for the latency and polling figures. CANopen runs over python-can's
`serial` interface through a socat pseudo-terminal pair, across the two processes (a pty does not simulate the
baud rate). The speed factor and the transports are named in the figures.
"""

from __future__ import annotations

import asyncio
import json
import os
import queue
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

from pymodbus.client import ModbusTcpClient

from core.config import load_config
from core.contract.vocabulary import Command, CommandResult, State
from host.bus import connect

ROOT = Path(__file__).resolve().parents[1]  # where the emulator process starts (a checkout, or site-packages)

FAST = 20.0
_AXES = load_config().axes
PARK_MM = {"x": _AXES.park_x_mm, "y": _AXES.park_y_mm, "z": 0.0}
LONGEST_ORDER = tuple(range(1024))  # entries only (no length written): the transport's cost of the largest order


def _ms(samples: list[float]) -> dict:
    samples = sorted(samples)
    return {"median": round(statistics.median(samples) * 1e3, 3), "p99": round(samples[int(0.99 * (len(samples) - 1))] * 1e3, 3)}


def _timed(action, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        started = time.perf_counter()
        action()
        out.append(time.perf_counter() - started)
    return out


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class _Rig:
    """socat pty pair + the emulator process; closed in reverse."""

    def __init__(self, folder: Path):
        self.modbus_port, self.lab_port = _port(), _port()
        self.procs: list[subprocess.Popen] = []
        self.can_end = ""
        args = ["--modbus-tcp", f"127.0.0.1:{self.modbus_port}", "--lab-http", f"127.0.0.1:{self.lab_port}",
                "--speed-factor", str(FAST)]
        if shutil.which("socat"):
            slave, self.can_end = str(folder / "can-slave"), str(folder / "can-master")
            self.procs.append(subprocess.Popen(["socat", f"pty,raw,echo=0,link={slave}", f"pty,raw,echo=0,link={self.can_end}"],
                                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            while not (os.path.exists(slave) and os.path.exists(self.can_end)):
                time.sleep(0.02)
            args += ["--canopen", f"serial:{slave},5"]
        self.errors = folder / "emulator.err"
        with self.errors.open("w") as errors:  # the PLC's watchdog waits for the wall clock too: its default suits 20x
            emulator = subprocess.Popen([sys.executable, "-m", "cullreplant", "emulator", *args], cwd=ROOT,
                                        stdout=subprocess.PIPE, stderr=errors, text=True)
        self.procs.append(emulator)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [lines.put(line) for line in emulator.stdout], daemon=True).start()
        try:
            while lines.get(timeout=60).strip() != "ready":
                pass
        except queue.Empty:
            self.close()
            raise RuntimeError(f"the emulator did not start: {self.errors.read_text()[-2000:]}") from None

    def speed(self, factor: float) -> None:
        request = urllib.request.Request(f"http://127.0.0.1:{self.lab_port}/lab/speed", method="POST",
                                         data=json.dumps({"speed_factor": factor}).encode(),
                                         headers={"Content-Type": "application/json"})
        urllib.request.urlopen(request, timeout=10).read()

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.terminate()
            proc.wait(10)


LATENCY_FACTORS = (0.0, 1.0, 10.0)
LATENCY_CLIENTS = (1, 20)
READ_10_HOLDING = struct.pack(">BHH", 3, 0, 10)


async def _poll(port: int, requests: int, samples: list[float]) -> None:
    """One Modbus TCP master of raw frames, one request outstanding at a time (as a PLC's or SCADA's poll)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    try:
        for tid in range(1, requests + 1):
            started = time.perf_counter()
            writer.write(struct.pack(">HHHB", tid, 0, len(READ_10_HOLDING) + 1, 1) + READ_10_HOLDING)
            head = await reader.readexactly(7)
            body = await reader.readexactly(struct.unpack_from(">H", head, 4)[0] - 1)
            samples.append(time.perf_counter() - started)
            if struct.unpack_from(">H", head)[0] != tid or body[0] != 3:
                raise RuntimeError(f"bad reply {head.hex()} {body.hex()}")
    finally:
        writer.close()


def _read_latency(port: int, clients: int, requests: int) -> dict:
    """Every client's every round trip (all clients at once, one asyncio loop in this process)."""
    samples: list[float] = []

    async def together() -> None:
        await asyncio.gather(*(_poll(port, requests, samples) for _ in range(clients)))

    started = time.perf_counter()
    asyncio.run(together())
    wall = time.perf_counter() - started
    figures = _ms(samples)
    return {**figures, "max": round(max(samples) * 1e3, 3), "reads_per_s": round(len(samples) / wall)}


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latency(rig, quick: bool = False) -> dict:
    """Read latency of 10 holding registers at each speed factor, one client and 20 at once; with the emulator's CPU
    time per read over what its scan loop takes alone (the figure the machine's other load disturbs least)."""
    out = {}
    emulator = rig.procs[-1].pid
    for factor in LATENCY_FACTORS:
        rig.speed(factor)
        time.sleep(0.5)  # the scan loop settles at its new pace
        cpu, started = _cpu_s(emulator), time.perf_counter()
        time.sleep(1.0)
        alone = (_cpu_s(emulator) - cpu) / (time.perf_counter() - started)
        for clients in LATENCY_CLIENTS:
            requests = (100 if quick else 1000) if clients == 1 else (20 if quick else 200)
            cpu, started = _cpu_s(emulator), time.perf_counter()
            figures = _read_latency(rig.modbus_port, clients, requests)
            extra = _cpu_s(emulator) - cpu - alone * (time.perf_counter() - started)
            figures["emulator_cpu_us_per_read"] = round(extra / (clients * requests) * 1e6, 1)
            out[f"factor_{factor:g}_clients_{clients}"] = figures
    return out


def _parked(status) -> bool:
    axes = PARK_MM
    return status.state == State.AUTO_WAIT_JOB and all(abs(getattr(status, f"{a}_mm") - axes[a]) < 0.5 for a in axes)


def _hand_overs(client, repeats: int, *, ordered: bool = False) -> list[float]:
    """Stage a job on the bench world's 5 x 10 tray (every third cell; the whole 64-register mask is written), with
    `ordered` the cells last first as its cull order, and start it, timed to the PLC's ACCEPTED; then STOP it (the
    tray stays at the work station for the next).

    The next job waits until the head is parked: a START_JOB while it parks after a stopped job makes the
    runtime's scan thread die (InterlockRefused from the sequencer's first XY move; reported to the PLC part)."""
    times = []
    for job_id in range(1, repeats + 1):
        client.wait_for(_parked, timeout_s=60)
        started = time.perf_counter()
        client.write_job(job_id, 5, 10, range(0, 50, 3))
        if ordered:
            client.write_order(range(48, -1, -3))
        result = client.send_command(Command.START_JOB)
        times.append(time.perf_counter() - started)
        if result != CommandResult.ACCEPTED:
            raise RuntimeError(f"job {job_id} refused: {result!r}")
        client.send_command(Command.STOP)
    return times


def run(quick: bool = False) -> dict:
    n = 200 if quick else 2000
    figures: dict = {"backend": "cullreplant emulator process (PlcRuntime + BenchWorld)", "latency_speed_factor": 1.0,
                     "handover_speed_factor": FAST}
    with tempfile.TemporaryDirectory() as folder:
        rig = _Rig(Path(folder))
        try:
            url = f"modbus-tcp://127.0.0.1:{rig.modbus_port}"
            with connect(url) as client:
                client.send_command(Command.HOME)
                client.wait_for(lambda s: s.state == State.IDLE, timeout_s=60)
                client.send_command(Command.AUTO_ON)
                job = _ms(_hand_overs(client, 10 if quick else 40))
                figures["job_submit_to_ack_median_ms"], figures["job_submit_to_ack_p99_ms"] = job["median"], job["p99"]
                job = _ms(_hand_overs(client, 10 if quick else 40, ordered=True))
                figures["job_with_order_submit_to_ack_median_ms"] = job["median"]
                figures["job_with_order_submit_to_ack_p99_ms"] = job["p99"]
                client.wait_for(lambda s: s.state == State.AUTO_WAIT_JOB, timeout_s=60)
                rig.speed(1.0)
                raw = ModbusTcpClient("127.0.0.1", port=rig.modbus_port, timeout=1, retries=0)
                raw.connect()
                read = _ms(_timed(lambda: raw.read_holding_registers(0, count=10, device_id=1), n))
                figures["modbus_tcp_read10_median_ms"], figures["modbus_tcp_read10_p99_ms"] = read["median"], read["p99"]
                raw.close()
                started, polls = time.perf_counter(), 0
                while time.perf_counter() - started < (0.5 if quick else 2.0):
                    client.read_status()
                    polls += 1
                figures["status_polls_per_s"] = round(polls / (time.perf_counter() - started))
                order = _ms(_timed(lambda: client.io.write({"cull_order": LONGEST_ORDER}), 10 if quick else 50))
                figures["modbus_tcp_order_1024_write_median_ms"] = order["median"]
            figures["read10_latency_ms"] = latency(rig, quick)
            if rig.can_end:
                with connect(f"canopen://serial/{rig.can_end}?node=5") as master:
                    sdo = _ms(_timed(lambda: master.io.node.sdo.upload(0x2103, 0), n // 4))
                    figures["canopen_sdo_read_median_ms"], figures["canopen_sdo_read_p99_ms"] = sdo["median"], sdo["p99"]
                    order = _ms(_timed(lambda: master.io.write({"cull_order": LONGEST_ORDER}), 3 if quick else 10))
                    figures["canopen_order_1024_write_median_ms"] = order["median"]
                figures["canopen_transport"] = "python-can serial over a socat pty pair (two processes)"
        except Exception as exc:
            raise RuntimeError(f"{exc}; emulator stderr: {rig.errors.read_text()[-2000:]}") from exc
        finally:
            rig.close()
    return figures


if __name__ == "__main__":  # the latency figures alone: python -m bench.bench_bus [--quick]
    with tempfile.TemporaryDirectory() as _folder:
        _rig = _Rig(Path(_folder))
        try:
            print(json.dumps(latency(_rig, "--quick" in sys.argv), indent=1))
        finally:
            _rig.close()
