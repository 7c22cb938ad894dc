"""The Modbus servers' plumbing over a register bank: each pymodbus weakness a PLC cannot have, fixed and tested.

The bank here is a plain table (the point binding has its own tests): what is under test is the
server, over real sockets and a real pseudo-terminal pair.
"""

import socket
import struct
import time

import pytest
import serial
from pymodbus.client import ModbusTcpClient
from pymodbus.framer import FramerRTU

from plc_emulator.binding import Refusal
from plc_emulator.modbus_server import ModbusService, RtuLine, parse_rtu_line
from tests.bus_helpers import pty_pair


class TableBank:
    """Registers in lists; holding 6 refuses values over 40 (03), holding 7 is busy (06)."""

    def __init__(self):
        self.tables = {"holding_register": [0] * 96, "input_register": list(range(256)), "coil": [0], "discrete_input": [1, 0, 1] + [0] * 6}
        self.writes = []

    def read(self, table, address, count):
        if address + count > len(self.tables[table]):
            raise Refusal("illegal_address", "outside")
        return self.tables[table][address:address + count]

    def write(self, table, address, values):
        if table == "holding_register" and address <= 6 < address + len(values) and values[6 - address] > 40:
            raise Refusal("illegal_value", "too many rows")
        if table == "holding_register" and address <= 7 < address + len(values):
            raise Refusal("busy", "job running")
        self.writes.append((table, address, list(values)))
        self.tables[table][address:address + len(values)] = values


@pytest.fixture
def tcp():
    bank = TableBank()
    with ModbusService(bank, tcp=("127.0.0.1", 0), unit_id=1) as service:
        client = ModbusTcpClient(service.tcp_address[0], port=service.tcp_address[1], timeout=1, retries=0)
        client.connect()
        yield bank, service, client
        client.close()


def test_exceptions_02_03_06_and_a_refused_write_changes_nothing(tcp):
    bank, _, client = tcp
    client.write_registers(4, [5, 6], device_id=1)
    assert client.write_registers(5, [9, 41], device_id=1).exception_code == 3
    assert client.write_register(7, 1, device_id=1).exception_code == 6
    assert client.read_input_registers(250, count=10, device_id=1).exception_code == 2
    assert client.read_holding_registers(4, count=2, device_id=1).registers == [5, 6]
    assert bank.writes == [("holding_register", 4, [5, 6])]


def test_fc05_and_fc06_replies_echo_the_request(tcp):
    _, _, client = tcp
    reply = client.write_register(6, 12, device_id=1)
    assert (reply.address, reply.registers) == (6, [12])
    reply = client.write_coil(0, True, device_id=1)
    assert (reply.address, reply.bits[0]) == (0, True)
    assert client.read_coils(0, count=1, device_id=1).bits[0] is True
    assert client.read_discrete_inputs(0, count=3, device_id=1).bits[:3] == [True, False, True]


def _mbap_read(tid, unit, address, count):
    return struct.pack(">HHHBBHH", tid, 0, 6, unit, 4, address, count)


def test_several_requests_in_one_tcp_segment_are_all_answered_in_order(tcp):
    _, service, _ = tcp
    with socket.create_connection(service.tcp_address, timeout=2) as sock:
        sock.sendall(b"".join(_mbap_read(tid, 1, tid, 2) for tid in (1, 2, 3)))
        data = b""
        while len(data) < 3 * 13:
            data += sock.recv(1024)
    replies = [struct.unpack(">HHHBBBHH", data[k:k + 13]) for k in range(0, 39, 13)]
    assert [(r[0], r[6], r[7]) for r in replies] == [(1, 1, 2), (2, 2, 3), (3, 3, 4)]


def test_tcp_answers_its_unit_and_0_and_255_and_refuses_others_with_0b(tcp):
    _, _, client = tcp
    for unit in (1, 0, 255):
        assert client.read_input_registers(3, count=1, device_id=unit).registers == [3]
    assert client.read_input_registers(3, count=1, device_id=9).exception_code == 0x0B


def _rtu(unit, pdu):
    frame = bytes([unit]) + pdu
    return frame + FramerRTU.compute_CRC(frame).to_bytes(2, "big")


@pytest.fixture
def rtu(tmp_path):
    with pty_pair(tmp_path) as (server_end, client_end):
        bank = TableBank()
        with ModbusService(bank, rtu=RtuLine(server_end, 19200, "N"), unit_id=3):
            with serial.Serial(client_end, 19200, timeout=0.3) as line:
                yield bank, line


def test_rtu_stays_silent_for_other_units_and_serves_its_own(rtu):
    _, line = rtu
    read = bytes([4, 0, 0, 0, 2])
    line.write(_rtu(2, read))
    assert line.read(9) == b""
    line.write(_rtu(3, read))
    assert line.read(9) == _rtu(3, bytes([4, 4, 0, 0, 0, 1]))


def test_rtu_frame_broken_by_line_silence_is_dropped_and_the_next_served(rtu):
    _, line = rtu
    read = bytes([4, 0, 0, 0, 2])
    line.write(_rtu(3, read)[:4])
    time.sleep(0.1)  # far more than 3.5 characters of silence
    line.write(_rtu(3, read))
    assert line.read(9) == _rtu(3, bytes([4, 4, 0, 0, 0, 1]))


def test_rtu_broadcast_writes_without_reply(rtu):
    bank, line = rtu
    line.write(_rtu(0, bytes([6, 0, 5, 0, 9])))
    assert line.read(8) == b""
    assert bank.tables["holding_register"][5] == 9


def test_a_taken_port_is_one_clear_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(Exception, match=f"Modbus TCP 127.0.0.1:{port}: cannot listen: port already in use"):
            ModbusService(TableBank(), tcp=("127.0.0.1", port)).start()


def test_rtu_line_text():
    assert parse_rtu_line("/dev/ttyUSB0") == RtuLine("/dev/ttyUSB0", 19200, "E")
    assert parse_rtu_line("/dev/ttyS1,115200,n") == RtuLine("/dev/ttyS1", 115200, "N")
    with pytest.raises(Exception, match="parity must be N, E or O"):
        parse_rtu_line("/dev/ttyS1,9600,X")
