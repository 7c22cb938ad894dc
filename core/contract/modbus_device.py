"""What the device says it is: Modbus Read Device Identification (FC 0x2B / MEI 0x0E) objects.

Integrators' tools (Modbus Poll, mbpoll's scripts, a PLC's commissioning page) read these to
tell which controller and which point map they talk to; docs/protocol.md lists the same table.
Object ids and categories are those of Modbus Application Protocol v1.1b3, 6.21.
"""

from __future__ import annotations

from core.contract.points import CONTRACT_VERSION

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
