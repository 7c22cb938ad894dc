"""CANopen master transport for PlcClient: SDO for points, NMT, heartbeats both ways, TPDO cache, EMCY log.

The host produces its own NMT heartbeat (node 0x7F) so the PLC's consumer notices a dead
host, and watches the slave's heartbeat so the host notices a dead PLC. Points are read and
written by SDO (reads retried after a timeout, writes never repeated); TPDOs keep a cache of
the status the slave broadcasts (`pdo_status()`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Mapping

import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from core.contract.eds import SDO_ABORT, TPDO_COB_BASE, decode_value, encode_value, object_dictionary, pdo_struct
from core.contract.points import HOST_NODE_ID, PDOS, point
from host.bus.errors import BusRefused, BusTimeout, LinkLost

log = logging.getLogger(__name__)
ABORT_KIND = {code: kind for kind, code in SDO_ABORT.items()}
NOTIFIER_CYCLE_S = 0.1  # python-can's receive wait: close() returns within it (canopen's default 1 s)
NMT_STATE = {0x00: "BOOT", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}


class CanopenIO:
    """PointIO over SDO, with the master's NMT and heartbeat duties."""

    def __init__(self, interface: str, channel: str, *, node: int = 5, timeout_s: float = 0.5, retries: int = 2,
                 heartbeat_s: float = 0.2, start: bool = True, bus_options: dict | None = None):
        self.description = f"canopen://{interface}/{channel}?node={node}"
        self.retries = retries
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        try:
            self.network.connect(interface=interface, channel=channel, **(bus_options or {}))
        except Exception as exc:  # python-can raises many kinds; all mean "cannot open this bus"
            raise LinkLost(f"{self.description}: cannot open the bus: {exc}") from None
        self.node = canopen.RemoteNode(node, object_dictionary())
        self.node.sdo.RESPONSE_TIMEOUT = timeout_s
        self.node.sdo.MAX_RETRIES = 1  # canopen counts attempts: 1 = send once (0 would re-send for ever); we retry reads
        self.network.add_node(self.node)
        self.slave_state: int | None = None
        self.slave_heartbeat_t: float | None = None
        self.boot_ups = 0
        self.emcy: list[tuple[float, int, bytes]] = []
        self.pdo_cache: dict[str, tuple[float, dict]] = {}
        self._seen = threading.Event()
        self.network.subscribe(0x700 + node, self._on_heartbeat)
        self.network.subscribe(0x80 + node, self._on_emcy)
        for n, name in enumerate(p for p in PDOS if p.startswith("TPDO")):
            self.network.subscribe(TPDO_COB_BASE[n] + node, self._pdo_handler(name))
        self._beat = self.network.send_periodic(0x700 + HOST_NODE_ID, b"\x05", heartbeat_s)
        if start:
            self.start_node(timeout_s=max(1.0, 5 * timeout_s))

    # ---- NMT / heartbeat ----------------------------------------------------------------
    def start_node(self, timeout_s: float = 2.0) -> None:
        """Wait for the slave's heartbeat (or boot-up), then put it in OPERATIONAL so PDOs flow."""
        if not self._seen.wait(timeout_s):
            raise LinkLost(f"{self.description}: no heartbeat from node {self.node.id} in {timeout_s:g} s")
        self.nmt(0x01)

    def stop_heartbeat(self) -> None:
        """Stop producing the host's NMT heartbeat (the PLC then raises HOST_WATCHDOG, as for a dead host)."""
        self._beat.stop()

    def nmt(self, command: int) -> None:
        """Send an NMT command to the slave (0x01 start, 0x02 stop, 0x80 pre-operational, 0x81 reset node)."""
        self.network.send_message(0, bytes([command, self.node.id]))

    def _on_heartbeat(self, can_id, data, timestamp) -> None:
        if not data:
            return
        if data[0] == 0:
            self.boot_ups += 1
        self.slave_state = data[0]
        self.slave_heartbeat_t = time.monotonic()
        self._seen.set()

    def heartbeat_age_s(self) -> float:
        """Seconds since the slave's last heartbeat (inf before the first)."""
        return float("inf") if self.slave_heartbeat_t is None else time.monotonic() - self.slave_heartbeat_t

    def _on_emcy(self, can_id, data, timestamp) -> None:
        code = int.from_bytes(bytes(data[:2]), "little")
        self.emcy.append((time.monotonic(), code, bytes(data)))

    def _pdo_handler(self, name: str):
        members = PDOS[name]
        layout = pdo_struct(members)

        def handle(can_id, data, timestamp) -> None:
            if len(data) >= layout.size:
                values = dict(zip((p.name for p in members), layout.unpack_from(bytes(data)), strict=True))
                self.pdo_cache[name] = (time.monotonic(), values)

        return handle

    def pdo_status(self) -> dict:
        """The latest value of every TPDO-carried point (empty until the slave is OPERATIONAL)."""
        merged: dict = {}
        for _, values in self.pdo_cache.values():
            merged.update(values)
        return merged

    # ---- PointIO ------------------------------------------------------------------------
    def read(self, names: Iterable[str]) -> dict:
        values = {}
        for name in names:
            p = point(name)
            values[name] = decode_value(p, self._sdo(f"read {name}", lambda p=p: self.node.sdo.upload(p.canopen_index, 0),
                                                     retry=True))
        return values

    def read_area(self, name: str, first: int, count: int) -> list[int]:
        """Entries first .. first + count - 1 of a u16 array (one segmented SDO upload of the whole object)."""
        p = point(name)
        if not p.is_array or first < 0 or count < 0 or first + count > p.count:
            raise ValueError(f"{name}: entries {first}+{count} are not part of a {p.count}-entry array")
        return list(self.read([name])[name][first:first + count])

    def write(self, values: Mapping) -> None:
        for name, raw in values.items():
            p = point(name)
            data = encode_value(p, raw)
            self._sdo(f"write {name}", lambda p=p, data=data: self.node.sdo.download(p.canopen_index, 0, data), retry=False)

    def _sdo(self, what: str, request, *, retry: bool):
        attempts = self.retries + 1 if retry else 1
        for attempt in range(attempts):
            try:
                return request()
            except SdoAbortedError as exc:
                kind = ABORT_KIND.get(exc.code, f"abort_{exc.code:08x}")
                raise BusRefused(f"{self.description}: {what} refused: SDO abort 0x{exc.code:08X} ({kind})", exc.code,
                                 kind) from None
            except SdoCommunicationError as exc:
                if attempt + 1 == attempts:
                    raise BusTimeout(f"{self.description}: {what}: no answer ({exc})") from None

    def close(self) -> None:
        try:
            self._beat.stop()
        except Exception:  # already stopped with the bus
            pass
        self.network.disconnect()


def canopen_io(interface: str, channel: str, **options) -> CanopenIO:
    return CanopenIO(interface, channel, **options)
