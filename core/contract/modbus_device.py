"""The PLC as a Modbus device: the function codes it serves, its unit-id rules, its TCP queue limit and what it
says it is (Read Device Identification, FC 0x2B / MEI 0x0E).

One source for the server (plc_emulator.modbus) and for docs/protocol.md. Integrators' tools (Modbus Poll,
a PLC's commissioning page) read the identification to tell which controller and which point map they talk
to. Codes, names and object ids are those of Modbus Application Protocol v1.1b3 (6.1-6.21), Modbus over
Serial Line v1.02 (2.2) and Messaging on TCP/IP v1.0b (4.4.2).
"""

from __future__ import annotations

from core.contract.points import (
    CONTRACT_VERSION,
    MAX_READ_BITS,
    MAX_READ_REGISTERS,
    MAX_WRITE_BITS,
    MAX_WRITE_REGISTERS,
)

MAX_READ_WRITE_REGISTERS = 121  # FC17's write part (6.17)
MAX_PENDING_REQUESTS = 1024  # requests waiting for their replies on one TCP connection; more closes it
TCP_THIS_DEVICE = (0, 255)  # unit ids a TCP server answers as itself besides its own
RTU_BROADCAST = 0
RTU_SLAVE_IDS = range(1, 248)  # 248..255 are reserved on a serial line

# code -> (the specification's name, table, largest quantity per request (0: not a quantity), a broadcast write)
FUNCTIONS: dict[int, tuple[str, str | None, int, bool]] = {
    0x01: ("Read Coils", "coil", MAX_READ_BITS, False),
    0x02: ("Read Discrete Inputs", "discrete_input", MAX_READ_BITS, False),
    0x03: ("Read Holding Registers", "holding_register", MAX_READ_REGISTERS, False),
    0x04: ("Read Input Registers", "input_register", MAX_READ_REGISTERS, False),
    0x05: ("Write Single Coil", "coil", 1, True),
    0x06: ("Write Single Register", "holding_register", 1, True),
    0x0F: ("Write Multiple Coils", "coil", MAX_WRITE_BITS, True),
    0x10: ("Write Multiple Registers", "holding_register", MAX_WRITE_REGISTERS, True),
    0x17: ("Read/Write Multiple Registers", "holding_register", MAX_READ_REGISTERS, False),
    0x2B: ("Read Device Identification (MEI 0x0E)", None, 0, False),
}

VENDOR_NAME = "cullreplant"
PRODUCT_CODE = "CR-PLC"
PRODUCT_NAME = "cullreplant cell controller"
MODEL_NAME = "cullreplant PLC emulator"
REVISION = f"{CONTRACT_VERSION}.0"  # MajorMinorRevision: the point map's contract version

BASIC = (0x00, 0x01, 0x02)  # mandatory objects
# id -> (object name of the specification, value)
OBJECTS: dict[int, tuple[str, str]] = {
    0x00: ("VendorName", VENDOR_NAME),
    0x01: ("ProductCode", PRODUCT_CODE),
    0x02: ("MajorMinorRevision", REVISION),
    0x04: ("ProductName", PRODUCT_NAME),
    0x05: ("ModelName", MODEL_NAME),
    0x06: ("UserApplicationName", f"point map contract {CONTRACT_VERSION}"),
}
CONFORMITY_LEVEL = 0x82  # regular identification, stream and individual access
