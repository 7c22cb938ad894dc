"""The bus contract: the one source of truth for what host and PLC say to each other.

`vocabulary` holds states, commands, results and alarms; the point map (points.py) places
every value on Modbus and CANopen. Servers, clients, docs/protocol.md, the EDS file and the
contract tests are generated from or read these modules.
"""
