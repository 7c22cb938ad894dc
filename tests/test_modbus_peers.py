"""Independent Modbus peers (not pymodbus) run a whole job using only the addresses in docs/protocol.md.

mbpoll and libmodbus come from Debian, uModbus from PyPI. The server is the real Modbus server and
binding; behind it is tests/plc_double.py, whose finish() stands in for the PLC working the cells.
The addresses below are the documented ones, written out as an integrator would.
"""

import shutil
import socket
import struct
import subprocess

import pytest

from core.contract.vocabulary import Command, CommandResult, State
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus_server import ModbusService, RtuLine
from tests.bus_helpers import pty_pair
from tests.conftest import ROOT
from tests.plc_double import PlcDouble

pytestmark = pytest.mark.external
DOC = (ROOT / "docs" / "protocol.md").read_text()


def test_the_addresses_used_here_are_the_documented_ones():
    for row in ("| `command` | 0 | 40001 |", "| `command_seq` | 1 | 40002 |", "| `job_id` | 4-5 | 40005-40006 |",
                "| `tray_rows` | 6 | 40007 |", "| `cull_mask` | 32-95 |", "| `state` | 3 | 30004 |",
                "| `command_ack_seq` | 5 | 30006 |", "| `job_id_active` | 8-9 |", "| `cells_done` | 10 |",
                "| `cell_done_mask` | 64-127 |", "| `word_order_probe` | 0-1 |"):
        assert row in DOC, row
    assert f"| {int(Command.START_JOB)} | `START_JOB` |" in DOC and f"| {int(State.AUTO_WAIT_JOB)} | `AUTO_WAIT_JOB` |" in DOC


@pytest.fixture
def server():
    plc = PlcDouble()
    with ModbusService(RuntimeBinding(plc), tcp=("127.0.0.1", 0)) as service:
        yield plc, service.tcp_address[1]


def mbpoll(*args, timeout=10):
    if shutil.which("mbpoll") is None:
        pytest.skip("mbpoll is not installed (make test installs it)")
    result = subprocess.run(["mbpoll", *args], capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def mbpoll_values(output):
    return [int(line.split("]:")[1].split()[0], 0) for line in output.splitlines() if line.startswith("[")]


def test_mbpoll_runs_a_whole_job_over_tcp(server):
    plc, port = server
    tcp = ["-m", "tcp", "-p", str(port), "-a", "1", "-0", "-1"]
    assert mbpoll_values(mbpoll(*tcp, "-t", "3:hex", "-r", "0", "-c", "2", "127.0.0.1")) == [0x1234, 0x5678]
    mbpoll(*tcp, "-t", "4", "-r", "0", "127.0.0.1", str(int(Command.HOME)), "1")
    mbpoll(*tcp, "-t", "4", "-r", "0", "127.0.0.1", str(int(Command.AUTO_ON)), "2")
    mbpoll(*tcp, "-t", "4", "-r", "6", "127.0.0.1", "5", "10")
    mbpoll(*tcp, "-t", "4", "-r", "32", "127.0.0.1", str(1 << 0 | 1 << 12))
    mbpoll(*tcp, "-t", "4:int", "-B", "-r", "4", "127.0.0.1", "70007")
    mbpoll(*tcp, "-t", "4", "-r", "0", "127.0.0.1", str(int(Command.START_JOB)), "3")
    state, _, ack, result = mbpoll_values(mbpoll(*tcp, "-t", "3", "-r", "3", "-c", "4", "127.0.0.1"))
    assert (state, ack, result) == (State.AUTO_WORKING, 3, CommandResult.ACCEPTED)
    plc.finish()
    out = mbpoll(*tcp, "-t", "3:int", "-B", "-r", "8", "127.0.0.1")
    assert mbpoll_values(out) == [70007]
    assert mbpoll_values(mbpoll(*tcp, "-t", "3", "-r", "10", "127.0.0.1")) == [2]
    assert mbpoll_values(mbpoll(*tcp, "-t", "3", "-r", "64", "127.0.0.1")) == [1 << 0 | 1 << 12]
    assert plc.job == {"job_id": 70007, "tray_rows": 5, "tray_cols": 10, "cull_mask": {0, 12}}


def test_mbpoll_sees_exception_03_for_a_mask_past_the_tray(server):
    _, port = server
    result = subprocess.run(["mbpoll", "-m", "tcp", "-p", str(port), "-a", "1", "-0", "-1", "-t", "4", "-r", "35", "127.0.0.1",
                             "4"], capture_output=True, text=True, timeout=10) if shutil.which("mbpoll") else pytest.skip()
    assert "Illegal data value" in result.stdout + result.stderr


C_CLIENT = r"""
#include <modbus.h>
#include <stdio.h>
#include <stdlib.h>
/* A PLC integrator's job hand-over, from docs/protocol.md only. */
int main(int argc, char **argv) {
    modbus_t *ctx = modbus_new_tcp("127.0.0.1", atoi(argv[1]));
    uint16_t in[8], probe[2];
    if (ctx == NULL || modbus_connect(ctx) == -1) { fprintf(stderr, "connect failed\n"); return 2; }
    modbus_set_slave(ctx, 1);
    if (modbus_read_input_registers(ctx, 0, 2, probe) != 2 || probe[0] != 0x1234 || probe[1] != 0x5678) return 3;
    uint16_t home[2] = {1, 11}, auto_on[2] = {2, 12}, tray[2] = {6, 12}, start[2] = {4, 13};
    uint16_t mask[5] = {0, 0, 0, 0, 0x0001};  /* cell index 64 = (6,5) of a 6x12 tray */
    uint16_t job[2] = {0x0001, 0x0002};       /* job_id 0x00010002, high word first */
    if (modbus_write_registers(ctx, 0, 2, home) != 2) return 4;
    if (modbus_write_registers(ctx, 0, 2, auto_on) != 2) return 4;
    if (modbus_write_registers(ctx, 6, 2, tray) != 2) return 5;
    if (modbus_write_registers(ctx, 32, 5, mask) != 5) return 5;
    if (modbus_write_registers(ctx, 4, 2, job) != 2) return 5;
    if (modbus_write_registers(ctx, 0, 2, start) != 2) return 6;
    if (modbus_read_input_registers(ctx, 3, 4, in) != 4) return 7;
    printf("%u %u %u\n", in[0], in[2], in[3]);
    uint16_t too_many[1] = {41};
    if (modbus_write_registers(ctx, 6, 1, too_many) != -1 || errno != EMBXILVAL) return 8;
    modbus_close(ctx);
    modbus_free(ctx);
    return 0;
}
"""


def test_libmodbus_c_client_hands_over_a_job(server, tmp_path):
    plc, port = server
    if shutil.which("gcc") is None or shutil.which("pkg-config") is None:
        pytest.skip("gcc/pkg-config not installed")
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", "libmodbus"], capture_output=True, text=True)
    if flags.returncode != 0:
        pytest.skip("libmodbus-dev is not installed (make test installs it)")
    source, exe = tmp_path / "job.c", tmp_path / "job"
    source.write_text(C_CLIENT.replace("#include <stdlib.h>", "#include <stdlib.h>\n#include <errno.h>"))
    subprocess.run(["gcc", str(source), "-o", str(exe), *flags.stdout.split()], check=True, timeout=60)
    result = subprocess.run([str(exe), str(port)], capture_output=True, text=True, timeout=20)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [str(int(State.AUTO_WORKING)), "13", str(int(CommandResult.ACCEPTED))]
    assert plc.job == {"job_id": 0x00010002, "tray_rows": 6, "tray_cols": 12, "cull_mask": {64}}


def test_umodbus_python_client_runs_a_job(server):
    from umodbus.client import tcp

    plc, port = server

    def call(adu):
        return tcp.send_message(adu, sock)

    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        assert call(tcp.read_input_registers(1, 0, 2)) == [0x1234, 0x5678]
        call(tcp.write_multiple_registers(1, 0, [int(Command.HOME), 1]))
        call(tcp.write_multiple_registers(1, 0, [int(Command.AUTO_ON), 2]))
        call(tcp.write_multiple_registers(1, 6, [3, 7]))
        call(tcp.write_multiple_registers(1, 32, [0b101]))
        call(tcp.write_multiple_registers(1, 4, list(struct.unpack(">HH", struct.pack(">I", 99)))))
        call(tcp.write_multiple_registers(1, 0, [int(Command.START_JOB), 3]))
        assert call(tcp.read_input_registers(1, 5, 2)) == [3, int(CommandResult.ACCEPTED)]
        plc.finish()
        assert call(tcp.read_input_registers(1, 10, 1)) == [2]
        assert call(tcp.read_input_registers(1, 64, 1)) == [0b101]


def test_mbpoll_over_rtu_through_a_pty_pair(tmp_path):
    plc = PlcDouble()
    with pty_pair(tmp_path) as (server_end, client_end):
        with ModbusService(RuntimeBinding(plc), rtu=RtuLine(server_end, 19200, "N"), unit_id=1):
            rtu = ["-m", "rtu", "-b", "19200", "-P", "none", "-a", "1", "-0", "-1", "-o", "1"]
            assert mbpoll_values(mbpoll(*rtu, "-t", "3", "-r", "0", "-c", "2", client_end)) == [0x1234, 0x5678]
            mbpoll(*rtu, "-t", "4", "-r", "0", client_end, str(int(Command.HOME)), "1")
            mbpoll(*rtu, "-t", "4", "-r", "0", client_end, str(int(Command.AUTO_ON)), "2")
            mbpoll(*rtu, "-t", "4", "-r", "6", client_end, "5", "10")
            mbpoll(*rtu, "-t", "4", "-r", "32", client_end, "6")
            mbpoll(*rtu, "-t", "4:int", "-B", "-r", "4", client_end, "5")
            mbpoll(*rtu, "-t", "4", "-r", "0", client_end, str(int(Command.START_JOB)), "3")
            state, _, ack, result = mbpoll_values(mbpoll(*rtu, "-t", "3", "-r", "3", "-c", "4", client_end))
            assert (state, ack, result) == (State.AUTO_WORKING, 3, CommandResult.ACCEPTED)
            assert plc.job["cull_mask"] == {1, 2}
