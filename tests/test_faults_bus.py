"""Slow and dropped bus replies, as the bench injects them, on the real transports: a Modbus TCP socket, an RTU line
over a pty pair, CANopen SDO over python-can's virtual bus, each serving the real binding onto the real PlcRuntime
(stepped by the test: nothing here depends on the scan loop). A dropped reply must be carried out and never sent;
a slowed one must arrive no earlier than its delay; the request after either must be answered.
"""

import socket
import struct
import time
import uuid

import pytest
import serial
from bus_helpers import bench_plc, pty_pair
from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException
from pymodbus.framer import FramerRTU

from core.contract.points import CONTRACT_VERSION, point
from core.contract.vocabulary import Command, CommandResult
from host.bus import BusTimeout, connect
from host.bus.canopen_master import CanopenIO
from host.bus.client import PlcClient
from plc_emulator.binding import RuntimeBinding
from plc_emulator.canopen_slave import CanopenSlave
from plc_emulator.modbus_server import ModbusService, RtuLine

ROWS = point("tray_rows").address
SILENCE_S = 0.4  # how long a test listens for a reply that must not come


@pytest.fixture
def tcp():
    runtime, _ = bench_plc()
    binding = RuntimeBinding(runtime)
    with ModbusService(binding, tcp=("127.0.0.1", 0), faults=runtime.faults) as service:
        yield runtime, binding, service.tcp_address


def _mbap(tid: int, pdu: bytes, unit: int = 1) -> bytes:
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


def test_a_dropped_tcp_reply_is_carried_out_never_sent_and_the_next_request_is_answered(tcp):
    runtime, binding, address = tcp
    runtime.faults.drop_bus_replies(count=1)
    with socket.create_connection(address, timeout=SILENCE_S) as sock:
        sock.sendall(_mbap(1, struct.pack(">BHH", 6, ROWS, 7)))  # FC06 tray_rows = 7
        with pytest.raises(socket.timeout):
            sock.recv(64)
        assert binding.read_point("tray_rows") == 7  # the write landed; only its answer was lost
        sock.sendall(_mbap(2, struct.pack(">BHH", 3, ROWS, 1)))
        assert sock.recv(64) == _mbap(2, bytes([3, 2, 0, 7]))
    assert runtime.faults.replies_dropped == 1


def test_a_pymodbus_client_times_out_on_a_dropped_reply_then_reads_again(tcp):
    runtime, _, (host, port) = tcp
    client = ModbusTcpClient(host, port=port, timeout=SILENCE_S, retries=0)
    assert client.connect()
    try:
        runtime.faults.drop_bus_replies(count=1)
        with pytest.raises(ModbusException):
            client.read_holding_registers(ROWS, count=2, device_id=1)
        client.connect()  # a no-op if the client kept the connection
        reply = client.read_holding_registers(ROWS, count=2, device_id=1)
        assert not reply.isError() and len(reply.registers) == 2
    finally:
        client.close()


def test_a_slowed_tcp_reply_arrives_after_its_delay(tcp):
    runtime, binding, (host, port) = tcp
    binding.write("holding_register", ROWS, [6])
    runtime.faults.slow_bus(0.3)
    client = ModbusTcpClient(host, port=port, timeout=5, retries=0)
    assert client.connect()
    try:
        started = time.monotonic()
        reply = client.read_holding_registers(ROWS, count=1, device_id=1)
        assert time.monotonic() - started >= 0.3
        assert reply.registers == [6]
    finally:
        client.close()
    assert runtime.faults.replies_delayed >= 1


def test_the_host_client_rides_through_a_dropped_read_and_a_dropped_command_reply(tcp):
    runtime, _, (host, port) = tcp
    with connect(f"modbus-tcp://{host}:{port}?timeout_s=0.3&retries=2") as client:
        runtime.faults.drop_bus_replies(count=1)
        assert client.read_status().state == runtime.status().state  # retried after the timeout, reconnected
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        acks = runtime.status().command_ack_seq
        runtime.faults.drop_bus_replies(count=1)  # the reply to the command write is lost: the echo tells
        assert client.send_command(Command.STOP) == runtime.status().command_result
        assert runtime.status().command_ack_seq == acks + 1  # carried out once, never sent twice
    assert runtime.faults.replies_dropped == 2


def _rtu(unit: int, pdu: bytes) -> bytes:
    frame = bytes([unit]) + pdu
    return frame + FramerRTU.compute_CRC(frame).to_bytes(2, "big")


def test_a_dropped_rtu_reply_never_reaches_the_line_and_a_slowed_one_comes_late(tmp_path):
    runtime, _ = bench_plc()
    binding = RuntimeBinding(runtime)
    with pty_pair(tmp_path) as (server_end, client_end), \
            ModbusService(binding, rtu=RtuLine(server_end, 19200, "N"), faults=runtime.faults), \
            serial.Serial(client_end, 19200, timeout=SILENCE_S) as line:
        runtime.faults.drop_bus_replies(count=1)
        line.write(_rtu(1, struct.pack(">BHH", 6, ROWS, 9)))
        assert line.read(8) == b""
        assert binding.read_point("tray_rows") == 9
        line.write(_rtu(1, struct.pack(">BHH", 3, ROWS, 1)))
        assert line.read(7) == _rtu(1, bytes([3, 2, 0, 9]))
        runtime.faults.slow_bus(0.3)
        line.timeout = 3
        started = time.monotonic()
        line.write(_rtu(1, struct.pack(">BHH", 3, ROWS, 1)))
        assert line.read(7) == _rtu(1, bytes([3, 2, 0, 9]))
        assert time.monotonic() - started >= 0.3


@pytest.fixture
def can_bus():
    channel = f"f-{uuid.uuid4().hex[:8]}"
    runtime, _ = bench_plc()
    slave = CanopenSlave(RuntimeBinding(runtime), interface="virtual", channel=channel, node_id=5,
                         faults=runtime.faults).start()
    io = CanopenIO("virtual", channel, node=5, heartbeat_s=0.05, timeout_s=SILENCE_S, retries=0)
    client = PlcClient(io)
    yield runtime, client
    client.close()
    slave.stop()


def test_a_dropped_sdo_response_is_an_sdo_timeout_in_the_master_and_the_next_is_answered(can_bus):
    runtime, client = can_bus
    runtime.faults.drop_bus_replies(count=1)
    with pytest.raises(BusTimeout, match="no answer"):
        client.io.write({"tray_rows": 8})
    assert runtime.faults.replies_dropped == 1
    assert client.read_points(["tray_rows"])["tray_rows"] == 8  # the download was carried out; the next is answered


def test_a_slowed_sdo_response_arrives_after_its_delay(can_bus):
    runtime, client = can_bus
    runtime.faults.slow_bus(0.2)
    started = time.monotonic()
    assert client.read_points(["contract_version"])["contract_version"] == CONTRACT_VERSION
    assert time.monotonic() - started >= 0.2
