"""The emulator as a CANopen slave (canopen 2.4 LocalNode + python-can), over the point binding.

canopen's LocalNode gives the SDO server and the object dictionary; the rest a slave must do
is done here because LocalNode does not (see shared notes): NMT as a real state machine
(boot-up after every reset, PDOs only in OPERATIONAL), range checks with the right SDO abort
codes, received RPDOs routed to the binding, event-timer TPDOs (and TPDO1 at once when the
command echo or state changes), heartbeat production and consumption, EMCY on alarms.
One ticker thread does all periodic sending, so nothing depends on a bus's cyclic tasks.

Bench faults (plc_emulator.faults): every SDO request frame asks `bus_reply()` first; a slowed
one is served by the ticker once its delay has passed (later requests queue behind it, as on a
busy slave), a dropped one is carried out and its response frame never sent.
"""

from __future__ import annotations

import collections
import logging
import struct
import threading
import time

import canopen
from canopen.sdo import SdoAbortedError

from core.contract.eds import (
    EMCY_ALARM_BASE,
    EMCY_ESTOP,
    EMCY_NO_ERROR,
    HEARTBEAT_PRODUCER_MS,
    HOST_HEARTBEAT_CONSUMER_MS,
    RPDO_COB_BASE,
    SDO_ABORT,
    TPDO_COB_BASE,
    decode_value,
    encode_value,
    object_dictionary,
    pdo_struct,
    pdo_values,
)
from core.contract.points import HOST_NODE_ID, PDOS, POINTS, TPDO_EVENT_TIMER_MS
from core.contract.vocabulary import State
from core.errors import UserError
from plc_emulator.binding import Refusal, RuntimeBinding
from plc_emulator.faults import ReplyFaults

log = logging.getLogger(__name__)

NMT_BOOT, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
NMT_COMMANDS = {0x01: NMT_OPERATIONAL, 0x02: NMT_STOPPED, 0x80: NMT_PRE_OPERATIONAL, 0x81: NMT_BOOT, 0x82: NMT_BOOT}
POINT_BY_INDEX = {p.canopen_index: p for p in POINTS}
SDO_CLIENT_ABORT = 0x80  # client command specifier of an abort transfer request
TICK_S = 0.005
NOTIFIER_CYCLE_S = 0.1  # python-can's receive wait: stop() returns within it (canopen's default 1 s)


def parse_canopen_target(text: str) -> tuple[str, str, int]:
    """INTERFACE:CHANNEL[,NODE] as on the emulator's command line (e.g. socketcan:can0,5 or serial:/tmp/ttyCAN,5)."""
    interface, sep, rest = text.partition(":")
    channel, _, node = rest.partition(",")
    if not sep or not interface or not channel:
        raise UserError(f"--canopen {text!r}: expected INTERFACE:CHANNEL[,NODE], e.g. socketcan:can0,5")
    try:
        node_id = int(node) if node else 5
    except ValueError:
        raise UserError(f"--canopen {text!r}: node id {node!r} is not a number") from None
    if not 1 <= node_id <= 127:
        raise UserError(f"--canopen {text!r}: node id must be 1..127")
    return interface, channel, node_id


class CanopenSlave:
    def __init__(self, binding: RuntimeBinding, *, interface: str, channel: str, node_id: int = 5, bus_options: dict | None = None,
                 faults: ReplyFaults | None = None):
        self.binding = binding
        self.faults = faults
        self._sdo_lock = threading.Lock()
        self._sdo_held: collections.deque = collections.deque()  # (due monotonic s, drop, can_id, data, timestamp)
        self._drop_sdo_reply = False
        self.interface, self.channel, self.node_id = interface, channel, node_id
        self.bus_options = bus_options or {}
        self.nmt_state = NMT_BOOT
        self.heartbeat_ms = HEARTBEAT_PRODUCER_MS
        self.host_timeout_ms = HOST_HEARTBEAT_CONSUMER_MS
        self.host_heartbeat_t: float | None = None
        self.host_lost = False
        self._host_beats = 0
        self._network: canopen.Network | None = None
        self._node: canopen.LocalNode | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_tpdo: dict[str, tuple[bytes, float]] = {}
        self._last_alarm = (0, False)

    # ---- lifetime ---------------------------------------------------------------------
    def start(self) -> CanopenSlave:
        network = canopen.Network()
        network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        try:
            network.connect(interface=self.interface, channel=self.channel, **self.bus_options)
        except Exception as exc:  # python-can raises many kinds; all mean "this bus cannot be opened"
            raise UserError(f"CANopen {self.interface}:{self.channel}: cannot open the bus: {exc}") from None
        node = canopen.LocalNode(self.node_id, object_dictionary())
        network.add_node(node)
        # NMT and heartbeat are ours: LocalNode's NmtSlave neither boots up after a reset nor gates PDOs.
        network.unsubscribe(0, node.nmt.on_command)
        node._write_callbacks.remove(node.nmt.on_write)
        network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)  # SDO requests pass the bench faults first
        network.subscribe(node.sdo.rx_cobid, self._on_sdo_request)
        node.sdo.send_response = self._send_sdo_response
        node.add_read_callback(self._on_sdo_read)
        node.add_write_callback(self._on_sdo_write)
        network.subscribe(0, self._on_nmt)
        network.subscribe(RPDO_COB_BASE[0] + self.node_id, self._on_rpdo)
        network.subscribe(0x700 + HOST_NODE_ID, self._on_host_heartbeat)
        self._network, self._node = network, node
        self._boot()
        self._thread = threading.Thread(target=self._tick_loop, name="canopen-slave", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2)
        if self._network is not None:
            self._network.disconnect()
            self._network = None

    def __enter__(self) -> CanopenSlave:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- NMT and heartbeats -----------------------------------------------------------
    def _boot(self) -> None:
        self.nmt_state = NMT_BOOT
        self._send(0x700 + self.node_id, b"\x00")
        self._last_tpdo.clear()
        self.nmt_state = NMT_PRE_OPERATIONAL
        self._next_heartbeat_t = time.monotonic() + self.heartbeat_ms / 1000

    def _on_nmt(self, can_id, data, timestamp) -> None:
        if len(data) < 2 or data[1] not in (0, self.node_id) or data[0] not in NMT_COMMANDS:
            return
        target = NMT_COMMANDS[data[0]]
        log.info("canopen: NMT 0x%02X -> state 0x%02X", data[0], target)
        if target == NMT_BOOT:
            self._boot()
        else:
            self.nmt_state = target

    def _on_host_heartbeat(self, can_id, data, timestamp) -> None:
        self.host_heartbeat_t = time.monotonic()
        self.host_lost = False
        self._host_beats = (self._host_beats + 1) & 0xFFFF
        try:
            self.binding.write_points({"host_heartbeat": self._host_beats})
        except Refusal:
            pass

    # ---- SDO --------------------------------------------------------------------------
    def _on_sdo_request(self, can_id, data, timestamp) -> None:
        expects_reply = bool(data) and data[0] & 0xE0 != SDO_CLIENT_ABORT  # a master's abort is never answered
        fault = self.faults.bus_reply() if self.faults is not None and expects_reply else None
        if fault is not None and not fault.execute:
            return  # the PLC is booting: the request is neither carried out nor answered
        if fault is None or (not fault.delay_s and not self._sdo_held):
            self._serve_sdo(can_id, data, timestamp, drop=fault is not None and fault.drop)
            return
        with self._sdo_lock:
            self._sdo_held.append((time.monotonic() + fault.delay_s, fault.drop, can_id, bytes(data), timestamp))

    def _serve_held_sdo(self, now: float) -> None:
        while True:
            with self._sdo_lock:
                if not self._sdo_held or self._sdo_held[0][0] > now:
                    return
                _, drop, can_id, data, timestamp = self._sdo_held.popleft()
            self._serve_sdo(can_id, data, timestamp, drop=drop)

    def _serve_sdo(self, can_id, data, timestamp, *, drop: bool) -> None:
        with self._sdo_lock:  # one request at a time, whichever thread serves it
            self._drop_sdo_reply = drop
            try:
                self._node.sdo.on_request(can_id, data, timestamp)
            finally:
                self._drop_sdo_reply = False

    def _send_sdo_response(self, response) -> None:
        if self._drop_sdo_reply:
            log.info("canopen: SDO response dropped (bench fault)")
            return
        self._send(self._node.sdo.tx_cobid, bytes(response))

    def _on_sdo_read(self, index, subindex, od):
        p = POINT_BY_INDEX.get(index)
        if p is None:
            return None
        if self.nmt_state == NMT_STOPPED:
            raise SdoAbortedError(SDO_ABORT["busy"])
        raw = self.binding.read_point(p.name)
        return encode_value(p, raw) if p.type == "bitmap" or p.is_array else raw

    def _on_sdo_write(self, index, subindex, od, data) -> None:
        if index == 0x1017:
            self.heartbeat_ms = struct.unpack_from("<H", data)[0]
            return
        if index == 0x1016 and subindex == 1:
            self.host_timeout_ms = struct.unpack_from("<I", data)[0] & 0xFFFF
            return
        p = POINT_BY_INDEX.get(index)
        if p is None:
            return
        if self.nmt_state == NMT_STOPPED:
            raise SdoAbortedError(SDO_ABORT["busy"])
        try:
            raw = decode_value(p, bytes(data))
        except ValueError:
            raise SdoAbortedError(SDO_ABORT["length"]) from None
        try:
            self.binding.write_points({p.name: raw})
        except Refusal as refusal:
            raise SdoAbortedError(abort_code(raw, refusal, self.binding.raw_range(p))) from None

    # ---- PDOs -------------------------------------------------------------------------
    def _on_rpdo(self, can_id, data, timestamp) -> None:
        if self.nmt_state != NMT_OPERATIONAL:
            return
        members = PDOS["RPDO1"]
        layout = pdo_struct(members)
        if len(data) < layout.size:
            return
        values = dict(zip((p.name for p in members), layout.unpack_from(bytes(data)), strict=True))
        seq = values.pop("command_seq")
        try:
            self.binding.write_points({**values, "command_seq": seq})
        except Refusal as refusal:
            log.info("canopen: RPDO1 refused: %s", refusal)

    def _tick_loop(self) -> None:
        while not self._stop.wait(TICK_S):
            try:
                self._tick(time.monotonic())
            except Exception:  # a bus hiccup must not stop the slave
                log.exception("canopen slave tick failed")

    def _tick(self, now: float) -> None:
        self._serve_held_sdo(now)
        if self.heartbeat_ms and now >= self._next_heartbeat_t:
            self._send(0x700 + self.node_id, bytes([self.nmt_state]))
            self._next_heartbeat_t = now + self.heartbeat_ms / 1000
        if self.host_heartbeat_t is not None and self.host_timeout_ms and not self.host_lost \
                and now - self.host_heartbeat_t > self.host_timeout_ms / 1000:
            self.host_lost = True  # the binding stops seeing changes; the runtime's watchdog raises HOST_WATCHDOG
            log.warning("canopen: host heartbeat lost")
        values = self.binding.snapshot()
        self._emcy(values)
        if self.nmt_state != NMT_OPERATIONAL:
            return
        for n, name in enumerate(n for n in PDOS if n.startswith("TPDO")):
            members = PDOS[name]
            data = pdo_struct(members).pack(*pdo_values(members, values))
            last = self._last_tpdo.get(name)
            changed = n == 0 and last is not None and last[0] != data
            if last is None or changed or now - last[1] >= TPDO_EVENT_TIMER_MS / 1000:
                self._send(TPDO_COB_BASE[n] + self.node_id, data)
                self._last_tpdo[name] = (data, now)

    def _emcy(self, values: dict) -> None:
        alarm, state = int(values["alarm_code"]), int(values["state"])
        estop = state == State.ESTOP or alarm == 1
        key = (alarm, estop)
        if key == self._last_alarm:
            return
        self._last_alarm = key
        if alarm == 0 and not estop:
            code, register = EMCY_NO_ERROR, 0
        else:
            code, register = (EMCY_ESTOP if estop else EMCY_ALARM_BASE + (alarm & 0xFF)), 0x01
        self._send(0x80 + self.node_id, struct.pack("<HBHHB", code, register, alarm, state, 0))

    def _send(self, can_id: int, data: bytes) -> None:
        if self._network is not None:
            self._network.send_message(can_id, data)


def abort_code(raw, refusal: Refusal, raw_range: tuple[int, int] | None) -> int:
    """CiA 301 abort for a refused write: too high / too low against the range the machine accepts, else by kind."""
    if refusal.kind == "illegal_value" and raw_range is not None and isinstance(raw, int):
        low, high = raw_range
        if raw > high:
            return SDO_ABORT["too_high"]
        if raw < low:
            return SDO_ABORT["too_low"]
    return SDO_ABORT.get(refusal.kind, SDO_ABORT["illegal_value"])


__all__ = ["CanopenSlave", "abort_code", "parse_canopen_target"]
