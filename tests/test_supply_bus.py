"""Over Modbus TCP, `cell_supply_cell` says which supply cell each cell's seedling came from, and the bench
world's supply tray agrees: exactly those cells are emptied (the PLC behind the bus is the product's runtime
over the real bench world, the nearest-supply rule choosing)."""

import pytest
from bus_helpers import bench_plc, until_state
from pymodbus.client import ModbusTcpClient

from core.contract.points import MAX_READ_REGISTERS, point
from core.contract.vocabulary import Command, CommandResult, State
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus_server import ModbusService


@pytest.fixture
def served():
    rt, world = bench_plc(seed=4, cull={"supply_order": "nearest"})
    service = ModbusService(RuntimeBinding(rt), tcp=("127.0.0.1", 0)).start()
    host, port = service.tcp_address
    client = ModbusTcpClient(host, port=port, timeout=2, retries=0)
    client.connect()
    yield rt, world, client
    client.close()
    service.stop()


def test_each_cell_names_its_supply_cell_on_the_bus(served):
    rt, world, client = served
    assert rt.command(1, Command.HOME) == CommandResult.ACCEPTED
    until_state(rt, State.IDLE)
    assert rt.command(2, Command.AUTO_ON) == CommandResult.ACCEPTED
    until_state(rt, State.AUTO_WAIT_JOB)
    spec = rt.config.tray.tray_spec()
    cells = frozenset({0, 9, 24, 45})
    before = [c is not None for c in world.supply.tray.cells]
    rt.stage_job(job_id=5, tray_rows=spec.rows, tray_cols=spec.cols, cull_mask=cells)
    assert rt.command(3, Command.START_JOB) == CommandResult.ACCEPTED
    assert rt.run_until(lambda r: r.sequencer is None, 600)
    p = point("cell_supply_cell")
    registers = client.read_input_registers(p.address, count=min(p.count, MAX_READ_REGISTERS), device_id=1).registers
    got = {i: registers[i] - 1 for i in range(spec.cell_count) if registers[i]}
    ok = {i for i in cells if rt.status().cell_results[i].name == "OK"}
    assert ok <= set(got) <= cells and got == rt.last_job.supply_cells
    after = [c is not None for c in world.supply.tray.cells]
    emptied = {i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a and not b}
    assert set(got.values()) <= emptied  # the seedlings came out of the cells the bus names
    assert all(registers[i] == 0 for i in range(spec.cell_count) if i not in cells)
