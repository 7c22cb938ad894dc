"""The PLC's Modbus device layer: function codes (functions), unit-id rules and bench faults (device), and the
two transports that frame its PDUs (tcp: MBAP over asyncio, rtu: a serial line through pyserial)."""
