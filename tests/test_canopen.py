"""The CANopen slave and master over python-can's in-process `virtual` bus, serving the real PlcRuntime over the
real bench world: a job by SDO, NMT, SDO aborts, PDOs, EMCY, heartbeats both ways.

The runtime is stepped by the test (emulated time); the CANopen threads run in wall time. The emulator-process
test runs a job with master and slave in different processes over a serial line.
"""

import struct
import time
import uuid

import can
import pytest
from bus_helpers import bench_plc, eventually, until_state

from core.contract.eds import EMCY_ESTOP, SDO_ABORT
from core.contract.vocabulary import CellResult, Command, CommandResult, State
from host.bus import BusRefused
from host.bus.canopen_master import CanopenIO
from host.bus.client import PlcClient
from plc_emulator.binding import RuntimeBinding
from plc_emulator.canopen_slave import CanopenSlave, parse_canopen_target
from plc_emulator.virtual import work_order

# The master's heartbeat arms the PLC's watchdog. A stepped runtime runs many times faster than wall time, which
# the watchdog allows for: it waits for the timeout in wall-clock time too, so the default 2 s needs no override.


class Bus:
    def __init__(self, **overrides):
        self.channel = f"t-{uuid.uuid4().hex[:8]}"
        self.rt, self.world = bench_plc(**overrides)
        self.slave = CanopenSlave(RuntimeBinding(self.rt), interface="virtual", channel=self.channel, node_id=5).start()
        self.io = CanopenIO("virtual", self.channel, node=5, heartbeat_s=0.05)
        self.client = PlcClient(self.io)

    def close(self):
        self.client.close()
        self.slave.stop()


@pytest.fixture
def bus():
    b = Bus()
    yield b
    b.close()


def _at_work_station(b):
    assert b.client.send_command(Command.HOME) == CommandResult.ACCEPTED
    until_state(b.rt, State.IDLE)
    assert b.client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
    until_state(b.rt, State.AUTO_WAIT_JOB)


def test_whole_job_by_sdo_with_progress_in_the_tpdos(bus):
    client, rt, io = bus.client, bus.rt, bus.io
    cells = frozenset({0, 12, 49})
    client.check_contract()
    assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_NOT_HOMED
    _at_work_station(bus)
    assert client.submit_job(7, 5, 10, cells) == CommandResult.ACCEPTED
    assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_BUSY
    assert rt.run_until(lambda r: 1 <= r.status().cells_done < len(cells), 300)
    done = rt.status().cells_done
    assert eventually(lambda: io.pdo_status().get("cells_done") == done and io.pdo_status().get("job_id_active") == 7)
    assert io.pdo_status()["state"] == State.AUTO_WORKING
    assert rt.run_until(lambda r: r.sequencer is None, 600)
    status, results, plc = client.read_status(), client.read_cell_results(), rt.status()
    assert (status.job_id_active, status.cells_done, results.done) == (0, 3, cells)
    assert status.cells_done == status.replanted_ok + status.cull_failed + status.replant_failed
    assert results.ok == {i for i in cells if plc.cell_results[i] == CellResult.OK}
    assert results.cull_failed == {i for i in cells if plc.cell_results[i] == CellResult.CULL_FAILED}


@pytest.mark.parametrize("name, raw, abort", [
    ("tray_rows", 41, "too_high"), ("tray_rows", 0, "too_low"), ("jog_distance", -500001, "too_low"),
    ("x_speed", 30001, "too_high"), ("jog_distance", 170001, "too_high"),  # within the map, past this machine's X stroke
    ("state", 3, "illegal_address"),
])
def test_refused_sdo_writes_abort_with_the_cia301_code_and_change_nothing(bus, name, raw, abort):
    io, rt = bus.io, bus.rt
    before, parameters = io.read([name])[name], rt.status().parameters
    with pytest.raises(BusRefused) as refused:
        io.write({name: raw})
    assert refused.value.code == SDO_ABORT[abort]
    assert io.read([name])[name] == before and rt.status().parameters == parameters


def test_mask_past_the_tray_is_an_invalid_value_and_busy_is_busy(bus):
    client = bus.client
    with pytest.raises(BusRefused) as refused:
        client.write_job(3, 5, 10, {50})
    assert refused.value.code == SDO_ABORT["illegal_value"]
    _at_work_station(bus)
    assert client.submit_job(3, 5, 10, {1}) == CommandResult.ACCEPTED
    for change in (lambda: client.set_parameters(x_speed_mm_s=100), lambda: client.write_job(4, 5, 10, {2})):
        with pytest.raises(BusRefused) as busy:
            change()
        assert busy.value.code == SDO_ABORT["busy"]


def test_nmt_boot_up_after_reset_and_pdos_only_in_operational(bus):
    io, rt = bus.io, bus.rt
    assert eventually(lambda: "TPDO1" in io.pdo_cache)
    boots = io.boot_ups
    io.nmt(0x81)  # reset node
    assert eventually(lambda: io.boot_ups == boots + 1 and io.slave_state == 0x7F)
    stamp = io.pdo_cache["TPDO1"][0]
    home = can.Message(arbitration_id=0x205, data=struct.pack("<HHH", Command.HOME, 9, 0), is_extended_id=False)
    with can.Bus(interface="virtual", channel=bus.channel) as raw:
        raw.send(home)
        assert not eventually(lambda: io.pdo_cache["TPDO1"][0] != stamp, timeout_s=0.3)  # PRE-OPERATIONAL: no TPDOs
        assert rt.status().command_ack_seq == 0 and rt.state == State.BOOT  # ... and the RPDO was ignored
        io.nmt(0x01)
        assert eventually(lambda: io.pdo_cache["TPDO1"][0] > stamp)
        raw.send(home)
        assert eventually(lambda: rt.status().command_ack_seq == 9)
        assert rt.state == State.HOMING
        assert eventually(lambda: io.pdo_status().get("command_ack_seq") == 9)


def test_emcy_on_estop_and_when_cleared(bus):
    io, client, rt = bus.io, bus.client, bus.rt
    client.set_estop(True)
    rt.scan()
    assert eventually(lambda: any(code == EMCY_ESTOP for _, code, _ in io.emcy))
    _, _, data = [e for e in io.emcy if e[1] == EMCY_ESTOP][-1]
    assert struct.unpack_from("<HH", data, 3) == (1, State.ESTOP)
    client.set_estop(False)
    assert client.send_command(Command.RESET_ALARM) == CommandResult.ACCEPTED
    assert eventually(lambda: io.emcy[-1][1] == 0)


def test_the_cull_order_by_segmented_sdo_and_the_cycle_times_after_the_job(bus):
    client, rt, io = bus.client, bus.rt, bus.io
    _at_work_station(bus)
    client.write_job(9, 5, 10, {3, 30, 47})
    with pytest.raises(BusRefused) as refused:  # the entries land, the length's check refuses: not the mask's cells
        client.write_order([47, 30, 3, 4])
    assert refused.value.code == SDO_ABORT["illegal_value"]
    client.write_order([47, 3, 30])  # 6 bytes in one segmented download, then the length
    assert io.read(["cull_order_length"])["cull_order_length"] == 3
    assert io.read(["cull_order"])["cull_order"][:4] == (47, 3, 30, 4)  # the whole array comes back; past 3: ignored
    assert client.send_command(Command.START_JOB) == CommandResult.ACCEPTED
    assert rt.run_until(lambda r: r.sequencer is None, 600)
    assert work_order(rt) == [47, 3, 30]
    status, cycles, plc = client.read_status(), client.read_cell_cycles_s([3, 30, 47]), rt.status()
    assert (status.job_id_active, status.last_job_id) == (0, 9)
    assert cycles == {i: pytest.approx(plc.cell_cycle_s[i], abs=0.001) for i in (3, 30, 47)}


def test_heartbeats_both_ways_and_their_loss():
    bus = Bus(bus={"host_heartbeat_timeout_s": 0.3})  # the PLC's watchdog waits for the wall clock too: keep it short
    try:
        _heartbeats_both_ways_and_their_loss(bus)
    finally:
        bus.close()


def _heartbeats_both_ways_and_their_loss(bus):
    io, slave, rt = bus.io, bus.slave, bus.rt
    first = io.read(["host_heartbeat"])["host_heartbeat"]
    assert eventually(lambda: io.read(["host_heartbeat"])["host_heartbeat"] >= first + 3)  # each host heartbeat frame
    io.node.sdo.download(0x1016, 1, struct.pack("<I", 0x7F << 16 | 200))
    io.stop_heartbeat()
    assert eventually(lambda: slave.host_lost)
    assert rt.status().alarm_code == 0
    time.sleep(rt.config.bus.host_heartbeat_timeout_s)
    rt.run_for(rt.config.bus.host_heartbeat_timeout_s + 0.1)
    assert rt.status().alarm_name == "HOST_WATCHDOG"  # the PLC's watchdog, fed only by the master's heartbeat
    assert io.heartbeat_age_s() < 0.5
    slave.stop()
    assert eventually(lambda: io.heartbeat_age_s() > 0.5)


def test_emulator_canopen_target_text():
    assert parse_canopen_target("socketcan:can0") == ("socketcan", "can0", 5)
    assert parse_canopen_target("serial:/tmp/ttyCAN,9") == ("serial", "/tmp/ttyCAN", 9)
    with pytest.raises(Exception, match="node id must be 1..127"):
        parse_canopen_target("virtual:x,200")
