"""`cullreplant emulator` as its own process, with the host's bus clients in this one: a whole job over Modbus TCP
and over CANopen (python-can `serial` through a socat pty pair, the transport for machines without kernel CAN),
and heartbeat loss noticed on both sides.
"""

import pytest
from bus_helpers import emulator_process, eventually, free_port, pty_pair

from core.contract.vocabulary import Command, CommandResult, State
from host.bus import connect

SPEED = "20"  # emulated seconds per wall second; the PLC's watchdog (default 2 s) waits for the wall clock too
JOB = (31, 5, 10, frozenset({4, 15, 26, 37}))


def _whole_job(client, *, one_request: bool):
    """home, auto on, the bench world's tray at the work station, the job, progress until done; the last status.

    one_request: the status comes from one PLC scan (Modbus: one read); over CANopen each SDO reads one object,
    so the counters may straddle a scan and only the final ones must add up."""
    job_id, rows, cols, cells = JOB
    assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
    client.wait_for(lambda s: s.state == State.IDLE, timeout_s=60)
    assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
    at_station = client.wait_for(lambda s: s.state == State.AUTO_WAIT_JOB, timeout_s=60)
    assert at_station.station_capture_seq >= 1
    assert client.submit_job(job_id, rows, cols, cells) == CommandResult.ACCEPTED
    assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_BUSY
    seen = []

    def done(status):
        seen.append(status.cells_done)
        assert not one_request or status.cells_done == status.replanted_ok + status.cull_failed + status.replant_failed
        return status.job_id_active != job_id

    client.wait_for(done, timeout_s=60)
    final, results = client.read_status(), client.read_cell_results()
    assert final.cells_done == final.replanted_ok + final.cull_failed + final.replant_failed
    assert seen == sorted(seen) and final.cells_done == len(cells) and results.done == cells
    assert final.state != State.AUTO_WORKING and final.alarm_code == 0
    return final


@pytest.mark.slow
def test_host_client_runs_a_whole_job_over_modbus_tcp_and_the_plc_notices_a_silent_host(tmp_path):
    port = free_port()
    with emulator_process("--modbus-tcp", f"127.0.0.1:{port}", "--speed-factor", SPEED, folder=tmp_path) as banner:
        assert f"modbus-tcp://127.0.0.1:{port}" in banner[0]
        with connect(f"modbus-tcp://127.0.0.1:{port}") as client:
            client.start_heartbeat(0.1)
            _whole_job(client, one_request=True)
            assert client.plc_heartbeat_age_s() < 1.0
            client.stop_heartbeat()
            status = client.wait_for(lambda s: s.alarm_code != 0, timeout_s=30)
            assert (status.state, status.alarm_name) == (State.ALARM, "HOST_WATCHDOG")


@pytest.mark.slow
def test_canopen_master_runs_a_whole_job_and_both_sides_notice_heartbeat_loss(tmp_path):
    with pty_pair(tmp_path) as (slave_end, master_end):
        client = None
        try:
            with emulator_process("--no-modbus-tcp", "--canopen", f"serial:{slave_end},9", "--speed-factor", SPEED,
                                  folder=tmp_path) as banner:
                assert f"serial:{slave_end} node 9" in banner[0]
                client = connect(f"canopen://serial/{master_end}?node=9&heartbeat_s=0.05")
                final = _whole_job(client, one_request=False)
                assert eventually(lambda: client.io.pdo_status().get("cells_done") == final.cells_done)  # TPDO2 too
                assert client.plc_heartbeat_age_s() < 0.5
                client.io.stop_heartbeat()  # the host master falls silent
                status = client.wait_for(lambda s: s.state == State.ALARM and s.alarm_code != 0, timeout_s=30)
                assert status.alarm_name == "HOST_WATCHDOG"
            # the emulator process is gone: the master sees the slave's heartbeat stop
            assert eventually(lambda: client.plc_heartbeat_age_s() > 0.5)
        finally:
            if client is not None:
                client.close()


def test_emulator_bad_flags_are_one_clear_line(cli):
    result = cli("emulator", "--canopen", "socketcan")
    assert result.returncode == 2 and "expected INTERFACE:CHANNEL[,NODE]" in result.stderr
    result = cli("emulator", "--no-modbus-tcp")
    assert result.returncode == 2 and "no bus to serve" in result.stderr
    assert "Traceback" not in result.stderr


def test_emulator_on_a_taken_port_is_one_clear_line(cli):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = cli("emulator", "--modbus-tcp", f"127.0.0.1:{port}", "--lab-http", "")
    assert result.returncode == 2 and f"127.0.0.1:{port}: cannot listen: port already in use" in result.stderr
    assert "Traceback" not in result.stderr
