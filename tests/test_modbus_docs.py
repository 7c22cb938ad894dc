"""docs/protocol.md says what the device does (issue 17, finding 8), and is a template fed by the configuration
(issue 16): each documented rule checked against the real PlcRuntime over the real Modbus server, raw frames."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import pytest
from bus_helpers import RawTcp, bench_plc, until_state

from core.config import BusConfig
from core.contract.docs import TEMPLATE, render_markdown
from core.contract.modbus_device import FUNCTIONS, MAX_PENDING_REQUESTS
from core.contract.points import point
from core.contract.vocabulary import Command, CommandResult, State
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus_server import ModbusService

ROOT = Path(__file__).resolve().parents[1]
MANUAL = (ROOT / "docs" / "protocol.md").read_text()


def _row(name: str) -> list[str]:
    line = next(line for line in MANUAL.splitlines() if line.startswith(f"| `{name}` |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def _header() -> list[str]:
    line = next(line for line in MANUAL.splitlines() if line.startswith("| name | PDU address |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_the_range_column_is_engineering_units_and_the_raw_range_is_given():
    columns = dict(zip(_header(), _row("x_speed"), strict=True))
    assert (columns["unit"], columns["range"], columns["raw range"]) == ("mm/s", "1 .. 3000", "10 .. 30000")
    assert "range** column is in engineering units" in MANUAL


def test_the_manual_is_filled_from_the_bus_configuration():
    text = render_markdown(BusConfig(unit_id=7, modbus_tcp="192.168.0.10:502", rtu_baudrate=115200, rtu_parity="N",
                                     canopen_node=9, host_heartbeat_timeout_s=3.5))
    assert "| Modbus TCP | `192.168.0.10:502`" in text and "unit id 7" in text
    assert "115200 baud, 8 data bits, no parity, 1 stop bit (8N1;" in text
    assert "node id 9" in text and "(3.5 s)" in text
    assert "mbpoll -m tcp -p 502 -a 7 -0 -t 4 -r 6 -1 192.168.0.10 5 10" in text
    assert "$" not in text, "a placeholder of the template was left unfilled"
    assert "19200" not in text and "5020" not in text


def test_the_template_holds_no_number_the_configuration_or_the_map_gives():
    template = TEMPLATE.read_text()
    assert "5020" not in template and "19200" not in template and "0x7F" not in template
    assert not re.search(r"\((?:holding|input) \d", template), "an address written out instead of a placeholder"


def test_every_function_code_served_and_the_limits_are_listed():
    for code, (name, *_rest) in FUNCTIONS.items():
        assert f"| {code:02X} | {name} |" in MANUAL
    assert f"At most {MAX_PENDING_REQUESTS} requests may wait" in MANUAL
    assert "**The gap rule.**" in MANUAL and "no listen-only mode" in MANUAL


def test_the_watchdog_warning_box_is_in_the_job_handshake():
    handshake = MANUAL[MANUAL.index("## The job handshake"):MANUAL.index("## The cull order")]
    assert "> **Warning: the watchdog.**" in handshake and "IDLE included" in handshake


@pytest.fixture
def served():
    runtime, _ = bench_plc()
    with ModbusService(RuntimeBinding(runtime), tcp=("127.0.0.1", 0)) as service:
        client = RawTcp(service.tcp_address)
        yield runtime, client
        client.close()


def _command(client: RawTcp, runtime, command: Command, seq: int) -> CommandResult:
    assert client.ask(struct.pack(">BHHBHH", 0x10, 0, 2, 4, int(command), seq))[0] == 0x10
    return CommandResult(runtime.status().command_result)


def test_auto_on_during_the_first_homing_is_refused_not_homed_as_the_results_table_says(served):
    runtime, client = served
    assert _command(client, runtime, Command.HOME, 1) == CommandResult.ACCEPTED
    runtime.scan()
    assert runtime.state == State.HOMING
    result = _command(client, runtime, Command.AUTO_ON, 2)
    assert result == CommandResult.REFUSED_NOT_HOMED
    notes = {row.split("|")[2].strip(" `"): row for row in MANUAL.splitlines() if re.match(r"\| \d+ \| `REFUSED_", row)}
    assert "first homing is REFUSED_NOT_HOMED" in notes["REFUSED_BUSY"]


def test_jog_axis_and_distance_may_be_written_during_a_job_as_documented(served):
    runtime, client = served
    assert _command(client, runtime, Command.HOME, 1) == CommandResult.ACCEPTED
    until_state(runtime, State.IDLE)
    assert _command(client, runtime, Command.AUTO_ON, 2) == CommandResult.ACCEPTED
    until_state(runtime, State.AUTO_WAIT_JOB)
    rows, mask, job_id = point("tray_rows").address, point("cull_mask").address, point("job_id").address
    assert client.ask(struct.pack(">BHHBHH", 0x10, rows, 2, 4, 5, 10))[0] == 0x10
    assert client.ask(struct.pack(">BHH", 6, mask, 0b111))[0] == 6
    assert client.ask(struct.pack(">BHHBHH", 0x10, job_id, 2, 4, 0, 42))[0] == 0x10
    assert _command(client, runtime, Command.START_JOB, 3) == CommandResult.ACCEPTED
    runtime.run_for(0.5)
    assert runtime.status().job_id_active == 42
    assert client.ask(struct.pack(">BHH", 6, point("jog_axis").address, 1)) == struct.pack(">BHH", 6, 3, 1)
    assert client.ask(struct.pack(">BHHBHH", 0x10, point("jog_distance").address, 2, 4, 0, 1000))[0] == 0x10
    assert client.ask(struct.pack(">BHH", 6, point("x_speed").address, 1234)) == bytes([0x86, 6])  # a job parameter
    assert "`jog_axis` and `jog_distance` may be written at any time, during a job too" in MANUAL
