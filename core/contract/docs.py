"""docs/protocol.md: the template core/contract/protocol_template.md filled from the point map, the vocabulary,
the Modbus function table and the configuration's defaults, so the integrators' manual cannot drift from the code.

The prose lives in the template; every number in it (addresses, codes, limits, baud rate, node id, port) comes
from here. The manual must be enough on its own: an integrator with mbpoll, libmodbus or a PLC and nothing else
runs a whole job from it (the acceptance tests do exactly that).
"""

from __future__ import annotations

from pathlib import Path
from string import Template

from core.config import BusConfig
from core.contract import eds
from core.contract import modbus_device as identity
from core.contract.commands import BUSY_STATES
from core.contract.modbus_device import FUNCTIONS, MAX_PENDING_REQUESTS, MAX_READ_WRITE_REGISTERS
from core.contract.points import (
    CONTRACT_VERSION,
    HOST_NODE_ID,
    MAX_READ_REGISTERS,
    MAX_WRITE_REGISTERS,
    PDOS,
    POINTS,
    TABLES,
    TPDO_EVENT_TIMER_MS,
    WORD_ORDER_PROBE,
    Axis,
    Point,
    points_in,
    table_size,
)
from core.contract.vocabulary import ALARM_BY_NAME, ALARMS, Command, CommandResult, State
from core.tray import MAX_CELLS

TEMPLATE = Path(__file__).with_name("protocol_template.md")
LIMITS = {0x05: "value 0xFF00 (on) or 0x0000 (off)",
          0x17: f"{MAX_READ_REGISTERS} read, {MAX_READ_WRITE_REGISTERS} written (the write is done first)", 0x2B: "see below"}
TABLE_TITLES = {
    "holding_register": "Holding registers (FC03 read, FC06/FC16 write): what the host writes",
    "input_register": "Input registers (FC04 read): what the PLC reports",
    "coil": "Coils (FC01 read, FC05/FC15 write)",
    "discrete_input": "Discrete inputs (FC02 read)",
}


def _raw_range(p: Point) -> str:
    if p.type == "bitmap" or p.constant is not None:
        return ""
    low, high = p.raw_range
    return f"{low} .. {high}"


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
        "| name | PDU address | reference | type | scale | unit | range | raw range | access | CANopen | meaning |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in points_in(table):
        co = f"0x{p.canopen_index:04X}:00" + (f" {p.pdo}" if p.pdo else "")
        meaning = p.doc + (f" (codes: [{p.enum}](#{p.enum}))" if p.enum else "")
        lines.append(
            f"| `{p.name}` | {_addr(p)} | {_refs(p)} | {_type(p)} | {p.scale:g} | {p.unit} | {_range(p)} | {_raw_range(p)} "
            f"| {p.access} "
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
    CommandResult.REFUSED_BUSY: "a job, a pause or homing is in progress (states " + ", ".join(
        s.name for s in sorted(BUSY_STATES)) + ") and the command is not one of that state's; a command needing homed "
                                "axes during the first homing is REFUSED_NOT_HOMED instead",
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


def _function_rows() -> list[str]:
    lines = ["| code | function | table | per request |", "|---|---|---|---|"]
    for code, (name, table, limit, _) in FUNCTIONS.items():
        unit = "bits" if table in ("coil", "discrete_input") else "registers" if limit > 1 else "register"
        lines.append(f"| {code:02X} | {name} | {table or '-'} | {LIMITS.get(code, f'{limit} {unit}')} |")
    return lines


def _identity_rows() -> list[str]:
    lines = ["| object id | name | category | value |", "|---|---|---|---|"]
    lines += [f"| 0x{i:02X} | {name} | {'basic' if i in identity.BASIC else 'regular'} | `{value}` |"
              for i, (name, value) in sorted(identity.OBJECTS.items())]
    return lines


TABLE_TITLE = {"coil": "coils", "discrete_input": "discrete inputs", "input_register": "input registers",
               "holding_register": "holding registers"}


def _values(bus: BusConfig) -> dict[str, str]:
    """Every placeholder of the template."""
    tcp_host, _, tcp_port = bus.modbus_tcp.rpartition(":")
    values = {
        "contract_version": CONTRACT_VERSION, "modbus_tcp": bus.modbus_tcp or "off", "tcp_host": tcp_host or "127.0.0.1",
        "tcp_port": tcp_port or "502", "unit_id": bus.unit_id, "rtu_baudrate": bus.rtu_baudrate,
        "rtu_parity": bus.rtu_parity, "rtu_parity_name": {"N": "no", "E": "even", "O": "odd"}[bus.rtu_parity],
        "canopen_node": bus.canopen_node, "host_node_id": f"{HOST_NODE_ID:02X}", "word_order": bus.word_order,
        "word_order_probe": f"{WORD_ORDER_PROBE:08X}", "host_heartbeat_timeout_s": f"{bus.host_heartbeat_timeout_s:g}",
        "max_write_registers": MAX_WRITE_REGISTERS, "max_pending": MAX_PENDING_REQUESTS,
        "max_cell_index": MAX_CELLS - 1, "bitmap_bytes": MAX_CELLS // 8, "array_bytes": 2 * MAX_CELLS,
        "conformity_level": f"{identity.CONFORMITY_LEVEL:02X}",
        "table_ends": ", ".join(f"{TABLE_TITLE[t]} {table_size(t) - 1}" for t in TABLES),
        "busy_states": ", ".join(s.name for s in sorted(BUSY_STATES)),
        "heartbeat_producer_ms": eds.HEARTBEAT_PRODUCER_MS, "host_heartbeat_consumer_ms": eds.HOST_HEARTBEAT_CONSUMER_MS,
        "tpdo_event_timer_ms": TPDO_EVENT_TIMER_MS, "emcy_estop": f"{eds.EMCY_ESTOP:04X}",
        "emcy_alarm_base": f"{eds.EMCY_ALARM_BASE:04X}",
        "function_table": "\n".join(_function_rows()), "identity_table": "\n".join(_identity_rows()),
        "pdo_table": "\n".join(_pdo_rows()),
        "points": "\n".join(line for table, title in TABLE_TITLES.items()
                             for line in ["", f"### {title}", "", *_point_rows(table)]).strip("\n"),
        "codes": "\n".join([
            *_codes("Commands (`command`)", "commands", [(int(c), c.name, COMMAND_NOTES.get(c, "")) for c in Command]),
            *_codes("States (`state`)", "states", [(int(s), s.name, STATE_NOTES.get(s, "")) for s in State]),
            *_codes("Command results (`command_result`)", "results",
                    [(int(r), r.name, RESULT_NOTES.get(r, "")) for r in CommandResult]),
            *_codes("Alarms (`alarm_code`)", "alarms", [(a.code, a.name, f"{a.text}. Clear: {a.clear or '-'}") for a in ALARMS]),
            *_codes("Axes (`jog_axis`)", "axes", [(int(a), a.name, "") for a in Axis]),
        ]),
    }
    order = next(p for p in POINTS if p.name == "cull_order")
    values |= {"order_first_last": MAX_WRITE_REGISTERS - 1, "order_second_last": 2 * MAX_WRITE_REGISTERS - 1,
               "order_second_address": order.address + MAX_WRITE_REGISTERS}
    for p in POINTS:
        values |= {f"addr_{p.name}": p.address, f"last_{p.name}": p.end - 1, f"co_{p.name}": f"{p.canopen_index:04X}"}
    values |= {f"cmd_{c.name}": int(c) for c in Command}
    values |= {f"state_{s.name}": int(s) for s in State}
    values |= {f"alarm_{name}": a.code for name, a in ALARM_BY_NAME.items()}
    return {key: str(value) for key, value in values.items()}


def render_markdown(bus: BusConfig | None = None) -> str:
    """The manual for this bus configuration (default: the configuration's defaults, as docs/protocol.md)."""
    return Template(TEMPLATE.read_text()).substitute(_values(bus or BusConfig()))
