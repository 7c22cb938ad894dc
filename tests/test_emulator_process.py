"""The emulator as a process and over transports that cross processes.

The CANopen test runs slave and master on the two ends of a socat pseudo-terminal pair with
python-can's `serial` interface, the transport `cullreplant emulator --canopen serial:...` uses
without kernel CAN. The full emulator process needs the PLC runtime and bench world.
"""

import importlib.util
import time

import pytest

from core.contract.vocabulary import Command, CommandResult, State
from host.bus import connect
from plc_emulator.binding import RuntimeBinding
from plc_emulator.canopen_slave import CanopenSlave
from tests.bus_helpers import free_port, pty_pair
from tests.plc_double import PlcDouble


def test_canopen_job_over_a_serial_line_pair(tmp_path):
    with pty_pair(tmp_path) as (slave_end, master_end):
        plc = PlcDouble()
        with CanopenSlave(RuntimeBinding(plc), interface="serial", channel=slave_end, node_id=9):
            with connect(f"canopen://serial/{master_end}?node=9&heartbeat_s=0.05") as client:
                assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
                assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
                assert client.submit_job(11, 5, 10, {3, 4}) == CommandResult.ACCEPTED
                plc.finish()
                assert client.read_cell_results().ok == {3, 4}
                assert client.read_status().state == State.AUTO_RELEASE
                assert client.plc_heartbeat_age_s() < 0.5
                assert plc.heartbeats  # the master's NMT heartbeat reached the PLC's watchdog


def test_emulator_bad_flags_are_one_clear_line(cli):
    result = cli("emulator", "--canopen", "socketcan")
    assert result.returncode == 2 and "expected INTERFACE:CHANNEL[,NODE]" in result.stderr
    result = cli("emulator", "--no-modbus-tcp")
    assert result.returncode == 2 and "no bus to serve" in result.stderr
    assert "Traceback" not in result.stderr


needs_runtime = pytest.mark.skipif(
    importlib.util.find_spec("plc_emulator.runtime") is None or importlib.util.find_spec("conveyor.world") is None,
    reason="the emulator process needs plc_emulator.runtime and conveyor.world (not built yet)")


@needs_runtime
@pytest.mark.slow
def test_emulator_process_serves_a_job_and_notices_a_silent_host(tmp_path):
    import subprocess
    import sys

    from tests.conftest import ROOT

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "cullreplant", "emulator", "--modbus-tcp", f"127.0.0.1:{port}",
                             "--lab-http", "", "--speed-factor", "0"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        banner = [proc.stdout.readline()]
        while "ready" not in banner[-1] and banner[-1] and len(banner) < 10:  # one line per server, then "ready"
            banner.append(proc.stdout.readline())
        assert "ready" in banner[-1], banner
        with connect(f"modbus-tcp://127.0.0.1:{port}") as client:
            client.start_heartbeat(0.2)
            assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
            client.wait_for(lambda s: s.state == State.IDLE, timeout_s=30)
            assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED  # IDLE is not watched; auto is
            client.stop_heartbeat()
            client.heartbeat()
            status = client.wait_for(lambda s: s.alarm_code == 2, timeout_s=30)
            assert status.alarm_name == "HOST_WATCHDOG"
        time.sleep(0.1)
    finally:
        proc.terminate()
        proc.wait(10)
