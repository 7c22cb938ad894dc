"""The Modbus servers' plumbing: each pymodbus weakness a PLC cannot have, fixed and tested over real sockets and a
real pseudo-terminal pair, serving the real binding onto the real PlcRuntime (not scanning: nothing here moves).
"""

import socket
import struct
import time

import pytest
import serial
from bus_helpers import bench_plc, eventually, pty_pair
from pymodbus.client import ModbusTcpClient
from pymodbus.framer import FramerRTU

from core.contract.points import WORD_ORDER_PROBE, point, table_size
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus_server import ModbusService, RtuLine, parse_rtu_line

ROWS = point("tray_rows").address
PROBE = [WORD_ORDER_PROBE >> 16, WORD_ORDER_PROBE & 0xFFFF]


def plc_binding():
    runtime, _ = bench_plc()
    return RuntimeBinding(runtime)


@pytest.fixture
def tcp():
    binding = plc_binding()
    with ModbusService(binding, tcp=("127.0.0.1", 0), unit_id=1) as service:
        client = ModbusTcpClient(service.tcp_address[0], port=service.tcp_address[1], timeout=1, retries=0)
        client.connect()
        yield binding, service, client
        client.close()


def test_exceptions_02_and_03_and_a_refused_write_changes_nothing(tcp):
    binding, _, client = tcp
    assert not client.write_registers(ROWS, [5, 10], device_id=1).isError()
    assert client.write_registers(ROWS, [9, 65], device_id=1).exception_code == 3  # 65 columns: over the map's 64
    end = table_size("input_register")
    assert client.read_input_registers(end - 6, count=10, device_id=1).exception_code == 2  # past the map
    assert client.read_holding_registers(ROWS, count=2, device_id=1).registers == [5, 10]
    assert (binding.read_point("tray_rows"), binding.read_point("tray_cols")) == (5, 10)


def test_fc05_and_fc06_replies_echo_the_request(tcp):
    binding, _, client = tcp
    reply = client.write_register(ROWS, 12, device_id=1)
    assert (reply.address, reply.registers) == (ROWS, [12])
    reply = client.write_coil(0, True, device_id=1)  # the software e-stop
    assert (reply.address, reply.bits[0]) == (0, True)
    assert client.read_coils(0, count=1, device_id=1).bits[0] is True
    assert binding.runtime.status().estop_coil
    inputs = binding.runtime.status().inputs
    bits = client.read_discrete_inputs(0, count=9, device_id=1).bits[:9]
    assert bits == [inputs.sensor1, inputs.sensor2, inputs.estop_input, inputs.x_home, inputs.y_home, inputs.z_home,
                    inputs.jaw_gripping, inputs.supply_present, inputs.belt_moving]


def _mbap_read(tid, unit, address, count):
    return struct.pack(">HHHBBHH", tid, 0, 6, unit, 4, address, count)


def test_several_requests_in_one_tcp_segment_are_all_answered_in_order(tcp):
    binding, service, _ = tcp
    with socket.create_connection(service.tcp_address, timeout=2) as sock:
        sock.sendall(b"".join(_mbap_read(tid, 1, tid - 1, 2) for tid in (1, 2, 3)))  # input registers 0-1, 1-2, 2-3
        data = b""
        while len(data) < 3 * 13:
            data += sock.recv(1024)
    replies = [struct.unpack(">HHHBBBHH", data[k:k + 13]) for k in range(0, 39, 13)]
    expected = [tuple(binding.read("input_register", tid - 1, 2)) for tid in (1, 2, 3)]
    assert expected[0] == tuple(PROBE)
    assert [(r[0], (r[6], r[7])) for r in replies] == list(zip((1, 2, 3), expected, strict=True))


def test_tcp_answers_its_unit_and_0_and_255_and_refuses_others_with_0b(tcp):
    _, _, client = tcp
    for unit in (1, 0, 255):
        assert client.read_input_registers(0, count=2, device_id=unit).registers == PROBE
    assert client.read_input_registers(0, count=2, device_id=9).exception_code == 0x0B


def _rtu(unit, pdu):
    frame = bytes([unit]) + pdu
    return frame + FramerRTU.compute_CRC(frame).to_bytes(2, "big")


@pytest.fixture
def rtu(tmp_path):
    with pty_pair(tmp_path) as (server_end, client_end):
        binding = plc_binding()
        with ModbusService(binding, rtu=RtuLine(server_end, 19200, "N"), unit_id=3):
            with serial.Serial(client_end, 19200, timeout=0.3) as line:
                yield binding, line


PROBE_REPLY = bytes([4, 4]) + struct.pack(">HH", *PROBE)


def test_rtu_stays_silent_for_other_units_and_serves_its_own(rtu):
    _, line = rtu
    read = bytes([4, 0, 0, 0, 2])
    line.write(_rtu(2, read))
    assert line.read(9) == b""
    line.write(_rtu(3, read))
    assert line.read(9) == _rtu(3, PROBE_REPLY)


def test_rtu_frame_broken_by_line_silence_is_dropped_and_the_next_served(rtu):
    _, line = rtu
    read = bytes([4, 0, 0, 0, 2])
    line.write(_rtu(3, read)[:4])
    time.sleep(0.1)  # far more than 3.5 characters of silence
    line.write(_rtu(3, read))
    assert line.read(9) == _rtu(3, PROBE_REPLY)


def test_rtu_broadcast_writes_without_reply(rtu):
    binding, line = rtu
    line.write(_rtu(0, bytes([6, 0, ROWS, 0, 9])))
    assert line.read(8) == b""
    assert eventually(lambda: binding.read_point("tray_rows") == 9)


def test_a_taken_port_is_one_clear_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(Exception, match=f"Modbus TCP 127.0.0.1:{port}: cannot listen: port already in use"):
            ModbusService(plc_binding(), tcp=("127.0.0.1", port)).start()


def test_rtu_line_text():
    assert parse_rtu_line("/dev/ttyUSB0") == RtuLine("/dev/ttyUSB0", 19200, "E")
    assert parse_rtu_line("/dev/ttyS1,115200,n") == RtuLine("/dev/ttyS1", 115200, "N")
    with pytest.raises(Exception, match="parity must be N, E or O"):
        parse_rtu_line("/dev/ttyS1,9600,X")
