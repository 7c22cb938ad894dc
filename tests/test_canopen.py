"""The CANopen slave and master over python-can's in-process `virtual` bus: NMT, SDO aborts, PDOs, EMCY, heartbeats.

Behind the binding is tests/plc_double.py; the emulator-process test runs a job across processes.
"""

import struct
import time
import uuid

import can
import pytest

from core.contract.eds import EMCY_ESTOP, SDO_ABORT
from core.contract.vocabulary import Command, CommandResult, State
from host.bus import BusRefused
from host.bus.canopen_master import CanopenIO
from host.bus.client import PlcClient
from plc_emulator.binding import RuntimeBinding
from plc_emulator.canopen_slave import CanopenSlave, parse_canopen_target
from tests.plc_double import PlcDouble


def eventually(predicate, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def bus():
    channel = f"t-{uuid.uuid4().hex[:8]}"
    plc = PlcDouble()
    slave = CanopenSlave(RuntimeBinding(plc), interface="virtual", channel=channel, node_id=5).start()
    io = CanopenIO("virtual", channel, node=5, heartbeat_s=0.05)
    client = PlcClient(io)
    yield plc, slave, io, client, channel
    client.close()
    slave.stop()


def test_job_by_sdo_with_the_host_client(bus):
    plc, _, _, client, _ = bus
    client.check_contract()
    assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
    assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
    assert client.submit_job(7, 5, 10, {0, 12, 49}) == CommandResult.ACCEPTED
    assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_BUSY
    plc.finish(failed_cull={12})
    status = client.read_status()
    assert (status.state, status.job_id_active, status.cells_done) == (State.AUTO_RELEASE, 7, 3)
    assert client.read_cell_results().ok == {0, 49}
    assert plc.job["cull_mask"] == {0, 12, 49}


@pytest.mark.parametrize("name, raw, abort", [
    ("tray_rows", 41, "too_high"), ("tray_rows", 0, "too_low"), ("jog_distance", -500001, "too_low"),
    ("state", 3, "illegal_address"),
])
def test_refused_sdo_writes_abort_with_the_cia301_code_and_change_nothing(bus, name, raw, abort):
    plc, _, io, _, _ = bus
    before = io.read([name])[name]
    with pytest.raises(BusRefused) as refused:
        io.write({name: raw})
    assert refused.value.code == SDO_ABORT[abort]
    assert io.read([name])[name] == before and not plc.calls


def test_mask_past_the_tray_is_an_invalid_value_and_busy_is_busy(bus):
    plc, _, io, client, _ = bus
    with pytest.raises(BusRefused) as refused:
        client.write_job(3, 5, 10, {50})
    assert refused.value.code == SDO_ABORT["illegal_value"]
    client.send_command(Command.HOME)
    client.send_command(Command.AUTO_ON)
    client.submit_job(3, 5, 10, {1})
    with pytest.raises(BusRefused) as busy:
        client.set_parameters(x_speed=100)
    assert busy.value.code == SDO_ABORT["busy"]


def test_nmt_boot_up_after_reset_and_pdos_only_in_operational(bus):
    plc, slave, io, _, channel = bus
    assert eventually(lambda: "TPDO1" in io.pdo_cache)
    boots = io.boot_ups
    io.nmt(0x81)  # reset node
    assert eventually(lambda: io.boot_ups == boots + 1 and io.slave_state == 0x7F)
    time.sleep(0.1)
    stamp = io.pdo_cache["TPDO1"][0]
    with can.Bus(interface="virtual", channel=channel) as raw:
        raw.send(can.Message(arbitration_id=0x205, data=struct.pack("<HHH", Command.HOME, 9, 0), is_extended_id=False))
        time.sleep(0.2)
        assert io.pdo_cache["TPDO1"][0] == stamp  # PRE-OPERATIONAL: no TPDOs
        assert not any(c[0] == "command" for c in plc.calls)  # ... and RPDOs ignored
        io.nmt(0x01)
        assert eventually(lambda: io.pdo_cache["TPDO1"][0] > stamp)
        raw.send(can.Message(arbitration_id=0x205, data=struct.pack("<HHH", Command.HOME, 9, 0), is_extended_id=False))
        assert eventually(lambda: ("command", 9, Command.HOME) in plc.calls)
        assert eventually(lambda: io.pdo_status().get("command_ack_seq") == 9)


def test_emcy_on_estop_and_when_cleared(bus):
    _, _, io, client, _ = bus
    client.set_estop(True)
    assert eventually(lambda: any(code == EMCY_ESTOP for _, code, _ in io.emcy))
    _, _, data = [e for e in io.emcy if e[1] == EMCY_ESTOP][-1]
    assert struct.unpack_from("<HH", data, 3) == (1, State.ESTOP)
    client.set_estop(False)
    client.send_command(Command.RESET_ALARM)
    assert eventually(lambda: io.emcy[-1][1] == 0)


def test_heartbeats_both_ways_and_their_loss(bus):
    plc, slave, io, _, _ = bus
    assert eventually(lambda: len(plc.heartbeats) >= 3)  # every host heartbeat frame counts as a change
    io.node.sdo.download(0x1016, 1, struct.pack("<I", 0x7F << 16 | 200))
    io._beat.stop()
    assert eventually(lambda: slave.host_lost)
    assert io.heartbeat_age_s() < 0.5
    slave.stop()
    assert eventually(lambda: io.heartbeat_age_s() > 0.5)


def test_emulator_canopen_target_text():
    assert parse_canopen_target("socketcan:can0") == ("socketcan", "can0", 5)
    assert parse_canopen_target("serial:/tmp/ttyCAN,9") == ("serial", "/tmp/ttyCAN", 9)
    with pytest.raises(Exception, match="node id must be 1..127"):
        parse_canopen_target("virtual:x,200")
