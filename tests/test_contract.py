"""The point map itself: layout rules integrators rely on, encodings, and generated files in sync."""

import json
from collections import Counter

import canopen
from bus_helpers import ROOT
from hypothesis import given
from hypothesis import strategies as st

from core.contract import eds, points
from core.contract.docs import render_markdown
from core.contract.points import BY_NAME, PDOS, POINTS, point
from core.contract.vocabulary import Command, State

REQUIRED = {
    "holding_register": ["job_id", "tray_rows", "tray_cols", "cull_mask", "command", "command_seq", "host_heartbeat",
                         "x_speed", "y_speed", "z_speed", "picking_depth", "safe_height", "substrate_moisture",
                         "jog_axis", "jog_distance", "cull_order", "cull_order_length"],
    "input_register": ["state", "alarm_code", "job_id_active", "cells_done", "culled_ok", "cull_failed", "replanted_ok",
                       "replant_failed", "supply_remaining", "x_pos", "y_pos", "z_pos", "plc_heartbeat",
                       "command_ack_seq", "command_result", "word_order_probe", "capture_seq", "station_capture_seq",
                       "cell_done_mask", "plc_time_ms", "last_job_id", "job_time_ms", "cell_cycle_ms"],
    "coil": ["estop"],
    "discrete_input": ["sensor1", "sensor2", "estop_input", "x_home", "y_home", "z_home"],
}


def test_the_issue_points_are_there_in_their_tables():
    for table, names in REQUIRED.items():
        for name in names:
            assert point(name).table == table, name
    for name in ("x_pos", "y_pos", "z_pos"):
        assert (point(name).type, point(name).scale, point(name).unit) == ("i32", 0.01, "mm")


def test_no_two_points_share_an_address_and_32_bit_values_sit_on_even_addresses():
    for table in points.TABLES:
        used = Counter(a for p in points.points_in(table) for a in range(p.address, p.end))
        assert max(used.values()) == 1, table
    for p in POINTS:
        if p.count == 2:
            assert p.address % 2 == 0, p.name
    assert Counter(p.canopen_index for p in POINTS).most_common(1)[0][1] == 1
    assert all(0x2000 <= p.canopen_index <= 0x5FFF for p in POINTS)


def test_command_and_seq_are_adjacent_so_one_request_writes_both():
    assert point("command_seq").address == point("command").address + 1


def test_every_pdo_fits_a_can_frame():
    for name, members in PDOS.items():
        assert members and sum(2 * p.count for p in members) <= 8, name


def test_bitmap_bit_order_is_cell_1_1_in_bit_0_of_the_first_register():
    assert points.cells_to_registers([0])[0] == 1
    assert points.cells_to_registers([16])[:2] == [0, 1]
    assert points.cells_to_bytes([0, 9])[:2] == b"\x01\x02"


@given(st.frozensets(st.integers(0, points.BITMAP_REGISTERS * 16 - 1)))
def test_bitmaps_round_trip(cells):
    assert points.registers_to_cells(points.cells_to_registers(cells)) == cells
    assert points.bytes_to_cells(points.cells_to_bytes(cells)) == cells


@given(st.lists(st.integers(0, 0xFFFF), max_size=points.ARRAY_REGISTERS))
def test_u16_arrays_round_trip_on_can_and_a_prefix_writes_the_first_entries(entries):
    p = point("cull_order")
    data = eds.encode_value(p, entries)
    assert len(data) == 2 * len(entries) and eds.decode_value(p, data) == tuple(entries)
    assert data[:2] == (entries[0].to_bytes(2, "little") if entries else b"")


def test_arrays_are_longer_than_one_request_and_those_past_address_255_name_their_own_index():
    for name in ("cull_order", "cell_cycle_ms"):
        p = point(name)
        assert p.count == points.MAX_CELLS > points.MAX_WRITE_REGISTERS and p.address > 255
        assert p.canopen_index >= 0x2400 and p.canopen_index not in {q.canopen_index for q in POINTS if q is not p}
    assert point("cull_order").raw_range == (0, points.MAX_CELLS - 1)
    assert point("cull_order_length").raw_range == (0, points.MAX_CELLS)


@given(st.sampled_from([p for p in POINTS if p.type in ("i16", "u16", "i32", "u32")]), st.data(), st.sampled_from(["big", "little"]))
def test_scalars_round_trip_in_both_word_orders(p, data, order):
    low, high = p.raw_range
    raw = data.draw(st.integers(low, high))
    registers = points.raw_to_registers(p, raw, order)
    assert len(registers) == p.count and all(0 <= r <= 0xFFFF for r in registers)
    assert points.registers_to_raw(p, registers, order) == raw


def test_probe_reads_0x1234_then_0x5678_high_word_first():
    probe = point("word_order_probe")
    assert points.raw_to_registers(probe, probe.constant, "big") == [0x1234, 0x5678]
    assert points.raw_to_registers(probe, probe.constant, "little") == [0x5678, 0x1234]


def test_protocol_json_has_the_documented_keys(cli):
    result = cli("protocol", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {"version", "word_order", "unit_id", "points", "commands", "states", "alarms"} <= set(data)
    assert (data["word_order"], data["unit_id"]) == ("big", 1)
    assert data["commands"]["start_job"] == Command.START_JOB and data["states"]["IDLE"] == State.IDLE
    keys = {"name", "table", "address", "type", "count", "scale", "unit", "min", "max", "access", "canopen", "doc"}
    for entry in data["points"]:
        assert keys <= set(entry), entry["name"]
        assert entry["access"] in ("r", "rw", "w") and set(entry["canopen"]) >= {"index", "subindex"}
    assert {e["name"] for e in data["points"]} == set(BY_NAME)
    assert data["alarms"]["2"]["name"] == "HOST_WATCHDOG"


def test_protocol_json_follows_the_configured_word_order(cli, tmp_path):
    path = tmp_path / "m.toml"
    path.write_text('[bus]\nword_order = "little"\nunit_id = 7\n')
    data = json.loads(cli("protocol", "--json", "--config", str(path)).stdout)
    assert (data["word_order"], data["unit_id"]) == ("little", 7)


def test_docs_protocol_md_is_in_sync_with_the_map():
    assert (ROOT / "docs" / "protocol.md").read_text() == render_markdown(), \
        "docs/protocol.md drifted: run `cullreplant protocol --markdown > docs/protocol.md`"


def test_docs_give_every_point_with_address_and_reference():
    text = (ROOT / "docs" / "protocol.md").read_text()
    for p in POINTS:
        assert f"| `{p.name}` |" in text
    assert "| `command` | 0 | 40001 |" in text and "| `state` | 3 | 30004 |" in text


def test_eds_file_is_in_sync_with_the_map():
    assert eds.EDS_PATH.read_text() == eds.render_eds(), \
        "core/contract/cullreplant.eds drifted: run `cullreplant protocol --eds > core/contract/cullreplant.eds`"


def test_eds_loads_in_canopen_with_the_points_types_and_limits():
    od = canopen.import_od(str(eds.EDS_PATH), 5)
    for p in POINTS:
        obj = od[p.canopen_index]
        assert obj.name == p.name and obj.data_type == points.CANOPEN_TYPE[p.type]
        assert obj.writable == p.writable
    rows = od[point("tray_rows").canopen_index]
    assert (rows.min, rows.max) == point("tray_rows").raw_range
    assert od[0x1800][1].default == 0x185 and od[0x1A00][1].default == eds.pdo_map_entry(PDOS["TPDO1"][0])
