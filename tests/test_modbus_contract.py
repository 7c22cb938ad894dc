"""Contract tests generated from the point map, through the real Modbus TCP server, binding and host client.

Behind the binding is tests/plc_double.py (the runtime's bus-facing facade); the emulator-process
tests run the same contract against the real PlcRuntime.
"""

import pytest
from pymodbus.client import ModbusTcpClient

from core.contract.points import POINTS, point, raw_to_registers
from core.contract.vocabulary import Command, CommandResult, State
from host.bus import BusError, BusRefused, connect
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus_server import ModbusService
from tests.plc_double import PlcDouble


@pytest.fixture(params=["big"])
def served(request):
    plc = PlcDouble()
    binding = RuntimeBinding(plc, word_order=request.param)
    with ModbusService(binding, tcp=("127.0.0.1", 0)) as service:
        host, port = service.tcp_address
        raw = ModbusTcpClient(host, port=port, timeout=1, retries=0)
        raw.connect()
        yield plc, f"modbus-tcp://{host}:{port}", raw
        raw.close()


def _read(raw, p):
    method = {"coil": raw.read_coils, "discrete_input": raw.read_discrete_inputs, "input_register": raw.read_input_registers,
              "holding_register": raw.read_holding_registers}[p.table]
    return method(p.address, count=p.count, device_id=1)


@pytest.mark.parametrize("p", POINTS, ids=lambda p: p.name)
def test_every_point_is_readable(served, p):
    _, _, raw = served
    response = _read(raw, p)
    assert not response.isError(), response
    if p.constant is not None:
        assert response.registers == raw_to_registers(p, p.constant)


LIMITED = [p for p in POINTS if p.writable and p.raw_range and p.type != "bool"]


def _out_of_range(p):
    low, high = p.raw_range
    bits = 16 * p.count
    values = []
    if high < (1 << bits if p.type.startswith("u") else 1 << (bits - 1)) - 1:
        values.append(high + 1)
    if low > (0 if p.type.startswith("u") else -(1 << (bits - 1))):
        values.append(low - 1)
    return values


@pytest.mark.parametrize("p", [p for p in LIMITED if _out_of_range(p)], ids=lambda p: p.name)
def test_every_limited_point_refuses_out_of_range_with_03_and_keeps_its_value(served, p):
    plc, _, raw = served
    before = _read(raw, p).registers
    for bad in _out_of_range(p):
        response = raw.write_registers(p.address, raw_to_registers(p, bad), device_id=1)
        assert response.isError() and response.exception_code == 3, (p.name, bad)
    assert _read(raw, p).registers == before
    assert not plc.calls


def test_writes_to_gaps_half_32_bit_values_and_past_the_map_are_02(served):
    _, _, raw = served
    assert raw.write_register(20, 1, device_id=1).exception_code == 2  # gap between parameters and mask
    assert raw.write_register(point("job_id").address, 1, device_id=1).exception_code == 2
    assert raw.read_holding_registers(96, count=1, device_id=1).exception_code == 2
    assert raw.write_coil(3, True, device_id=1).exception_code == 2


def test_a_multi_write_with_one_bad_value_changes_nothing(served):
    plc, _, raw = served
    before = raw.read_holding_registers(10, count=3, device_id=1).registers
    # x_speed fine, y_speed over the double's axis limit (runtime refusal after a first parameter was applied)
    assert raw.write_registers(10, [1000, 25000, 1000], device_id=1).exception_code == 3
    assert raw.read_holding_registers(10, count=3, device_id=1).registers == before
    assert plc.status().parameters["x_speed_mm_s"] == before[0] / 10


def test_whole_job_over_modbus_tcp_with_the_host_client(served):
    plc, url, raw = served
    with connect(url) as client:
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_STATE
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
        status = client.read_status()
        assert status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == 1
        with pytest.raises(BusRefused) as refused:
            client.write_job(7, 5, 10, {0, 12, 50})  # cell 50 is past a 5x10 tray
        assert refused.value.code == 3
        assert client.submit_job(7, 5, 10, {0, 12, 49}) == CommandResult.ACCEPTED
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_BUSY
        for change in (lambda: client.write_job(8, 5, 10, {1}), lambda: client.set_parameters(x_speed=300)):
            with pytest.raises(BusRefused) as busy:
                change()
            assert busy.value.code == 6
        plc.finish(failed_cull={12})
        status = client.read_status()
        assert (status.job_id_active, status.cells_done, status.cull_failed) == (7, 3, 1)
        assert (status.x_mm, status.y_mm) == (pytest.approx(-12.34), pytest.approx(456.78))
        cells = client.read_cell_results()
        assert cells.done == {0, 12, 49} and cells.cull_failed == {12} and cells.ok == {0, 49}
        client.heartbeat()
        client.heartbeat()
        assert plc.heartbeats == [1, 2]
        assert plc.job["cull_mask"] == {0, 12, 49}


def test_command_and_seq_travel_in_one_request_and_a_repeated_seq_does_nothing(served):
    plc, _, raw = served
    raw.write_registers(0, [int(Command.HOME), 5], device_id=1)
    raw.write_registers(0, [int(Command.HOME), 5], device_id=1)
    assert [c for c in plc.calls if c[0] == "command"] == [("command", 5, Command.HOME)]
    assert raw.read_input_registers(5, count=2, device_id=1).registers == [5, int(CommandResult.ACCEPTED)]


def test_estop_coil_reaches_the_runtime(served):
    plc, url, _ = served
    with connect(url) as client:
        client.set_estop(True)
        assert client.read_status().state == State.ESTOP and client.read_estop()


def test_little_word_order_is_served_and_a_mismatched_host_is_told(tmp_path):
    plc = PlcDouble()
    with ModbusService(RuntimeBinding(plc, word_order="little"), tcp=("127.0.0.1", 0)) as service:
        host, port = service.tcp_address
        with pytest.raises(BusError, match="other word order"):
            connect(f"modbus-tcp://{host}:{port}")
        with connect(f"modbus-tcp://{host}:{port}?word_order=little") as client:
            client.write_job(70000, 5, 10, {3})
            assert plc.job["job_id"] == 70000
