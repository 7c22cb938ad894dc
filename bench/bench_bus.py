"""Bus figures on loopback: Modbus TCP round trip, job hand-over, status polling rate, CANopen SDO latency.

The servers, binding and host clients are the real ones; behind the binding stands the real
PlcRuntime when it is built, else the tests' runtime facade (tests/plc_double.py), which is named
in the figures ("backend") so they are never mistaken for each other.
"""

from __future__ import annotations

import statistics
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pymodbus.client import ModbusTcpClient  # noqa: E402

from core.contract.vocabulary import Command, State  # noqa: E402
from host.bus.canopen_master import CanopenIO  # noqa: E402
from host.bus.client import PlcClient  # noqa: E402
from host.bus.modbus import tcp_io  # noqa: E402
from plc_emulator.binding import RuntimeBinding  # noqa: E402
from plc_emulator.canopen_slave import CanopenSlave  # noqa: E402
from plc_emulator.modbus_server import ModbusService  # noqa: E402
from tests.plc_double import PlcDouble  # noqa: E402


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


def run(quick: bool = False) -> dict:
    n = 200 if quick else 2000
    plc = PlcDouble()
    figures: dict = {"backend": "tests/plc_double.py (runtime facade)"}
    with ModbusService(RuntimeBinding(plc), tcp=("127.0.0.1", 0)) as service:
        host, port = service.tcp_address
        raw = ModbusTcpClient(host, port=port, timeout=1, retries=0)
        raw.connect()
        read = _ms(_timed(lambda: raw.read_holding_registers(0, count=10, device_id=1), n))
        figures["modbus_tcp_read10_median_ms"], figures["modbus_tcp_read10_p99_ms"] = read["median"], read["p99"]
        raw.close()
        client = PlcClient(tcp_io(f"{host}:{port}"))
        client.send_command(Command.HOME)
        client.send_command(Command.AUTO_ON)

        def hand_over():
            plc._set(state=State.AUTO_WAIT_JOB)
            client.submit_job(7, 8, 16, range(0, 128, 3))

        job = _ms(_timed(hand_over, max(20, n // 20)))
        figures["job_submit_to_ack_median_ms"], figures["job_submit_to_ack_p99_ms"] = job["median"], job["p99"]
        started, polls = time.perf_counter(), 0
        while time.perf_counter() - started < (0.5 if quick else 2.0):
            client.read_status()
            polls += 1
        figures["status_polls_per_s"] = round(polls / (time.perf_counter() - started))
        client.close()
    channel = f"bench-{uuid.uuid4().hex[:6]}"
    with CanopenSlave(RuntimeBinding(PlcDouble()), interface="virtual", channel=channel, node_id=5):
        io = CanopenIO("virtual", channel, node=5)
        sdo = _ms(_timed(lambda: io.node.sdo.upload(0x2103, 0), n // 4))
        figures["canopen_sdo_read_median_ms"], figures["canopen_sdo_read_p99_ms"] = sdo["median"], sdo["p99"]
        io.close()
    figures["canopen_transport"] = "python-can virtual (in-process)"
    return figures
