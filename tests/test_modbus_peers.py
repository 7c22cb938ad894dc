"""Independent Modbus peers (not pymodbus) run a whole job against `cullreplant emulator` as its own process,
knowing only docs/protocol.md.

mbpoll and libmodbus come from Debian, uModbus from PyPI. Every address and code a peer uses is read out of the
manual here (the C client gets them as #defines), so the manual is shown to be enough on its own. "Whole job":
home, auto on, wait for the bench world's tray at the work station, write tray spec + cull mask + job id, start
with a new command_seq, see it accepted (and a second start refused as busy), poll progress until the job is done,
and check that the counters add up at every poll.
"""

import re
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass, field

import pytest
from bus_helpers import ROOT, emulator_process, free_port, pty_pair

pytestmark = [pytest.mark.external, pytest.mark.slow]
SPEED = "20"  # emulated seconds per wall second: a job lasts long enough to be watched and refused a second start
JOB_TIMEOUT_S = 60.0  # wall clock


@dataclass
class Manual:
    """What an integrator takes from docs/protocol.md: each point's table, address, size and type, and the codes."""

    points: dict[str, tuple[str, int, int, str]] = field(default_factory=dict)  # name -> (table, address, count, type)
    codes: dict[str, dict[str, int]] = field(default_factory=dict)  # "commands" | "states" | "results" -> name -> code

    def address(self, name: str) -> int:
        return self.points[name][1]


TABLE_OF_SECTION = {"Holding registers": "holding", "Input registers": "input", "Coils": "coil", "Discrete inputs": "discrete"}
CODES_OF_SECTION = {"Commands": "commands", "States": "states", "Command results": "results"}


def read_manual(text: str) -> Manual:
    manual, section = Manual(), ""
    for line in text.splitlines():
        if line.startswith("### "):
            section = line[4:]
            continue
        table = next((t for title, t in TABLE_OF_SECTION.items() if section.startswith(title)), None)
        row = re.match(r"\| `(\w+)` \| (\d+)(?:-(\d+))? \| [\d-]+ \| (\w+)", line)
        if table and row:
            first, last = int(row[2]), int(row[3] or row[2])
            manual.points[row[1]] = (table, first, last - first + 1, row[4])
        codes = next((c for title, c in CODES_OF_SECTION.items() if section.startswith(title)), None)
        row = re.match(r"\| (\d+) \| `(\w+)` \|", line)
        if codes and row:
            manual.codes.setdefault(codes, {})[row[2]] = int(row[1])
    return manual


MANUAL = read_manual((ROOT / "docs" / "protocol.md").read_text())
MAX_WRITE = int(re.search(r"One FC16 request carries at most (\d+)", (ROOT / "docs" / "protocol.md").read_text())[1])
STATUS_SPAN = ("state", "station_capture_seq")  # one request: every status word, from one PLC scan


def test_the_manual_gives_what_an_integrator_needs():
    needed = ["command", "command_seq", "job_id", "tray_rows", "tray_cols", "cull_mask", "word_order_probe", "state",
              "command_ack_seq", "command_result", "job_id_active", "cells_done", "culled_ok", "cull_failed",
              "replanted_ok", "replant_failed", "station_capture_seq", "cell_done_mask", "cell_cull_failed_mask"]
    assert set(needed) <= set(MANUAL.points)
    assert MANUAL.address("command_seq") == MANUAL.address("command") + 1  # both in one request
    assert MANUAL.points["job_id"][2:] == (2, "u32") and MANUAL.points["cull_mask"][3] == "bitmap"
    assert {"HOME", "AUTO_ON", "START_JOB"} <= set(MANUAL.codes["commands"])
    assert {"ACCEPTED", "REFUSED_BUSY"} <= set(MANUAL.codes["results"])
    assert {"IDLE", "AUTO_WAIT_JOB", "AUTO_WORKING"} <= set(MANUAL.codes["states"])


class Integrator:
    """A whole job from the manual, over any peer that reads input registers and writes holding registers."""

    def __init__(self, peer, manual: Manual = MANUAL):
        self.peer, self.m = peer, manual
        self.seq = 0
        self.polls: list[dict] = []

    def status(self) -> dict:
        first = self.m.address(STATUS_SPAN[0])
        last = self.m.address(STATUS_SPAN[1])
        words = self.peer.read_input(first, last - first + 1)
        values = {}
        for name, (table, address, count, _) in self.m.points.items():
            if table == "input" and first <= address and address + count - 1 <= last:
                part = words[address - first: address - first + count]
                values[name] = part[0] << 16 | part[1] if count == 2 else part[0]  # high word first (the default)
        return values

    def command(self, name: str) -> str:
        self.seq = (self.seq + 1) & 0xFFFF
        self.peer.write_holding(self.m.address("command"), [self.m.codes["commands"][name], self.seq])
        deadline = time.monotonic() + 5
        while (status := self.status())["command_ack_seq"] != self.seq:
            assert time.monotonic() < deadline, f"{name} (seq {self.seq}) not acknowledged"
        return {code: n for n, code in self.m.codes["results"].items()}[status["command_result"]]

    def wait_state(self, name: str) -> dict:
        deadline = time.monotonic() + JOB_TIMEOUT_S
        while (status := self.status())["state"] != self.m.codes["states"][name]:
            assert time.monotonic() < deadline, f"state {name} not reached: {status}"
            time.sleep(0.02)
        return status

    def bitmap(self, name: str, words: int) -> frozenset[int]:
        registers = self.peer.read_input(self.m.address(name), words)
        return frozenset(16 * k + b for k, word in enumerate(registers) for b in range(16) if word >> b & 1)

    def whole_job(self, job_id: int, rows: int, cols: int, cells: frozenset[int], order: list[int] | None = None) -> dict:
        """order: written as the manual says (entries in requests of at most MAX_WRITE, then the length); the cells
        must then finish in that order (two finishing between polls may tie)."""
        self.seq = self.status()["command_ack_seq"]
        assert self.command("HOME") == "ACCEPTED"
        self.wait_state("IDLE")
        assert self.command("AUTO_ON") == "ACCEPTED"
        assert self.wait_state("AUTO_WAIT_JOB")["station_capture_seq"] >= 1  # the picture of the tray standing there
        words = (rows * cols + 15) // 16
        mask = [sum(1 << (i % 16) for i in cells if i // 16 == k) for k in range(words)]
        self.peer.write_holding(self.m.address("tray_rows"), [rows])
        self.peer.write_holding(self.m.address("tray_cols"), [cols])
        self.peer.write_holding(self.m.address("cull_mask"), mask)
        for k in range(0, len(order or []), MAX_WRITE):
            self.peer.write_holding(self.m.address("cull_order") + k, order[k:k + MAX_WRITE])
        if order:
            self.peer.write_holding(self.m.address("cull_order_length"), [len(order)])
        self.peer.write_holding(self.m.address("job_id"), [job_id >> 16, job_id & 0xFFFF])
        assert self.command("START_JOB") == "ACCEPTED"
        assert self.command("START_JOB") == "REFUSED_BUSY"
        deadline = time.monotonic() + JOB_TIMEOUT_S
        finished_at: dict[int, int] = {}  # cell -> the poll that first saw it done
        while True:
            status = self.status()
            self.polls.append(status)
            if order:
                for cell in self.bitmap("cell_done_mask", words) - set(finished_at):
                    finished_at[cell] = len(self.polls)
            assert status["job_id_active"] in (job_id, 0) and status["cells_done"] <= len(cells), status
            assert status["cells_done"] == status["replanted_ok"] + status["cull_failed"] + status["replant_failed"], status
            if status["job_id_active"] == 0:
                break
            assert time.monotonic() < deadline, f"job not done: {status}"
            time.sleep(0.02)
        done = [p["cells_done"] for p in self.polls]
        assert done == sorted(done) and done[-1] == len(cells)
        if order:
            assert [finished_at[c] for c in order] == sorted(finished_at[c] for c in order), (order, finished_at)
        assert self.bitmap("cell_done_mask", words) == cells
        failed = self.bitmap("cell_cull_failed_mask", words) | self.bitmap("cell_replant_failed_mask", words)
        assert failed <= cells and len(failed) == status["cull_failed"] + status["replant_failed"]
        assert status["state"] != self.m.codes["states"]["AUTO_WORKING"]
        return status


def mbpoll(*args, timeout=10, check=True):
    if shutil.which("mbpoll") is None:
        pytest.skip("mbpoll is not installed (make test installs it)")
    result = subprocess.run(["mbpoll", *args], capture_output=True, text=True, timeout=timeout)
    if check:
        assert result.returncode == 0, result.stdout + result.stderr
    return result


class Mbpoll:
    """mbpoll, one process per request as an integrator types it: `-0` PDU addresses, `-1` one poll."""

    def __init__(self, connection: list[str], target: str):
        self.connection, self.target = [*connection, "-a", "1", "-0", "-1"], target

    def read_input(self, address: int, count: int) -> list[int]:
        out = mbpoll(*self.connection, "-t", "3", "-r", str(address), "-c", str(count), self.target).stdout
        return [int(line.split("]:")[1].split()[0], 0) & 0xFFFF for line in out.splitlines() if line.startswith("[")]

    def write_holding(self, address: int, values: list[int]) -> None:
        mbpoll(*self.connection, "-t", "4", "-r", str(address), self.target, *map(str, values))


class Umodbus:
    def __init__(self, sock: socket.socket):
        from umodbus.client import tcp

        self.tcp, self.sock = tcp, sock

    def read_input(self, address: int, count: int) -> list[int]:
        return self.tcp.send_message(self.tcp.read_input_registers(1, address, count), self.sock)

    def write_holding(self, address: int, values: list[int]) -> None:
        self.tcp.send_message(self.tcp.write_multiple_registers(1, address, values), self.sock)


def _tcp_emulator(tmp_path):
    port = free_port()
    return port, emulator_process("--modbus-tcp", f"127.0.0.1:{port}", "--speed-factor", SPEED, folder=tmp_path)


def test_mbpoll_runs_a_whole_job_over_tcp(tmp_path):
    port, emulator = _tcp_emulator(tmp_path)
    with emulator:
        peer = Mbpoll(["-m", "tcp", "-p", str(port)], "127.0.0.1")
        assert peer.read_input(MANUAL.address("word_order_probe"), 2) == [0x1234, 0x5678]
        refused = mbpoll(*peer.connection, "-t", "4", "-r", str(MANUAL.address("tray_cols")), "127.0.0.1", "65", check=False)
        assert "Illegal data value" in refused.stdout + refused.stderr  # 03: more columns than the map allows
        final = Integrator(peer).whole_job(70007, 5, 10, frozenset({0, 12, 23, 34, 45, 49}))
    assert final["cells_done"] == 6


def test_umodbus_python_client_runs_a_whole_job(tmp_path):
    port, emulator = _tcp_emulator(tmp_path)
    with emulator, socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        peer = Umodbus(sock)
        assert peer.read_input(MANUAL.address("word_order_probe"), 2) == [0x1234, 0x5678]
        final = Integrator(peer).whole_job(0x00010002, 5, 10, frozenset({1, 2, 17, 40}), order=[40, 2, 17, 1])
    assert final["cells_done"] == 4


def test_mbpoll_runs_a_whole_job_over_rtu_through_a_pty_pair_while_tcp_serves_the_same_plc(tmp_path):
    from host.bus import connect

    port, cells = free_port(), frozenset({3, 9, 21, 30, 38, 44})
    with pty_pair(tmp_path) as (server_end, client_end):
        with emulator_process("--modbus-tcp", f"127.0.0.1:{port}", "--modbus-rtu", f"{server_end},19200,N",
                              "--speed-factor", SPEED, folder=tmp_path):
            peer = Mbpoll(["-m", "rtu", "-b", "19200", "-P", "none", "-o", "1"], client_end)
            assert peer.read_input(MANUAL.address("word_order_probe"), 2) == [0x1234, 0x5678]
            final = Integrator(peer).whole_job(5, 5, 10, cells)
            with connect(f"modbus-tcp://127.0.0.1:{port}") as tcp:
                assert tcp.read_status().cells_done == final["cells_done"] == 6
                assert tcp.read_cell_results().done == cells


C_CLIENT = r"""
#include <errno.h>
#include <modbus.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>
/* A PLC integrator's whole job; the #defines are docs/protocol.md's addresses and codes. */
%(defines)s
#define CELLS 3          /* cells 0, 12 and 49 of a 5x10 tray: bits 0 and 12 of word 0, bit 1 of word 3 */
#define JOB_HIGH 0x0001  /* job_id 0x00010002, high word first */
#define JOB_LOW 0x0002

static modbus_t *ctx;
static uint16_t seq;

static int command(uint16_t code) {  /* write command + a new seq in one request, wait for the echo */
    uint16_t words[2] = {code, ++seq}, ack[2];
    if (modbus_write_registers(ctx, HR_COMMAND, 2, words) != 2) return -1;
    for (int i = 0; i < 5000; i++) {
        if (modbus_read_input_registers(ctx, IR_COMMAND_ACK_SEQ, 2, ack) != 2) return -1;
        if (ack[0] == seq) return ack[1];
        usleep(1000);
    }
    return -1;
}

static int wait_state(uint16_t state) {
    uint16_t now;
    for (int i = 0; i < 6000; i++) {
        if (modbus_read_input_registers(ctx, IR_STATE, 1, &now) != 1) return -1;
        if (now == state) return 0;
        usleep(10000);
    }
    return -1;
}

#define AT(name) (IR_##name - IR_STATE)

int main(int argc, char **argv) {
    uint16_t probe[2], st[IR_SUPPLY_REMAINING - IR_STATE + 1], done[4];
    uint16_t tray[2] = {5, 10}, mask[4] = {0x1001, 0, 0, 0x0002}, job[2] = {JOB_HIGH, JOB_LOW};
    ctx = modbus_new_tcp("127.0.0.1", atoi(argv[1]));
    if (ctx == NULL || modbus_connect(ctx) == -1) { fprintf(stderr, "connect failed\n"); return 2; }
    modbus_set_slave(ctx, 1);
    if (modbus_read_input_registers(ctx, IR_WORD_ORDER_PROBE, 2, probe) != 2 || probe[0] != 0x1234) return 3;
    if (modbus_read_input_registers(ctx, IR_COMMAND_ACK_SEQ, 1, &seq) != 1) return 3;
    if (command(CMD_HOME) != RES_ACCEPTED || wait_state(ST_IDLE)) return 4;
    if (command(CMD_AUTO_ON) != RES_ACCEPTED || wait_state(ST_AUTO_WAIT_JOB)) return 5;
    if (modbus_write_register(ctx, HR_TRAY_COLS, 65) != -1 || errno != EMBXILVAL) return 6;  /* 03 */
    if (modbus_write_registers(ctx, HR_TRAY_ROWS, 1, &tray[0]) != 1) return 6;
    if (modbus_write_registers(ctx, HR_TRAY_COLS, 1, &tray[1]) != 1) return 6;
    if (modbus_write_registers(ctx, HR_CULL_MASK, 4, mask) != 4) return 6;
    if (modbus_write_registers(ctx, HR_JOB_ID, 2, job) != 2) return 6;
    if (command(CMD_START_JOB) != RES_ACCEPTED) return 7;
    if (command(CMD_START_JOB) != RES_REFUSED_BUSY) return 8;
    for (int i = 0;; i++) {
        if (i > 6000 || modbus_read_input_registers(ctx, IR_STATE, sizeof st / 2, st) != (int)(sizeof st / 2)) return 9;
        if (st[AT(CELLS_DONE)] > CELLS) return 10;
        if (st[AT(CELLS_DONE)] != st[AT(REPLANTED_OK)] + st[AT(CULL_FAILED)] + st[AT(REPLANT_FAILED)]) return 11;
        if (st[AT(JOB_ID_ACTIVE)] == 0 && st[AT(JOB_ID_ACTIVE) + 1] == 0) break;
        usleep(10000);
    }
    if (modbus_read_input_registers(ctx, IR_CELL_DONE_MASK, 4, done) != 4) return 12;
    printf("%%u %%u %%u %%u %%u %%04x %%04x\n", st[AT(STATE)], st[AT(CELLS_DONE)], st[AT(CULL_FAILED)],
           st[AT(REPLANTED_OK)], st[AT(REPLANT_FAILED)], done[0], done[3]);
    modbus_close(ctx);
    modbus_free(ctx);
    return 0;
}
"""


def _c_defines(manual: Manual) -> str:
    prefix = {"holding": "HR", "input": "IR"}
    lines = [f"#define {prefix[table]}_{name.upper()} {address}" for name, (table, address, _, _) in manual.points.items()
             if table in prefix]
    for kind, short in (("commands", "CMD"), ("states", "ST"), ("results", "RES")):
        lines += [f"#define {short}_{name} {code}" for name, code in manual.codes[kind].items()]
    return "\n".join(lines)


def test_libmodbus_c_client_runs_a_whole_job(tmp_path):
    if shutil.which("gcc") is None or shutil.which("pkg-config") is None:
        pytest.skip("gcc/pkg-config not installed")
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", "libmodbus"], capture_output=True, text=True)
    if flags.returncode != 0:
        pytest.skip("libmodbus-dev is not installed (make test installs it)")
    source, exe = tmp_path / "job.c", tmp_path / "job"
    source.write_text(C_CLIENT % {"defines": _c_defines(MANUAL)})
    subprocess.run(["gcc", "-Wall", "-Werror", str(source), "-o", str(exe), *flags.stdout.split()], check=True, timeout=60)
    port, emulator = _tcp_emulator(tmp_path)
    with emulator:
        result = subprocess.run([str(exe), str(port)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, (result.returncode, result.stderr)
    state, cells_done, cull_failed, replanted_ok, replant_failed, done0, done3 = result.stdout.split()
    assert int(state) != MANUAL.codes["states"]["AUTO_WORKING"]
    assert int(cells_done) == 3 == int(cull_failed) + int(replanted_ok) + int(replant_failed)
    assert (done0, done3) == ("1001", "0002")
