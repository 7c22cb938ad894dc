"""docs/protocol.md, rendered from the point map so the integrators' manual cannot drift from the code.

The manual must be enough on its own: an integrator with mbpoll, libmodbus or a PLC and
nothing else runs a whole job from it (the acceptance tests do exactly that).
"""

from __future__ import annotations

from core.contract import eds
from core.contract.points import (
    CONTRACT_VERSION,
    MAX_READ_BITS,
    MAX_READ_REGISTERS,
    MAX_WRITE_BITS,
    MAX_WRITE_REGISTERS,
    PDOS,
    TPDO_EVENT_TIMER_MS,
    WORD_ORDER_PROBE,
    Axis,
    Point,
    point,
    points_in,
)
from core.contract.vocabulary import ALARMS, Command, CommandResult, State
from core.tray import MAX_CELLS

TABLE_TITLES = {
    "holding_register": "Holding registers (FC03 read, FC06/FC16 write): what the host writes",
    "input_register": "Input registers (FC04 read): what the PLC reports",
    "coil": "Coils (FC01 read, FC05/FC15 write)",
    "discrete_input": "Discrete inputs (FC02 read)",
}


def _range(p: Point) -> str:
    if p.type == "bitmap":
        return f"{MAX_CELLS} bits"
    if p.is_array:
        low, high = p.raw_range
        return f"{p.count} entries, each {low} .. {high}"
    if p.constant is not None:
        return f"constant 0x{p.constant:X}" if p.constant > 255 else f"constant {p.constant}"
    low, high = p.raw_range
    return f"{_num(p.from_raw(low))} .. {_num(p.from_raw(high))}"


def _num(value: float | int) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def _type(p: Point) -> str:
    if p.type == "bitmap":
        return f"bitmap ({p.count} regs)"
    if p.is_array:
        return f"u16 array ({p.count} regs)"
    return p.type


def _refs(p: Point) -> str:
    if p.count == 1:
        return f"{p.reference:05d}" if p.is_bit else str(p.reference)
    return f"{p.reference}-{p.reference + p.count - 1}"


def _addr(p: Point) -> str:
    return str(p.address) if p.count == 1 else f"{p.address}-{p.end - 1}"


def _point_rows(table: str) -> list[str]:
    lines = [
        "| name | PDU address | reference | type | scale | unit | range | access | CANopen | meaning |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in points_in(table):
        co = f"0x{p.canopen_index:04X}:00" + (f" {p.pdo}" if p.pdo else "")
        meaning = p.doc + (f" (codes: [{p.enum}](#{p.enum}))" if p.enum else "")
        lines.append(
            f"| `{p.name}` | {_addr(p)} | {_refs(p)} | {_type(p)} | {p.scale:g} | {p.unit} | {_range(p)} | {p.access} "
            f"| {co} | {meaning} |"
        )
    return lines


def _codes(title: str, anchor: str, rows: list[tuple[int, str, str]]) -> list[str]:
    lines = ["", f'<a id="{anchor}"></a>', "", f"### {title}", "", "| code | name | meaning |", "|---|---|---|"]
    lines += [f"| {code} | `{name}` | {text} |" for code, name, text in rows]
    return lines


COMMAND_NOTES = {
    Command.NONE: "does nothing (acknowledged)",
    Command.HOME: "home all axes (Z first); needed after power-up, e-stop and any alarm that loses the position",
    Command.AUTO_ON: "the conveyor runs and trays flow; the PLC waits for a job when a tray reaches the work station",
    Command.AUTO_OFF: "finish the tray in hand, then stop the belt and go IDLE",
    Command.START_JOB: "run the staged job (job_id, tray_rows, tray_cols, cull_mask) on the tray at the work station",
    Command.PAUSE: "stop after the current move; RESUME continues",
    Command.RESUME: "continue a paused job",
    Command.STOP: "finish the current cell safely, then abandon the job",
    Command.RESET_ALARM: "clear the active alarm once its cause is gone",
    Command.JOG: "move jog_axis by jog_distance (MANUAL only)",
    Command.SUPPLY_REPLACED: "a fresh supply tray is in place",
    Command.MANUAL_ON: "enter MANUAL (jog, jaw) from IDLE",
    Command.MANUAL_OFF: "leave MANUAL",
    Command.JAW_OPEN: "open the jaw (MANUAL only)",
    Command.JAW_CLOSE: "close the jaw (MANUAL only)",
    Command.ESTOP: "software e-stop, as the estop coil",
}


STATE_NOTES = {
    State.BOOT: "powered up (or after an e-stop): the axes are not homed; send HOME",
    State.HOMING: "homing, Z first",
    State.IDLE: "homed, belt stopped; AUTO_ON or MANUAL_ON",
    State.MANUAL: "JOG and the jaw by command",
    State.AUTO_WAIT_TRAY: "the belt runs; no tray at the work station yet",
    State.AUTO_WAIT_JOB: "a tray stands at the work station: send its job (an empty cull_mask lets it go)",
    State.AUTO_WORKING: "culling and replanting the job's cells, row by row",
    State.AUTO_RELEASE: "job done: the belt runs until the tray has left the work station",
    State.PAUSED: "a job or the line paused; RESUME continues",
    State.ALARM: "an alarm stopped the machine (alarm_code says which); RESET_ALARM once its cause is gone",
    State.ESTOP: "e-stop (button, coil or command): release it, RESET_ALARM, HOME",
}
RESULT_NOTES = {
    CommandResult.NONE: "no command handled yet",
    CommandResult.ACCEPTED: "the command runs",
    CommandResult.REFUSED_STATE: "not allowed in the present state",
    CommandResult.REFUSED_NOT_HOMED: "the axes are not homed: HOME first",
    CommandResult.REFUSED_BUSY: "a job (or homing) is in progress",
    CommandResult.REFUSED_INVALID_JOB: "no job_id or tray staged, or a cull_mask bit past rows x cols",
    CommandResult.REFUSED_NO_SUPPLY: "no supply tray on the supply table (supply_present 0)",
    CommandResult.REFUSED_ALARM: "an alarm is active: clear it first",
    CommandResult.REFUSED_ESTOP: "e-stop active (or still held by the button or the coil)",
    CommandResult.REFUSED_UNKNOWN_COMMAND: "no such command code",
    CommandResult.REFUSED_BAD_ARGUMENT: "a parameter for the command is out of range (e.g. a jog past the stroke)",
    CommandResult.REFUSED_TRAY_DOES_NOT_FIT: "the staged tray cannot be worked here (cells outside the strokes, or cells "
                                             "shallower than picking_depth)",
    CommandResult.REFUSED_NO_TRAY: "no tray stands at the work station yet",
}


def _pdo_rows() -> list[str]:
    lines = ["| PDO | COB-ID | bytes | content (little-endian, in this order) |", "|---|---|---|---|"]
    for n, (name, members) in enumerate(PDOS.items()):
        base = eds.TPDO_COB_BASE[n] if name.startswith("TPDO") else eds.RPDO_COB_BASE[0]
        size = sum(2 * p.count for p in members)
        content = ", ".join(f"`{p.name}` {p.type}" for p in members)
        lines.append(f"| {name} | 0x{base:03X} + node | {size} | {content} |")
    return lines


def render_markdown(word_order: str = "big", unit_id: int = 1) -> str:
    cmd = {c.name: int(c) for c in Command}
    lines = [
        f"# Bus protocol (contract version {CONTRACT_VERSION})",
        "",
        "The PLC of a cullreplant cell (or its emulator, `cullreplant emulator`) speaks Modbus TCP, Modbus RTU and",
        "CANopen with one point map. This page is generated from `core/contract/points.py`",
        "(`cullreplant protocol --markdown`); a test fails if it drifts. Machine-readable: `cullreplant protocol --json`;",
        "CANopen EDS: `cullreplant protocol --eds` (also `core/contract/cullreplant.eds`).",
        "",
        "## Connection defaults",
        "",
        "| transport | default |",
        "|---|---|",
        f"| Modbus TCP | `127.0.0.1:5020` (the emulator binds loopback unless told otherwise), unit id {unit_id} |",
        f"| Modbus RTU | 19200 baud, 8 data bits, even parity, 1 stop bit (8E1), unit id {unit_id} |",
        "| CANopen | node id 5; the host master produces its heartbeat as node 0x7F |",
        "",
        "- Wire addresses are 0-based PDU addresses per table; PLC manuals' 1-based references are given beside them",
        "  (40001 = holding register 0, 30001 = input register 0, 00001 = coil 0, 10001 = discrete input 0).",
        "  mbpoll uses references by default (`-r 1` is PDU address 0); add `-0` to give PDU addresses.",
        "- Values are scaled integers: engineering value = raw × scale (a position of raw 12345 at scale 0.01 is 123.45 mm).",
        f"- 32-bit values (u32, i32) take two registers on an even address. Word order: **{word_order}** "
        "(`big`: high word first, the Modbus norm; `little`: low word first, as Mitsubishi/XINJE PLCs; configurable with",
        "  `bus.word_order`). Check it with `word_order_probe`: input registers 0 and 1 read 0x1234, 0x5678 when high word",
        f"  first and 0x5678, 0x1234 when low word first (the value is always 0x{WORD_ORDER_PROBE:08X}).",
        "- Bitmaps: one bit per cell, row-major (cell index = (row − 1) × cols + (col − 1)); bit 0 (LSB) of the first",
        "  register is cell (1,1), bit 15 of it cell index 15, bit 0 of the second register cell index 16, and so on.",
        "- u16 arrays (`cull_order`, `cell_cycle_ms`): one u16 per register, entry k at the point's address + k; longer",
        "  than one request, so read or write them in several (a write of part of an array keeps the other entries).",
        f"- Limits per request: {MAX_READ_REGISTERS} registers read, {MAX_WRITE_REGISTERS} written, {MAX_READ_BITS} bits read,"
        f" {MAX_WRITE_BITS} written. Reads may span gaps between points (unmapped registers inside a read return 0);",
        "  a read or write that starts or ends outside the mapped area, or a write to a gap, is refused with exception 02.",
        "",
        "## Exceptions",
        "",
        "| code | when |",
        "|---|---|",
        "| 01 ILLEGAL FUNCTION | a function code the PLC does not implement |",
        "| 02 ILLEGAL DATA ADDRESS | unmapped address, a write to a read-only table, a write covering only half of a 32-bit value |",
        "| 03 ILLEGAL DATA VALUE | a value outside the point's range (e.g. a speed over its limit, a cull mask with bits past "
        "rows × cols, a tray too big, a `cull_order_length` committing an order that is not the mask's cells each once) |",
        "| 06 SERVER DEVICE BUSY | the value may not change now (parameters or a new job while a job runs) |",
        "",
        "A refused write changes nothing: every value of the request is checked before any is applied. Over RTU a request for",
        "another unit id gets no reply at all (the line may carry other slaves); over TCP it is answered with exception 0B",
        "(gateway target failed to respond). Unit id 0 over TCP and 255 are accepted as \"this device\".",
        "",
        "## Points",
    ]
    for table, title in TABLE_TITLES.items():
        lines += ["", f"### {title}", ""] + _point_rows(table)
    lines += [
        "",
        "## Codes",
        *_codes("Commands (`command`)", "commands", [(int(c), c.name, COMMAND_NOTES.get(c, "")) for c in Command]),
        *_codes("States (`state`)", "states", [(int(s), s.name, STATE_NOTES.get(s, "")) for s in State]),
        *_codes("Command results (`command_result`)", "results",
                [(int(r), r.name, RESULT_NOTES.get(r, "")) for r in CommandResult]),
        *_codes("Alarms (`alarm_code`)", "alarms", [(a.code, a.name, f"{a.text}. Clear: {a.clear or '-'}") for a in ALARMS]),
        *_codes("Axes (`jog_axis`)", "axes", [(int(a), a.name, "") for a in Axis]),
        "",
        "## Commands: the sequence handshake",
        "",
        "Write the command code to `command` (holding 0) and a *new* value to `command_seq` (holding 1). The PLC executes",
        "the command held in `command` whenever `command_seq` changes, and echoes the sequence number in `command_ack_seq`",
        "(input 5) with the outcome in `command_result` (input 6): 1 ACCEPTED, anything else a refusal (see the codes).",
        "Writing both with one FC16 request (address 0, two registers) is the usual way. Writing the same sequence number",
        "again does nothing, so a repeated write after a timeout is harmless. Poll input 5 until it equals your sequence",
        "number, then read input 6.",
        "",
        "## The job handshake",
        "",
        f"1. Once after power-up: `HOME` (command {cmd['HOME']}) and wait for `state` = IDLE ({int(State.IDLE)}); "
        f"then `AUTO_ON` ({cmd['AUTO_ON']}).",
        "2. A tray passes the camera: `capture_seq` (input 22) increases; take its picture and classify it.",
        f"3. The tray stops at the work station: `state` = AUTO_WAIT_JOB ({int(State.AUTO_WAIT_JOB)}) and "
        "`station_capture_seq` (input 23) tells",
        "   which picture it is (the `capture_seq` it had at the camera).",
        "4. Write the job: `tray_rows`, `tray_cols` (holding 6-7) first, then the `cull_mask` (holding 32 on, one bit per",
        "   cell; clear the bits of an earlier, larger job), optionally the order to work the cells in (`cull_order`,",
        "   see [The cull order](#the-cull-order)), then `job_id` (holding 4-5, a u32, never 0). While a job is",
        "   in hand (`job_id_active` not 0) these registers refuse writes with exception 06.",
        f"5. Write `command` = START_JOB ({cmd['START_JOB']}) and a new `command_seq`. The PLC checks the job "
        "(a tray stands at the work",
        "   station, the staged tray fits it, the mask lies within the tray, the axes are homed, supply is available) and",
        "   acknowledges with ACCEPTED or a refusal code (REFUSED_NO_TRAY, REFUSED_INVALID_JOB, REFUSED_TRAY_DOES_NOT_FIT,",
        "   REFUSED_NOT_HOMED, REFUSED_NO_SUPPLY); a refused start changes nothing. A second START_JOB while a job runs",
        "   is refused (REFUSED_BUSY).",
        f"6. While it runs (`state` = AUTO_WORKING, {int(State.AUTO_WORKING)}): `job_id_active`, `cells_done`, "
        "the counters and the per-cell bitmaps",
        "   `cell_done_mask`, `cell_cull_failed_mask`, `cell_replant_failed_mask` (input 64, 128, 192) show progress.",
        "   At every read `cells_done` = `replanted_ok` + `cull_failed` + `replant_failed`.",
        "7. The job has ended when `job_id_active` returns to 0; the counters, bitmaps, `job_time_ms` and `cell_cycle_ms`",
        "   keep its results until the next job is accepted, and `last_job_id` says which job they belong to.",
        f"   The PLC then releases the tray (AUTO_RELEASE, {int(State.AUTO_RELEASE)}, then AUTO_WAIT_TRAY,",
        f"   {int(State.AUTO_WAIT_TRAY)}). A job ended by STOP, or any job with `plc.hold_tray_after_job` set, leaves the",
        "   tray standing (AUTO_WAIT_JOB) for a further job; a job with an empty `cull_mask` lets it go.",
        "   A cell is done well when its bit is set in `cell_done_mask` and in neither failure bitmap.",
        "",
        "Example with mbpoll (TCP; 5×10 tray, cull cells (1,1) and (2,3) = indices 0 and 12, job 7, sequence 1):",
        "",
        "```sh",
        "mbpoll -m tcp -p 5020 -a 1 -0 -t 4 -r 6 -1 127.0.0.1 5 10        # tray_rows, tray_cols",
        "mbpoll -m tcp -p 5020 -a 1 -0 -t 4 -r 32 -1 127.0.0.1 4097       # cull_mask: bits 0 and 12 = 0x1001",
        "mbpoll -m tcp -p 5020 -a 1 -0 -t 4:int -B -r 4 -1 127.0.0.1 7    # job_id (32-bit, high word first)",
        f"mbpoll -m tcp -p 5020 -a 1 -0 -t 4 -r 0 -1 127.0.0.1 {cmd['START_JOB']} 1         # command START_JOB, command_seq 1",
        "mbpoll -m tcp -p 5020 -a 1 -0 -t 3 -r 3 -c 4 -1 127.0.0.1         # state, alarm_code, command_ack_seq, command_result",
        "```",
        "",
        "<a id=\"the-cull-order\"></a>",
        "",
        "## The cull order",
        "",
        "Without an order the PLC works the cells row by row (the paper's order). To give another (a host's optimized",
        f"path), write the cells' indices in working order to `cull_order` (holding {point('cull_order').address} on, one "
        "0-based row-major index per register)",
        f"after `cull_mask`, then their number to `cull_order_length` (holding {point('cull_order_length').address}). "
        f"One FC16 request carries at most {MAX_WRITE_REGISTERS}",
        f"registers, so a longer order takes several requests: entries 0-{MAX_WRITE_REGISTERS - 1} at address "
        f"{point('cull_order').address}, entries {MAX_WRITE_REGISTERS}-{2 * MAX_WRITE_REGISTERS - 1} at "
        f"{point('cull_order').address + MAX_WRITE_REGISTERS}, and so on. Each",
        f"entry must lie in 0 .. {MAX_CELLS - 1} (exception 03 otherwise); nothing is checked against the job until "
        "`cull_order_length` is written:",
        "that write commits the order and is refused with exception 03 (and nothing changes) unless the first",
        "`cull_order_length` entries are exactly the cells of `cull_mask`, each once. 0 means row-major. Writing",
        "`cull_mask` sets `cull_order_length` back to 0, so an integrator who never uses the order is never surprised;",
        "entries past the length are ignored. All of them refuse writes with exception 06 while a job is in hand.",
        "",
        "Example (the job above, cell 12 before cell 0):",
        "",
        "```sh",
        f"mbpoll -m tcp -p 5020 -a 1 -0 -t 4 -r {point('cull_order').address} -1 127.0.0.1 12 0      "
        "# cull_order entries 0 and 1",
        f"mbpoll -m tcp -p 5020 -a 1 -0 -t 4 -r {point('cull_order_length').address} -1 127.0.0.1 2          "
        "# cull_order_length: check and commit",
        "```",
        "",
        "## PLC clock and cycle times",
        "",
        f"`plc_time_ms` (input {point('plc_time_ms').address}-{point('plc_time_ms').end - 1}, u32) is the PLC's own "
        "clock in milliseconds (an emulator's emulated time at any",
        "speed factor); `job_time_ms` is how long the job of `last_job_id` took from its START_JOB to its end (waits",
        f"included), and `cell_cycle_ms` (input {point('cell_cycle_ms').address} on, one register per cell index) each "
        "cell's cycle: the sum of its",
        "steps from the move over the cell to the lift after replanting, waits for the operator excluded. Cycle times",
        "are final once the job has ended; a host reads the registers of the job's cells once then.",
        "",
        "## Heartbeats",
        "",
        f"- Host → PLC: change `host_heartbeat` (holding {point('host_heartbeat').address}) at least every",
        "  `bus.host_heartbeat_timeout_s` (default 2 s; e.g. write a counter every 0.5 s). Once a host has written it, the",
        "  watchdog runs in every state but ALARM and ESTOP: when it stops changing the PLC lifts the jaw to the safe",
        "  height, stops and raises alarm HOST_WATCHDOG (2); clear it with RESET_ALARM. A peer that never writes",
        "  `host_heartbeat` (a commissioning tool) is not watched.",
        "- The watchdog's timeout runs in two clocks at once: it trips only when the host has been silent for",
        "  `bus.host_heartbeat_timeout_s` both in PLC time and in wall-clock time. On a real PLC they are the same; an",
        "  emulator at speed factor 0 or N > 1 (time faster than the host's) waits for the wall clock, one below 1 for",
        "  its own.",
        f"- PLC → host: `plc_heartbeat` (input {point('plc_heartbeat').address}) changes every scan; a host that sees it "
        "stall, or its requests time out, has lost the PLC.",
        "",
        "## CANopen",
        "",
        "Every point is one object in the manufacturer area (index in the tables above, subindex 0), with the same raw",
        f"integer as on Modbus (little-endian on CAN). Bitmaps are OCTET_STRINGs of {MAX_CELLS // 8} bytes "
        "(segmented SDO): byte k bit b is",
        f"cell index 8k + b. u16 arrays are OCTET_STRINGs of up to {2 * MAX_CELLS} bytes, entry k in bytes 2k, 2k + 1 "
        "(low byte first): a",
        "write of 2n bytes (one segmented SDO download) sets entries 0 .. n-1 and keeps the rest; a read gives them all.",
        f"The cull order takes two SDOs as on Modbus: `cull_order` (0x{point('cull_order').canopen_index:04X}), then "
        f"`cull_order_length` (0x{point('cull_order_length').canopen_index:04X}), whose",
        "refusal aborts with 0x06090030. Points past address 255 of their table name their own index (see the tables).",
        "",
        "- NMT: the slave sends its boot-up message (0x700 + node, data 0x00) at start and after every reset command, then",
        "  is PRE-OPERATIONAL; PDOs are sent and received only in OPERATIONAL (NMT start, 0x01); SDO works in both.",
        f"- Heartbeat: the slave produces its heartbeat every {eds.HEARTBEAT_PRODUCER_MS} ms (0x1017). It consumes the host",
        f"  master's heartbeat (node 0x7F, 0x1016 sub 1, {eds.HOST_HEARTBEAT_CONSUMER_MS} ms): every heartbeat received",
        "  counts as a change of `host_heartbeat`, and its loss raises HOST_WATCHDOG like the Modbus watchdog.",
        f"- TPDOs carry the status with an event timer of {TPDO_EVENT_TIMER_MS} ms (0x1800-0x1803 sub 5), and at once when",
        "  their content changes; RPDO1 carries a command (command, command_seq, host_heartbeat) in one frame.",
        "",
        *_pdo_rows(),
        "",
        "- Commands by SDO: write `command` (0x2000), then `command_seq` (0x2001); read the ack at 0x2105 / 0x2106.",
        "- An SDO reads one object: values read one after another may come from different PLC scans (a cell may finish",
        "  between `cells_done` and `replanted_ok`); the points of one TPDO, and of one Modbus read, are from one scan.",
        "- Refused SDO writes abort with 0x06010002 (read-only), 0x06090031 (value too high), 0x06090032 (value too low),",
        "  0x06090030 (invalid value, e.g. mask bits past the tray), 0x08000022 (busy: not in the present state).",
        f"- EMCY (0x80 + node): 0x{eds.EMCY_ESTOP:04X} on e-stop, 0x{eds.EMCY_ALARM_BASE:04X} + alarm code on any other alarm,",
        "  0x0000 when the alarm is cleared; bytes 3-4 of the manufacturer field carry the alarm code, 5-6 the state.",
        "- On a real machine use `socketcan` with a USB-CAN adapter (`--canopen socketcan:can0,5`), so `candump`,",
        "  `cansend` or PCAN-View can watch the bus. Without kernel CAN the emulator and host also work over python-can's",
        "  `serial` interface through a pseudo-terminal pair (`socat pty,raw,echo=0,link=A pty,raw,echo=0,link=B`),",
        "  `remote` (python-can-remote) or, in one process, `virtual`.",
        "",
    ]
    return "\n".join(lines)
