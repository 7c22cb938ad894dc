"""Contract tests generated from the point map, through the real Modbus TCP server and binding onto the real
PlcRuntime, with the real bench world as its plant (it feeds trays in auto).

The runtime does not scan on its own here: the test steps it (emulated time) between bus requests, so
progress mid-job, refusals and the watchdog are checked deterministically. The emulator-process and
peer tests run the same contract with the scan loop in its own process.
"""

import time

import pytest
from bus_helpers import bench_plc, until_state
from pymodbus.client import ModbusTcpClient

from core.contract.points import MAX_READ_REGISTERS, MAX_WRITE_REGISTERS, POINTS, point, raw_to_registers, table_size
from core.contract.vocabulary import CellResult, Command, CommandResult, State
from host.bus import BusError, BusRefused, connect
from plc_emulator.binding import PARAMETERS, RuntimeBinding
from plc_emulator.modbus_server import ModbusService
from plc_emulator.parameters import PARAMETERS as RUNTIME_PARAMETERS
from plc_emulator.virtual import work_order

Y_MAX_SPEED_MM_S = 1500.0  # below the map's 3000 mm/s: the runtime's own limit must give 03 too


class Served:
    def __init__(self, word_order="big", **overrides):
        self.rt, self.world = bench_plc(**overrides)
        self.service = ModbusService(RuntimeBinding(self.rt, word_order=word_order), tcp=("127.0.0.1", 0)).start()
        host, port = self.service.tcp_address
        self.url = f"modbus-tcp://{host}:{port}"
        self.raw = ModbusTcpClient(host, port=port, timeout=2, retries=0)
        self.raw.connect()

    def close(self):
        self.raw.close()
        self.service.stop()

    def read(self, p):
        """A point's registers (an array's first request's worth: it takes several)."""
        method = {"coil": self.raw.read_coils, "discrete_input": self.raw.read_discrete_inputs,
                  "input_register": self.raw.read_input_registers, "holding_register": self.raw.read_holding_registers}
        return method[p.table](p.address, count=min(p.count, MAX_READ_REGISTERS), device_id=1)

    def at_work_station(self, client):
        """HOME, AUTO_ON and let the bench world bring a tray to the work station."""
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        until_state(self.rt, State.IDLE)
        assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
        until_state(self.rt, State.AUTO_WAIT_JOB)


@pytest.fixture
def served():
    s = Served(axes={"y": {"max_speed_mm_s": Y_MAX_SPEED_MM_S}})
    yield s
    s.close()


@pytest.mark.parametrize("p", POINTS, ids=lambda p: p.name)
def test_every_point_is_readable(served, p):
    response = served.read(p)
    assert not response.isError(), response
    if p.constant is not None:
        assert response.registers == raw_to_registers(p, p.constant)


def test_parameters_read_what_the_runtime_has_in_force(served):
    with connect(served.url) as client:
        read = client.read_parameters()
    in_force = served.rt.status().parameters
    assert read and all(read[name] == pytest.approx(in_force[name]) for name in read)


LIMITED = [p for p in POINTS if p.writable and p.raw_range and p.type != "bool" and not p.is_array]


def _out_of_range(p):
    """Raw values just outside the map's range that the register can still carry."""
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
    before, parameters = served.read(p).registers, served.rt.status().parameters
    for bad in _out_of_range(p):
        response = served.raw.write_registers(p.address, raw_to_registers(p, bad), device_id=1)
        assert response.isError() and response.exception_code == 3, (p.name, bad)
    assert served.read(p).registers == before
    assert served.rt.status().parameters == parameters


def _beyond_the_runtime(config):
    """Parameter points whose runtime limit (from the machine's configuration) is tighter than the map's."""
    cases = []
    for name, param in PARAMETERS.items():
        p, limits = point(name), RUNTIME_PARAMETERS[param]
        high_raw = p.to_raw(limits.high(config)) + 1
        if high_raw <= p.raw_range[1]:
            cases.append((name, high_raw))
        low_raw = p.to_raw(limits.low(config)) - 1
        if low_raw >= p.raw_range[0]:
            cases.append((name, low_raw))
    return cases


def test_values_within_the_map_but_beyond_the_machine_are_03_from_the_runtime(served):
    cases = _beyond_the_runtime(served.rt.config)
    assert {name for name, _ in cases} >= {"y_speed", "jog_distance"}
    parameters = served.rt.status().parameters
    for name, raw in cases:
        p = point(name)
        response = served.raw.write_registers(p.address, raw_to_registers(p, raw), device_id=1)
        assert response.isError() and response.exception_code == 3, (name, raw)
    assert served.rt.status().parameters == parameters


def test_writes_to_gaps_half_32_bit_values_read_only_tables_and_past_the_map_are_02(served):
    raw = served.raw
    assert raw.write_register(20, 1, device_id=1).exception_code == 2  # gap between parameters and mask
    assert raw.write_register(point("job_id").address, 1, device_id=1).exception_code == 2  # half of a u32
    assert raw.read_holding_registers(table_size("holding_register"), count=1, device_id=1).exception_code == 2
    assert raw.write_coil(3, True, device_id=1).exception_code == 2
    assert raw.read_input_registers(table_size("input_register") - 6, count=10, device_id=1).exception_code == 2


def test_a_request_refused_part_way_changes_nothing(served):
    raw, rt = served.raw, served.rt
    before = raw.read_holding_registers(4, count=12, device_id=1).registers
    parameters = rt.status().parameters
    # x_speed fine, y_speed over this machine's limit: the runtime refuses after x_speed was already set
    assert raw.write_registers(10, [1000, int(Y_MAX_SPEED_MM_S * 10) + 10, 1000], device_id=1).exception_code == 3
    # a 40 x 64 tray passes the map (rows <= 40, cols <= 64) but has more than 1024 cells: refused by stage_job,
    # after the parameters of the same request were set
    job_and_speed = [0, 9, 40, 64, 0, 0, 1000]  # job_id 9, rows, cols, jog_distance, x_speed
    assert raw.write_registers(4, job_and_speed, device_id=1).exception_code == 3
    assert raw.read_holding_registers(4, count=12, device_id=1).registers == before
    assert rt.status().parameters == parameters


def _poll_progress(client, rt, cells):
    """Step the PLC until the job has worked at least one cell but not all, and read its progress over the bus."""
    assert rt.run_until(lambda r: 1 <= r.status().cells_done < len(cells), 300), rt.status().cells_done
    status, results = client.read_status(), client.read_cell_results()
    assert status.state == State.AUTO_WORKING and 1 <= status.cells_done < len(cells)
    assert results.done <= cells and len(results.done) == status.cells_done
    return status


def _counters_add_up(status, results, cells):
    assert status.cells_done == len(results.done) == status.replanted_ok + status.cull_failed + status.replant_failed
    assert (status.cull_failed, status.replant_failed) == (len(results.cull_failed), len(results.replant_failed))
    assert status.culled_ok >= status.replanted_ok + status.replant_failed
    assert results.done <= cells


def test_whole_job_over_modbus_tcp_with_the_host_client(served):
    rt, world = served.rt, served.world
    cells = frozenset({0, 12, 23, 49})
    order = [49, 12, 23, 0]
    with connect(served.url) as client:
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_NOT_HOMED
        served.at_work_station(client)
        status = client.read_status()
        assert status.state == State.AUTO_WAIT_JOB
        assert status.station_capture_seq == rt.status().station_capture_seq >= 1
        assert world.capture(status.station_capture_seq).tray_id  # the picture of the tray standing there
        with pytest.raises(BusRefused) as refused:
            client.write_job(7, 5, 10, {0, 12, 50})  # cell 50 is past a 5x10 tray
        assert refused.value.code == 3
        client.write_job(7, 5, 10, cells)
        client.write_order(order)
        started_ms = client.read_status().plc_time_ms
        assert client.send_command(Command.START_JOB) == CommandResult.ACCEPTED
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_BUSY
        for change in (lambda: client.write_job(8, 5, 10, {1}), lambda: client.set_parameters(x_speed_mm_s=200),
                       lambda: client.write_order(order[::-1])):
            with pytest.raises(BusRefused) as busy:
                change()
            assert busy.value.code == 6
        progress = _poll_progress(client, rt, cells)
        assert progress.job_id_active == progress.last_job_id == 7
        assert rt.run_until(lambda r: r.sequencer is None, 600)
        status, results = client.read_status(), client.read_cell_results()
        cycles = client.read_cell_cycles_s(range(50))
        plc = rt.status()
    assert work_order(rt) == order
    # the PLC's clock and times over the bus: the kept results belong to job 7
    assert status.last_job_id == 7 and status.plc_time_ms == round(plc.now_s * 1000)
    assert status.job_time_s == pytest.approx(plc.job_time_s, abs=0.001) and status.job_time_s > 0
    assert started_ms + 1000 * status.job_time_s <= status.plc_time_ms
    assert set(cycles) == cells and all(cycles[i] == pytest.approx(plc.cell_cycle_s[i], abs=0.001) for i in cells)
    assert status.job_id_active == 0 and status.state in (State.AUTO_RELEASE, State.AUTO_WAIT_TRAY)
    assert status.cells_done == len(cells) and results.done == cells
    _counters_add_up(status, results, cells)
    for name in ("cells_done", "culled_ok", "cull_failed", "replanted_ok", "replant_failed", "supply_remaining",
                 "command_ack_seq", "capture_seq", "alarm_code"):
        assert getattr(status, name) == getattr(plc, name), name
    for axis in "xyz":
        assert getattr(status, f"{axis}_mm") == pytest.approx(getattr(plc, f"{axis}_mm"), abs=0.006)
    assert results.cull_failed == {i for i in cells if plc.cell_results[i] == CellResult.CULL_FAILED}
    assert results.replant_failed == {i for i in cells if plc.cell_results[i] == CellResult.REPLANT_FAILED}


def test_a_long_cull_order_takes_several_requests_and_only_the_masks_cells_each_once_commit(served):
    raw = served.raw
    order_at, length_at = point("cull_order").address, point("cull_order_length").address
    with connect(served.url) as client:
        cells = list(range(0, 640, 3))  # 214 cells of a 16 x 40 tray, worked from the last
        client.write_job(5, 16, 40, cells)
        client.write_order(cells[::-1])  # the host client splits it: 123 + 91 registers
        assert client.read_points(["cull_order_length"])["cull_order_length"] == len(cells)
        assert list(client.read_points(["cull_order"])["cull_order"][:len(cells)]) == cells[::-1]
        assert served.rt.staged.cull_order == tuple(cells[::-1])
        # an entry past the map's cells is refused at once, 03
        assert raw.write_registers(order_at + 5, [1024], device_id=1).exception_code == 3
        # entries are free until the length commits them: a cell twice or one not in the mask is 03, and nothing changes
        assert not raw.write_registers(order_at, [cells[1]] * 2, device_id=1).isError()
        assert raw.write_register(length_at, len(cells), device_id=1).exception_code == 3
        assert not raw.write_registers(order_at, [cells[-1], 1], device_id=1).isError()
        assert raw.write_register(length_at, len(cells), device_id=1).exception_code == 3
        assert raw.read_holding_registers(length_at, count=1, device_id=1).registers == [len(cells)]
        assert served.rt.staged.cull_order == tuple(cells[::-1])
        assert len(cells[::-1]) > MAX_WRITE_REGISTERS
        # a new mask puts the order back to row-major
        client.write_job(6, 16, 40, cells[:3])
        assert raw.read_holding_registers(length_at, count=1, device_id=1).registers == [0]
        assert served.rt.staged.cull_order == ()


def test_start_job_is_checked_and_a_refusal_changes_nothing(served):
    rt, world = served.rt, served.world
    with connect(served.url) as client:
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        until_state(rt, State.IDLE)
        assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_NO_TRAY  # the belt is still bringing it
        until_state(rt, State.AUTO_WAIT_JOB)
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_INVALID_JOB  # nothing staged
        client.write_job(3, 12, 24, {5})  # 28 mm deep cells, 40 mm picking depth
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_TRAY_DOES_NOT_FIT
        client.write_job(3, 5, 10, {45})
        client.io.write({"tray_rows": 4})  # the mask's cell 45 now lies past the tray
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_INVALID_JOB
        client.write_job(3, 5, 10, {45})
        world.set_fault("supply_present", False)
        assert rt.run_until(lambda r: not r.status().inputs.supply_present, 1.0)
        assert not client.read_inputs()["supply_present"]
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_NO_SUPPLY
        status = client.read_status()
        assert (status.state, status.job_id_active, status.cells_done) == (State.AUTO_WAIT_JOB, 0, 0)
        world.set_fault("supply_present", True)
        assert rt.run_until(lambda r: r.status().inputs.supply_present, 1.0)
        assert client.send_command(Command.START_JOB) == CommandResult.ACCEPTED
        assert client.read_status().job_id_active == 3


def test_command_and_seq_travel_in_one_request_and_a_repeated_seq_does_nothing(served):
    raw = served.raw
    raw.write_registers(0, [int(Command.HOME), 5], device_id=1)
    assert raw.read_input_registers(3, count=4, device_id=1).registers == [State.HOMING, 0, 5, CommandResult.ACCEPTED]
    served.rt.run_for(0.5)
    raw.write_registers(0, [int(Command.HOME), 5], device_id=1)  # not executed again: HOME while homing is busy
    assert raw.read_input_registers(5, count=2, device_id=1).registers == [5, CommandResult.ACCEPTED]
    raw.write_registers(0, [int(Command.HOME), 6], device_id=1)
    assert raw.read_input_registers(5, count=2, device_id=1).registers == [6, CommandResult.REFUSED_BUSY]


def test_estop_coil_stops_the_runtime_and_holds_until_released(served):
    rt = served.rt
    with connect(served.url) as client:
        client.set_estop(True)
        rt.scan()
        status = client.read_status()
        assert (status.state, status.alarm_name) == (State.ESTOP, "ESTOP") and client.read_estop()
        assert client.send_command(Command.RESET_ALARM) == CommandResult.REFUSED_ESTOP
        client.set_estop(False)
        assert client.send_command(Command.RESET_ALARM) == CommandResult.ACCEPTED
        assert client.read_status().state == State.BOOT and not client.read_estop()


def test_host_heartbeat_feeds_the_plc_watchdog():
    served = Served(bus={"host_heartbeat_timeout_s": 0.3})  # the watchdog waits for the wall clock too: keep it short
    rt = served.rt
    timeout_s = rt.config.bus.host_heartbeat_timeout_s
    try:
        with connect(served.url) as client:
            for _ in range(4):  # beating: no alarm however long it runs
                client.heartbeat()
                rt.run_for(timeout_s / 2)
            assert client.read_status().alarm_code == 0
            time.sleep(timeout_s + 0.05)  # silent host
            rt.run_for(timeout_s + 0.1)
            status = client.read_status()
            assert (status.state, status.alarm_name) == (State.ALARM, "HOST_WATCHDOG")
            client.heartbeat()
            assert client.send_command(Command.RESET_ALARM) == CommandResult.ACCEPTED
    finally:
        served.close()


def test_little_word_order_is_served_and_a_mismatched_host_is_told():
    s = Served(word_order="little")
    try:
        with pytest.raises(BusError, match="other word order"):
            connect(s.url)
        assert s.raw.read_input_registers(0, count=2, device_id=1).registers == [0x5678, 0x1234]
        with connect(f"{s.url}?word_order=little") as client:
            s.at_work_station(client)
            assert client.submit_job(70000, 5, 10, {3}) == CommandResult.ACCEPTED
            assert client.read_status().job_id_active == s.rt.status().job_id_active == 70000
            assert s.raw.read_input_registers(8, count=2, device_id=1).registers == [70000 & 0xFFFF, 70000 >> 16]
    finally:
        s.close()


def test_a_job_started_while_the_head_parks_after_a_stopped_job_runs_or_waits(served):
    rt = served.rt
    with connect(served.url) as client:
        served.at_work_station(client)
        assert client.submit_job(1, 5, 10, {0, 3}) == CommandResult.ACCEPTED
        rt.run_for(1.0)
        assert client.send_command(Command.STOP) == CommandResult.ACCEPTED
        until_state(rt, State.AUTO_WAIT_JOB)  # the tray stays; the head rises to park
        rt.run_for(0.1)
        if client.submit_job(2, 5, 10, {0, 3}) != CommandResult.ACCEPTED:  # refusing until parked would do too
            assert rt.run_until(lambda r: r.command(r.status().command_ack_seq + 1, Command.START_JOB)
                                == CommandResult.ACCEPTED, 30)
        assert rt.run_until(lambda r: r.sequencer is None, 600)
        assert client.read_status().cells_done == 2
