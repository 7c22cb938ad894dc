"""The bus while the scan loop runs flat out (speed factor 0): the real PlcRuntime scanning in its own thread over the
real bench world, the real Modbus server with the emulator's read sharing, raw-frame clients (issue 17, finding 7).

No timing assertion: these tests prove that every request is answered, and answered right, while the loop scans flat
out. The clients wait 5 s, ten times the host's default timeout, so that a shared, loaded machine does not read as a
lost reply (the read-your-write test timed out once at 0.5 s on a fresh clone beside the vision tests); how fast the
answers come is bench/bench_bus.py's figure.
"""

from __future__ import annotations

import struct
import threading

import pytest
from bus_helpers import RawTcp, bench_plc, eventually

from core.contract.points import point
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus.read_cache import CachedReads
from plc_emulator.modbus_server import ModbusService

CLIENT_TIMEOUT_S = 5.0
HEARTBEAT = point("plc_heartbeat").address
ROWS = point("tray_rows").address


@pytest.fixture
def scanning():
    runtime, _ = bench_plc()  # factor 0
    runtime.start()
    binding = RuntimeBinding(runtime)
    try:
        with ModbusService(binding, tcp=("127.0.0.1", 0), scan_stamp=runtime.status) as service:
            yield runtime, service
    finally:
        runtime.stop()


def test_twenty_masters_polling_a_factor_0_scan_loop_are_all_answered(scanning):
    runtime, service = scanning
    failures: list[BaseException] = []
    heartbeats: list[int] = []

    def master() -> None:
        try:
            client = RawTcp(service.tcp_address, timeout_s=CLIENT_TIMEOUT_S)
            for _ in range(100):
                reply = client.ask(struct.pack(">BHH", 4, HEARTBEAT, 1))
                assert reply[:2] == bytes([4, 2])
                heartbeats.append(struct.unpack(">H", reply[2:])[0])
            client.close()
        except BaseException as exc:  # reported below, with the others
            failures.append(exc)

    threads = [threading.Thread(target=master) for _ in range(20)]
    scans_before = runtime.clock.scans
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not failures, failures[:3]
    assert len(heartbeats) == 2000
    assert runtime.clock.scans > scans_before and len(set(heartbeats)) > 1, "the image did not follow the scans"


def test_a_master_reads_back_what_it_wrote_while_the_loop_scans(scanning):
    _, service = scanning
    client = RawTcp(service.tcp_address, timeout_s=CLIENT_TIMEOUT_S)
    for k in range(200):
        rows = 1 + k % 40
        assert client.ask(struct.pack(">BHH", 6, ROWS, rows)) == struct.pack(">BHH", 6, ROWS, rows)
        assert client.ask(struct.pack(">BHH", 3, ROWS, 1)) == bytes([3, 2]) + struct.pack(">H", rows)
    client.close()


def test_the_published_status_follows_the_scan_and_the_writes():
    runtime, _ = bench_plc()
    assert runtime.status() is not runtime.status(), "not scanning: a fresh status every time"
    runtime.start()
    try:
        assert eventually(lambda: runtime.status() is runtime.status())  # one published object per scan
        first = runtime.status()
        assert eventually(lambda: runtime.status().plc_heartbeat != first.plc_heartbeat)
        runtime.set_parameter("picking_depth_mm", 21.5)
        assert runtime.status().parameters["picking_depth_mm"] == 21.5  # published by the write itself
    finally:
        runtime.stop()
    assert runtime.status() is not runtime.status()


class CountingBank:
    def __init__(self):
        self.reads, self.writes = 0, []

    def read(self, table, address, count):
        self.reads += 1
        return [self.reads] * count

    def write(self, table, address, values):
        self.writes.append((table, address, values))


def test_reads_are_shared_within_one_stamp_and_forgotten_on_a_write_or_a_new_stamp():
    bank, stamp = CountingBank(), [object()]
    cached = CachedReads(bank, lambda: stamp[0])
    assert cached.read("input_register", 0, 2) == cached.read("input_register", 0, 2) == [1, 1]
    assert cached.read("input_register", 1, 2) == [2, 2]  # another block: read once itself
    cached.write("holding_register", 6, [5])
    assert bank.writes == [("holding_register", 6, [5])]
    assert cached.read("input_register", 0, 2) == [3, 3]
    stamp[0] = object()
    assert cached.read("input_register", 0, 2) == [4, 4]


def test_an_rtu_port_that_refuses_its_setting_ends_the_emulator_with_one_line(cli):
    """Finding 6: the documented 8E1 on a port that refused it ended the emulator with a traceback."""
    result = cli("emulator", "--no-modbus-tcp", "--lab-http", "", "--modbus-rtu", "/dev/null,19200,E")
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert "Modbus RTU /dev/null" in lines[0] and "19200 baud 8E1" in lines[0] and "Traceback" not in result.stderr
