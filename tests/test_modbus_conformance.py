"""Conformance of the PLC's Modbus device with the specifications, driven by raw frames (no Modbus library on the
client side) over a real TCP socket and over a real pseudo-terminal pair, serving the real binding onto the real
PlcRuntime (not scanning: nothing moves unless a request makes it).

The cases are generated from the point map (table sizes, gaps, writable points) and from the specification's
own tables below (Modbus Application Protocol v1.1b3: quantity limits of 6.1-6.17, exception codes of 7), not from
the server's code. Each numbered finding of issue 17 names its tests.
"""

from __future__ import annotations

import logging
import random
import struct
import time

import pytest
from bus_helpers import RawRtu, RawTcp, bench_plc, eventually, pty_pair

from core.contract import modbus_device as identity
from core.contract.modbus_device import MAX_PENDING_REQUESTS
from core.contract.points import point, points_in, table_size
from core.contract.vocabulary import State
from plc_emulator.binding import RuntimeBinding
from plc_emulator.modbus.functions import rtu_request_length
from plc_emulator.modbus.rtu import frame
from plc_emulator.modbus_server import ModbusService, RtuLine

# ---- the specification's tables ---------------------------------------------------------------------------
# function code -> (table, largest quantity per request); Modbus Application Protocol v1.1b3 6.1-6.12
READS = {0x01: ("coil", 2000), 0x02: ("discrete_input", 2000), 0x03: ("holding_register", 125),
         0x04: ("input_register", 125)}
WRITES_MULTIPLE = {0x0F: ("coil", 1968), 0x10: ("holding_register", 123)}
READ_WRITE_LIMITS = (125, 121)  # 6.17: read quantity, write quantity
SERVED = {*READS, *WRITES_MULTIPLE, 0x05, 0x06, 0x17, 0x2B}
# codes of the specification (public, serial-line-only and MEI) that a conformant device without them answers 01
SERIAL_DIAGNOSTICS = (0x07, 0x08, 0x0B, 0x0C, 0x11, 0x14, 0x15, 0x16, 0x18)
ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE, DEVICE_FAILURE, BUSY = 1, 2, 3, 4, 6
UNIT = 1
ROWS = point("tray_rows").address


def exception(fc: int, code: int) -> bytes:
    return bytes([fc | 0x80, code])


def first_gap(table: str) -> int:
    """The lowest unmapped address below the table's end."""
    mapped = {a for p in points_in(table) for a in range(p.address, p.end)}
    return min(a for a in range(table_size(table)) if a not in mapped)


def read_cases():
    """(id, request PDU, expected reply PDU or exception code) for every read function."""
    for fc, (table, limit) in READS.items():
        size = table_size(table)
        yield f"{fc:02X}-valid", struct.pack(">BHH", fc, 0, 1), "ok"
        yield f"{fc:02X}-whole-table", struct.pack(">BHH", fc, 0, min(size, limit)), "ok"
        yield f"{fc:02X}-quantity-0", struct.pack(">BHH", fc, 0, 0), ILLEGAL_VALUE
        yield f"{fc:02X}-quantity-over", struct.pack(">BHH", fc, 0, limit + 1), ILLEGAL_VALUE
        yield f"{fc:02X}-past-end", struct.pack(">BHH", fc, size, 1), ILLEGAL_ADDRESS
        yield f"{fc:02X}-ends-past-end", struct.pack(">BHH", fc, size - 1, 2), ILLEGAL_ADDRESS
        yield f"{fc:02X}-far-address", struct.pack(">BHH", fc, 0xFFFF, 1), ILLEGAL_ADDRESS


def write_cases():
    rows = point("tray_rows")
    gap = first_gap("holding_register")
    yield "05-on", struct.pack(">BHH", 5, 0, 0xFF00), "echo"
    yield "05-off", struct.pack(">BHH", 5, 0, 0x0000), "echo"
    for value in (0x0001, 0x1234, 0x00FF, 0xFFFF, 0xFF01):
        yield f"05-value-{value:04X}", struct.pack(">BHH", 5, 0, value), ILLEGAL_VALUE
    yield "05-past-end", struct.pack(">BHH", 5, table_size("coil"), 0xFF00), ILLEGAL_ADDRESS
    yield "06-valid", struct.pack(">BHH", 6, rows.address, 5), "echo"
    yield "06-out-of-range", struct.pack(">BHH", 6, rows.address, rows.raw_range[1] + 1), ILLEGAL_VALUE
    yield "06-gap", struct.pack(">BHH", 6, gap, 1), ILLEGAL_ADDRESS
    yield "06-half-32-bit", struct.pack(">BHH", 6, point("job_id").address, 1), ILLEGAL_ADDRESS
    for fc, (table, limit) in WRITES_MULTIPLE.items():
        bits = table == "coil"

        def request(address, quantity, byte_count=None, data=None, fc=fc, bits=bits):
            n = (quantity + 7) // 8 if bits else 2 * quantity
            byte_count = n if byte_count is None else byte_count
            return struct.pack(">BHHB", fc, address, quantity, byte_count) + (bytes(n) if data is None else data)

        start = 0 if bits else rows.address
        yield f"{fc:02X}-valid", (request(start, 1, data=b"\x00") if bits else request(start, 2, data=struct.pack(">HH", 5, 10))), "head"
        yield f"{fc:02X}-quantity-0", request(start, 0), ILLEGAL_VALUE
        # 1969 coils fit a PDU (247 data bytes); 124 registers cannot (248): their byte count says 0
        over = request(start, limit + 1) if bits else request(start, limit + 1, byte_count=0, data=b"")
        yield f"{fc:02X}-quantity-over", over, ILLEGAL_VALUE
        yield f"{fc:02X}-byte-count-wrong", request(start, 1, byte_count=3, data=bytes(3)), ILLEGAL_VALUE
        yield f"{fc:02X}-past-end", request(table_size(table), 1), ILLEGAL_ADDRESS
    yield "10-gap", struct.pack(">BHHBH", 0x10, gap, 1, 2, 1), ILLEGAL_ADDRESS
    yield "10-input-table-address", struct.pack(">BHHBH", 0x10, table_size("holding_register"), 1, 2, 1), ILLEGAL_ADDRESS


def read_write_cases():
    read_limit, write_limit = READ_WRITE_LIMITS
    rows = point("tray_rows").address

    def request(read_address, read_quantity, write_address, values, byte_count=None):
        byte_count = 2 * len(values) if byte_count is None else byte_count
        return struct.pack(f">BHHHHB{len(values)}H", 0x17, read_address, read_quantity, write_address, len(values),
                           byte_count, *values)

    yield "17-valid", request(rows, 2, rows, [4, 8]), bytes([0x17, 4, 0, 4, 0, 8])
    yield "17-read-quantity-0", request(0, 0, rows, [4]), ILLEGAL_VALUE
    yield "17-read-quantity-over", request(0, read_limit + 1, rows, [4]), ILLEGAL_VALUE
    yield "17-write-quantity-over", request(0, 1, rows, [4] * (write_limit + 1), byte_count=0)[:10], ILLEGAL_VALUE
    yield "17-byte-count-wrong", struct.pack(">BHHHHB2H", 0x17, 0, 1, rows, 1, 4, 4, 4), ILLEGAL_VALUE  # 4 bytes, 1 register
    yield "17-read-past-end", request(table_size("holding_register"), 1, rows, [4]), ILLEGAL_ADDRESS
    yield "17-write-gap", request(0, 1, first_gap("holding_register"), [4]), ILLEGAL_ADDRESS


def identification_cases():
    objects = identity.OBJECTS
    basic = b"".join(bytes([i, len(objects[i][1])]) + objects[i][1].encode() for i in (0, 1, 2))
    yield "2B-basic", bytes([0x2B, 0x0E, 1, 0]), bytes([0x2B, 0x0E, 1, identity.CONFORMITY_LEVEL, 0, 0, 3]) + basic
    regular = sorted(objects)
    body = b"".join(bytes([i, len(objects[i][1])]) + objects[i][1].encode() for i in regular)
    yield "2B-regular", bytes([0x2B, 0x0E, 2, 0]), bytes([0x2B, 0x0E, 2, identity.CONFORMITY_LEVEL, 0, 0, len(regular)]) + body
    yield "2B-unknown-object-restarts", bytes([0x2B, 0x0E, 1, 0x50]), bytes([0x2B, 0x0E, 1, identity.CONFORMITY_LEVEL, 0, 0, 3]) + basic
    name = objects[4][1].encode()
    yield "2B-individual", bytes([0x2B, 0x0E, 4, 4]), bytes([0x2B, 0x0E, 4, identity.CONFORMITY_LEVEL, 0, 0, 1, 4, len(name)]) + name
    yield "2B-individual-missing", bytes([0x2B, 0x0E, 4, 3]), ILLEGAL_ADDRESS
    yield "2B-code-5", bytes([0x2B, 0x0E, 5, 0]), ILLEGAL_VALUE
    yield "2B-code-0", bytes([0x2B, 0x0E, 0, 0]), ILLEGAL_VALUE
    yield "2B-mei-0D", bytes([0x2B, 0x0D, 1, 0]), ILLEGAL_FUNCTION


def unsupported_cases(codes):
    for fc in codes:
        yield f"fc-{fc:02X}", bytes([fc, 0, 0, 0, 1]), ILLEGAL_FUNCTION


CASES = [*read_cases(), *write_cases(), *read_write_cases(), *identification_cases(),
         *unsupported_cases(fc for fc in range(256) if fc not in SERVED)]
RTU_CASES = [c for c in CASES if not c[0].startswith("fc-")] + list(unsupported_cases((*SERIAL_DIAGNOSTICS, 0x41, 0x80, 0xFF)))


def check_reply(pdu: bytes, reply: bytes, expected) -> None:
    """The reply is the function's own (with its byte count) or the exact exception frame."""
    if isinstance(expected, int):
        assert reply == exception(pdu[0], expected), f"request {pdu.hex()}: reply {reply.hex()}, expected exception {expected:02X}"
    elif expected == "echo":
        assert reply == pdu
    elif expected == "head":
        assert reply == pdu[:5]
    elif expected == "ok":
        assert reply[0] == pdu[0], f"request {pdu.hex()}: reply {reply.hex()}"
        quantity = struct.unpack_from(">H", pdu, 3)[0]
        byte_count = (quantity + 7) // 8 if pdu[0] in (1, 2) else 2 * quantity
        assert reply[1] == byte_count and len(reply) == 2 + byte_count
    else:
        assert reply == expected, f"request {pdu.hex()}: reply {reply.hex()}, expected {expected.hex()}"


@pytest.fixture(scope="module")
def tcp_service():
    runtime, _ = bench_plc()
    binding = RuntimeBinding(runtime)
    with ModbusService(binding, tcp=("127.0.0.1", 0), unit_id=UNIT, faults=runtime.faults) as service:
        yield binding, service


@pytest.fixture
def tcp(tcp_service):
    binding, service = tcp_service
    client = RawTcp(service.tcp_address)
    yield binding, service, client
    client.close()
    binding.runtime.faults.bus_delay_s = 0.0


@pytest.fixture(scope="module")
def rtu(tmp_path_factory):
    with pty_pair(tmp_path_factory.mktemp("rtu")) as (server_end, client_end):
        runtime, _ = bench_plc()
        binding = RuntimeBinding(runtime)
        with ModbusService(binding, rtu=RtuLine(server_end, 19200, "N"), unit_id=UNIT):
            client = RawRtu(client_end)
            yield binding, client
            client.close()


def _machine(binding) -> dict:
    """Everything a request could change."""
    return {**binding.snapshot(), "_state": binding.runtime.state}


@pytest.mark.parametrize("case", CASES, ids=lambda c: c[0])
def test_every_function_code_over_tcp(tcp, case, caplog):
    """Findings 2, 3, 4, 5: exception frames fc | 0x80 with the right code; refused requests change nothing."""
    binding, _, client = tcp
    _, pdu, expected = case
    before = _machine(binding)
    with caplog.at_level(logging.INFO):
        reply = client.ask(pdu)
    check_reply(pdu, reply, expected)
    if isinstance(expected, int):
        assert _machine(binding) == before, "a refused request changed the machine"
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR], "the server logged an error"


@pytest.mark.slow
@pytest.mark.parametrize("case", RTU_CASES, ids=lambda c: c[0])
def test_every_function_code_over_rtu(rtu, case):
    """Finding 3 over RTU: bad quantities were not answered at all."""
    binding, client = rtu
    _, pdu, expected = case
    before = _machine(binding)
    reply = client.ask(pdu)
    assert reply is not None, f"no reply to {pdu.hex()}"
    check_reply(pdu, reply, expected)
    if isinstance(expected, int):
        assert _machine(binding) == before


def test_fc05_with_another_value_is_03_and_leaves_the_estop_off(tcp):
    """Finding 2: `05 0000 1234` set the e-stop coil (state ESTOP) and answered as if 0xFF00 were written."""
    binding, _, client = tcp
    assert client.ask(bytes.fromhex("0500001234")) == exception(5, ILLEGAL_VALUE)
    assert not binding.runtime.status().estop_coil and binding.runtime.state != State.ESTOP
    assert client.ask(bytes.fromhex("0100000001")) == bytes.fromhex("010100")


def test_tcp_request_length_not_matching_the_function_is_03(tcp):
    _, _, client = tcp
    assert client.ask(struct.pack(">BHHB", 3, 0, 1, 0)) == exception(3, ILLEGAL_VALUE)  # one byte too many
    assert client.ask(bytes([3, 0, 0])) == exception(3, ILLEGAL_VALUE)
    assert client.ask(struct.pack(">BHHBH", 0x10, ROWS, 1, 2, 5) + b"\x00") == exception(0x10, ILLEGAL_VALUE)


def test_the_gap_rule_reads_zeros_inside_the_table_and_refuses_writes(tcp):
    """Finding 5, the documented rule: a read inside [0, table end) returns 0 for unmapped registers (even wholly
    inside a gap); a read ending past the table's end is 02, for the bit tables too; a write onto a gap is 02."""
    _, _, client = tcp
    gap = first_gap("holding_register")
    assert client.ask(struct.pack(">BHH", 3, gap, 2)) == bytes([3, 4, 0, 0, 0, 0])
    for fc, (table, limit) in READS.items():
        count = min(table_size(table) + 1, limit)
        assert client.ask(struct.pack(">BHH", fc, table_size(table) + 1 - count, count)) == exception(fc, ILLEGAL_ADDRESS)
    assert client.ask(struct.pack(">BHH", 6, gap, 0)) == exception(6, ILLEGAL_ADDRESS)


def test_read_write_multiple_writes_before_it_reads_and_a_refused_one_writes_nothing(tcp):
    binding, _, client = tcp
    assert client.ask(struct.pack(">BHHHHBHH", 0x17, ROWS, 2, ROWS, 2, 4, 7, 9)) == bytes([0x17, 4, 0, 7, 0, 9])
    before = binding.read_point("tray_rows")
    bad = struct.pack(">BHHHHBH", 0x17, table_size("holding_register"), 1, ROWS, 1, 2, 3)
    assert client.ask(bad) == exception(0x17, ILLEGAL_ADDRESS)
    assert binding.read_point("tray_rows") == before


def test_tcp_unit_ids(tcp):
    _, _, client = tcp
    read = struct.pack(">BHH", 4, 2, 1)
    for unit in (UNIT, 0, 255):
        assert client.ask(read, unit=unit)[:2] == bytes([4, 2])
    assert client.ask(read, unit=UNIT + 1) == exception(4, 0x0B)


def _burst(client: RawTcp, n: int) -> tuple[bytes, list[tuple[int, bytes]]]:
    """n reads of 1 input register, address k % 30, transaction ids 1..n."""
    data = b"".join(client.frame(struct.pack(">BHH", 4, k % 30, 1), tid=k + 1) for k in range(n))
    return data, [(k + 1, k % 30) for k in range(n)]


def test_many_pipelined_requests_in_one_segment_are_all_answered_in_order(tcp):
    """Finding 1: more than about 22 requests in one send (over 264 bytes) were dropped without a reply."""
    binding, _, client = tcp
    n = 1000
    data, expected = _burst(client, n)
    client.sock.sendall(data)
    replies = [client.receive() for _ in range(n)]
    assert [tid for tid, _, _ in replies] == [tid for tid, _ in expected]
    for (_, unit, pdu), (_, address) in zip(replies, expected, strict=True):  # not scanning: the values hold still
        assert (unit, pdu) == (UNIT, bytes([4, 2]) + struct.pack(">H", binding.read("input_register", address, 1)[0]))


def test_pipelined_requests_split_at_every_byte_are_answered_in_order(tcp):
    _, _, client = tcp
    data, expected = _burst(client, 30)
    for k in range(0, len(data), 5):  # 5-byte pieces: headers and PDUs split anywhere
        client.sock.sendall(data[k:k + 5])
    assert [client.receive()[0] for _ in expected] == [tid for tid, _ in expected]


def test_a_connection_over_the_pending_limit_is_closed_not_left_short(tcp):
    binding, service, client = tcp
    binding.runtime.faults.bus_delay_s = 5.0  # the first reply is held: the queue fills
    data, _ = _burst(client, MAX_PENDING_REQUESTS + 50)
    client.sock.sendall(data)
    client.sock.settimeout(3.0)
    with pytest.raises(ConnectionError):
        client.receive()
    binding.runtime.faults.bus_delay_s = 0.0
    other = RawTcp(service.tcp_address)  # the server itself serves on
    assert other.ask(struct.pack(">BHH", 4, 2, 1))[:2] == bytes([4, 2])
    other.close()


def test_a_held_reply_on_one_connection_does_not_hold_another(tcp):
    """Finding 7's second half: clients are served concurrently, not one request at a time."""
    binding, service, slow = tcp
    binding.runtime.faults.bus_delay_s = 2.0
    slow.sock.sendall(slow.frame(struct.pack(">BHH", 4, 2, 1)))
    assert eventually(lambda: binding.runtime.faults.replies_delayed > 0)
    binding.runtime.faults.bus_delay_s = 0.0
    fast = RawTcp(service.tcp_address)
    assert fast.ask(struct.pack(">BHH", 4, 2, 1))[:2] == bytes([4, 2])
    slow.sock.setblocking(False)
    with pytest.raises(BlockingIOError):
        slow.sock.recv(1)  # the first client's reply is still held back
    fast.close()


def test_a_frame_that_is_not_modbus_closes_the_connection(tcp):
    _, _, client = tcp
    client.sock.sendall(struct.pack(">HHHB", 1, 7, 6, 1) + struct.pack(">BHH", 4, 0, 1))  # protocol id 7
    with pytest.raises(ConnectionError):
        client.receive()


# ---- RTU ------------------------------------------------------------------------------------------------------


def test_rtu_unit_rules(rtu):
    """Finding 6: unit 255 is reserved on a serial line (248..255): no reply, as for other slaves; reads to the
    broadcast address 0 are ignored; writes to it are executed without reply."""
    binding, client = rtu
    read = struct.pack(">BHH", 4, 2, 1)
    for unit in (255, 248, UNIT + 1, 0):
        client.send(read, unit=unit)
        assert client.line.read(7) == b"", f"unit {unit} was answered"
    client.send(struct.pack(">BHH", 6, ROWS, 11), unit=0)
    assert client.line.read(8) == b""
    assert eventually(lambda: binding.read_point("tray_rows") == 11)
    assert client.ask(read)[:2] == bytes([4, 2])


def test_rtu_pipelined_frames_back_to_back_are_all_answered_in_order(rtu):
    _, client = rtu
    client.line.reset_input_buffer()
    addresses = [k % 30 for k in range(40)]
    client.line.write(b"".join(frame(UNIT, struct.pack(">BHH", 4, a, 2)) for a in addresses))
    replies = [client.receive() for _ in addresses]
    assert all(r is not None and r[:2] == bytes([4, 4]) for r in replies)
    assert replies[0] == bytes([4, 4, 0x12, 0x34, 0x56, 0x78])  # the word-order probe: the first is the first asked


def test_rtu_bad_crc_is_dropped_and_the_next_request_served(rtu):
    _, client = rtu
    bad = bytearray(frame(UNIT, struct.pack(">BHH", 4, 0, 2)))
    bad[-1] ^= 0xFF
    client.line.write(bytes(bad))
    assert client.line.read(9) == b""
    assert client.ask(struct.pack(">BHH", 4, 0, 2)) == bytes([4, 4, 0x12, 0x34, 0x56, 0x78])


def test_rtu_unit_id_must_be_a_slave_address():
    runtime, _ = bench_plc()
    with pytest.raises(Exception, match=r"unit id 0 is not a slave address \(1..247\)"):
        ModbusService(RuntimeBinding(runtime), rtu=RtuLine("/dev/null", 19200, "N"), unit_id=0).start()


def test_a_port_that_refuses_the_setting_is_one_line_naming_device_and_setting():
    """Finding 6: the default 8E1 on a port that refused it ended in a traceback."""
    runtime, _ = bench_plc()
    with pytest.raises(Exception, match=r"^Modbus RTU /dev/null: cannot open it at 19200 baud 8E1: ") as caught:
        ModbusService(RuntimeBinding(runtime), rtu=RtuLine("/dev/null", 19200, "E")).start()
    assert "\n" not in str(caught.value)


# ---- fuzz -------------------------------------------------------------------------------------------------


def _fuzz_pdu(rng) -> bytes:
    """Mostly the served functions with random fields (many of them nearly right), some anything at all."""
    kind = rng.random()
    if kind < 0.15:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
    fc = rng.choice(sorted(SERVED))
    if fc == 0x2B:
        return bytes([0x2B, rng.choice((0x0E, 0x0E, 0x0D, rng.randrange(256))), rng.randrange(6), rng.randrange(256)])
    address = rng.choice((0, rng.randrange(table_size("holding_register") + 2), rng.randrange(65536)))
    quantity = rng.choice((0, 1, 2, rng.randrange(130), rng.randrange(2100), 65535))
    if fc in READS or fc in (5, 6):
        value = quantity if fc in READS else rng.choice((0, 0xFF00, rng.randrange(65536)))
        pdu = struct.pack(">BHH", fc, address, value)
    elif fc == 0x17:
        writes = rng.randrange(4)
        pdu = struct.pack(">BHHHHB", fc, address, quantity, rng.randrange(65536), writes, 2 * writes + rng.choice((0, 0, 1)))
        pdu += bytes(rng.randrange(256) for _ in range(2 * writes))
    else:
        n = rng.randrange(8)
        pdu = struct.pack(">BHHB", fc, address, quantity, rng.choice((n, 2 * n, (quantity + 7) // 8 & 0xFF)))
        pdu += bytes(rng.randrange(256) for _ in range(n))
    if rng.random() < 0.1:
        pdu = pdu[:rng.randrange(1, len(pdu) + 1)] + bytes(rng.randrange(3))
    return pdu[:253]


@pytest.mark.slow
def test_fuzz_5000_frames_no_crash_no_change_from_refusals_every_reply_well_formed(tcp):
    binding, _, client = tcp
    rng = random.Random(17)
    seen: dict[str, int] = {}
    for _ in range(5000):
        pdu = _fuzz_pdu(rng)
        before = _machine(binding)
        reply = client.ask(pdu)
        assert reply[0] == pdu[0] or reply[0] == pdu[0] | 0x80, f"{pdu.hex()} -> {reply.hex()}"
        if reply[0] & 0x80:  # no served function's own reply has bit 7 set
            assert len(reply) == 2 and reply[1] in (ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE, BUSY), \
                f"{pdu.hex()} -> {reply.hex()}"
            assert _machine(binding) == before, f"refused {pdu.hex()} changed the machine"
            seen[f"exception {reply[1]:02X}"] = seen.get(f"exception {reply[1]:02X}", 0) + 1
        else:
            seen["answered"] = seen.get("answered", 0) + 1
    assert {"answered", "exception 01", "exception 02", "exception 03"} <= set(seen), seen
    assert client.ask(struct.pack(">BHH", 4, 0, 2)) == bytes([4, 4, 0x12, 0x34, 0x56, 0x78])



@pytest.mark.slow
def test_rtu_fuzz_frames_every_reply_well_formed_and_garbage_never_swallows_the_next_request(rtu):
    """Over the pty pair: 400 CRC-right requests of the served functions with random fields, then garbage (bytes
    without a valid frame in them) each followed by a valid request, which must be answered."""
    binding, client = rtu
    rng = random.Random(170)
    probe = struct.pack(">BHH", 4, 0, 2)
    answered = 0
    for _ in range(400):
        pdu = _fuzz_pdu(rng)
        if len(pdu) < 2 or pdu[0] not in SERVED or rtu_request_length(frame(UNIT, pdu)) != len(pdu) + 3:
            continue  # a frame whose length its own function code contradicts: that is the garbage below
        before = _machine(binding)
        reply = client.ask(pdu)
        assert reply is not None and reply[0] in (pdu[0], pdu[0] | 0x80), f"{pdu.hex()} -> {reply}"
        if reply[0] & 0x80:
            assert len(reply) == 2 and reply[1] in (ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE, BUSY)
            assert _machine(binding) == before
        answered += 1
    assert answered > 100
    for _ in range(20):
        client.line.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))))
        time.sleep(0.05)  # line silence: whatever was in hand is dropped
        assert client.ask(probe) == bytes([4, 4, 0x12, 0x34, 0x56, 0x78])
