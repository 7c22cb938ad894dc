"""Host-side bus clients: `connect(url)` gives a PlcClient over Modbus TCP, Modbus RTU or CANopen.

    with connect("modbus-tcp://127.0.0.1:5020") as plc:
        plc.start_heartbeat()
        result = plc.submit_job(7, 5, 10, cells={0, 12})

URLs: modbus-tcp://HOST:PORT, modbus-rtu:///dev/ttyUSB0?baud=19200&parity=E, canopen://socketcan/can0?node=5
(options: unit, word_order, timeout_s, retries, baud, parity, node, heartbeat_s).
"""

from __future__ import annotations

from core.contract.status import PlcStatus
from host.bus.client import CellResults, PlcClient
from host.bus.errors import BadUrl, BusError, BusRefused, BusTimeout, LinkLost
from host.bus.url import BusUrl, parse_url


def connect(url: str, *, check: bool = True, timeout_s: float | None = None, retries: int | None = None) -> PlcClient:
    """Open the transport a URL names; with check=True verify the word order and contract version first."""
    parsed = parse_url(url)
    timeout = parsed.option("timeout_s", 0.5 if timeout_s is None else timeout_s)
    tries = parsed.option("retries", 2 if retries is None else retries)
    common = {"unit": parsed.option("unit", 1), "word_order": parsed.option("word_order", "big"), "timeout_s": timeout,
              "retries": tries}
    if parsed.scheme == "modbus-tcp":
        from host.bus.modbus import tcp_io

        io = tcp_io(parsed.target, **common)
    elif parsed.scheme == "modbus-rtu":
        from host.bus.modbus import rtu_io

        io = rtu_io(parsed.target, baud=parsed.option("baud", 19200), parity=parsed.option("parity", "E"), **common)
    else:
        from host.bus.canopen_master import canopen_io

        io = canopen_io(parsed.target, parsed.channel, node=parsed.option("node", 5), timeout_s=timeout, retries=tries,
                        heartbeat_s=parsed.option("heartbeat_s", 0.2))
    client = PlcClient(io)
    if check:
        try:
            client.check_contract()
        except BaseException:
            client.close()
            raise
    return client


__all__ = ["BadUrl", "BusError", "BusRefused", "BusTimeout", "BusUrl", "CellResults", "LinkLost", "PlcClient", "PlcStatus",
           "connect", "parse_url"]
