"""The host's records: every event survives a killed process, metrics match the paper's formulas."""

from __future__ import annotations

import csv
import io
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from core import metrics
from host.records import CellRecord, Records, RecordsError, TraySummary


def _cells(classes: list[str], cull: set[int]) -> list[CellRecord]:
    return [
        CellRecord(
            idx=i, row=i // 5 + 1, col=i % 5 + 1, cls=c, confidence=0.9,
            probabilities={"empty": 0.05, "weak": 0.05, "healthy": 0.9} if c == "healthy" else {c: 0.9},
            leaf_area_mm2=100.0 * i, leaf_area_px=10.0 * i, unsure=False, action="cull" if i in cull else "keep",
        )
        for i, c in enumerate(classes)
    ]


def _summary(s: int, s1: int, s2: int, *, final=(None, 0, 0), work_s=30.0) -> TraySummary:
    fs, f1, f2 = final
    return TraySummary(
        first_pass=metrics.CullCounts(s, s1, s2),
        final=metrics.CullCounts(s if fs is None else fs, f1, f2),
        culled=s - s1, replanted=s - s1 - s2, flagged=0, rounds=2, cycle_s_mean=5.5, work_s=work_s, verify_s=4.0,
    )


@pytest.fixture
def records(tmp_path):
    r = Records(tmp_path / "db" / "records.db")
    yield r
    r.close()


def _tray(records: Records, t_s: float = 1000.0) -> int:
    return records.new_tray(spec_name="2x5", rows=2, cols=5, capture_seq=3, captured_t_s=t_s, method="threshold",
                            path_order="row-major", image_path="img/1.jpg")


def test_database_is_wal_and_durable(records):
    db = sqlite3.connect(records.path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    db.close()


def test_tray_rounds_outcomes_and_figures(records):
    tray = _tray(records)
    classes = ["healthy"] * 7 + ["weak", "empty", "empty"]
    records.record_round(tray, 0, _cells(classes, {7, 8, 9}), image_path="img/1.jpg", purpose="capture")
    job = records.stage_job(tray, 0, job_id=11, command_seq=5, cells=[7, 8, 9])
    records.update_job(job, status="accepted")
    assert records.record_operation(job, idx=7, position=0, cull_ok=True, replant_ok=True, cycle_s=5.4,
                                    steps={"descend": 0.3})
    # the same cell reported again (a restarted host re-reading the PLC) is not counted twice
    assert not records.record_operation(job, idx=7, position=0, cull_ok=True, replant_ok=True, cycle_s=5.4)
    records.record_outcomes(tray, 0, {7: "ok", 8: "not_culled", 9: "replant_failed"})
    records.update_job(job, status="done", plc_s=16.5)
    records.close_tray(tray, _summary(3, 1, 1, final=(3, 0, 0)))

    (row,) = records.statistics()["trays"]
    assert (row["healthy"], row["weak"], row["empty"]) == (7, 1, 2)
    assert row["Q1_pct"] == pytest.approx(200 / 3) and row["Q2_pct"] == pytest.approx(200 / 3)
    assert row["Q_pct"] == pytest.approx(100 / 3) and row["Q_verified_pct"] == 100.0
    assert row["tray_s"] == pytest.approx(34.0) and row["status"] == "done"
    outcomes = {c.idx: c.outcome for c in records.cells(tray, 0)}
    assert outcomes[7] == "ok" and outcomes[8] == "not_culled" and outcomes[0] is None
    assert len(records.operations(tray)) == 1 and records.operations(tray)[0].steps == {"descend": 0.3}
    assert list(records.jobs(tray)[0].cells) == [7, 8, 9] and records.jobs(tray)[0].status == "done"


def test_a_second_job_for_the_same_round_is_refused(records):
    tray = _tray(records)
    records.stage_job(tray, 0, job_id=1, command_seq=1, cells=[1])
    with pytest.raises(sqlite3.IntegrityError):
        records.stage_job(tray, 0, job_id=2, command_seq=2, cells=[1])


def test_closed_tray_needs_a_reason_and_stays_listed(records):
    tray = _tray(records)
    assert [t.id for t in records.open_trays()] == [tray]
    with pytest.raises(ValueError):
        records.close_tray(tray, _summary(1, 1, 0), status="closed")
    records.close_tray(tray, _summary(1, 1, 0), status="closed", reason="PLC restarted: job lost")
    assert records.open_trays() == []
    assert records.tray(tray).close_reason == "PLC restarted: job lost"


def test_survival_and_breakage_entered_later(records):
    tray = _tray(records)
    records.close_tray(tray, _summary(2, 0, 0))
    records.record_survival(tray, 9, user="ana")
    h = records.record_breakage(tray, 50.0, 45.0, user="ana")
    assert h == pytest.approx(10.0)
    (row,) = records.tray_rows()
    assert row["M_pct"] == pytest.approx(90.0) and row["H_pct"] == pytest.approx(10.0)
    with pytest.raises(RecordsError, match="alive must be a whole number 0..10"):
        records.record_survival(tray, 11, user="ana")
    with pytest.raises(RecordsError, match="no tray 99"):
        records.record_survival(99, 1, user="ana")


def test_h_is_the_mean_over_the_weighed_finished_trays_and_says_when_none_was_weighed(records):
    """H (issue 14: always "-"): the machine cannot weigh plugs, so H is what was weighed; totals say over how many."""
    a, b, cut = (_tray(records, t) for t in (100.0, 200.0, 300.0))
    for tray in (a, b):
        records.close_tray(tray, _summary(2, 0, 0))
    records.close_tray(cut, _summary(2, 1, 0), status="interrupted", reason="e-stop; let pass", unworked=[1])
    totals = records.statistics()["totals"]
    assert totals["H_pct"] is None and totals["H_trays"] == 0 and totals["M_trays"] == 0  # nothing weighed yet
    records.record_breakage(a, 50.0, 45.0, user="ana")  # H 10
    records.record_breakage(cut, 50.0, 25.0, user="ana")  # an unfinished tray's H is no figure of the period
    totals = records.statistics()["totals"]
    assert totals["H_pct"] == pytest.approx(10.0) and totals["H_trays"] == 1
    records.record_breakage(b, 40.0, 38.0, user="ana")  # H 5
    totals = records.statistics()["totals"]
    assert totals["H_pct"] == pytest.approx(7.5) and totals["H_trays"] == 2
    rows = {int(r["tray_id"]): r for r in csv.DictReader(io.StringIO(records.export_csv()))}
    assert rows[a]["H_pct"] == "10" and rows[b]["H_pct"] == "5" and rows[cut]["H_pct"] == ""


def test_period_totals_are_the_papers_average(records):
    a, b, c = (_tray(records, t) for t in (100.0, 200.0, 300.0))
    records.close_tray(a, _summary(4, 0, 1))  # Q 75
    records.close_tray(b, _summary(2, 0, 0))  # Q 100
    records.close_tray(c, _summary(0, 0, 0))  # nothing to do: left out of the average
    totals = records.statistics(start_t_s=0, end_t_s=1000)["totals"]
    assert totals["trays"] == 3 and totals["failed_cells"] == 6
    assert totals["Q_pct"] == pytest.approx(87.5)
    assert records.statistics(start_t_s=150, end_t_s=250)["totals"]["trays"] == 1


def test_interrupted_trays_are_counted_apart_never_as_q_zero(records):
    a, b = _tray(records, 100.0), _tray(records, 200.0)
    records.close_tray(a, _summary(4, 0, 1))  # Q 75
    records.close_tray(b, _summary(4, 3, 0), status="interrupted", reason="e-stop; let pass", unworked=[7, 2, 5])
    (done, cut) = records.tray_rows()
    assert cut["status"] == "interrupted" and cut["cells_unworked"] == [2, 5, 7]
    assert cut["Q_pct"] is None and cut["Q2_pct"] is None and cut["throughput_trays_h"] is None
    totals = records.statistics()["totals"]
    assert totals["Q_pct"] == pytest.approx(75.0) and totals["failed_cells"] == 4 and totals["trays"] == 2
    assert totals["trays_by_status"] == {"done": 1, "interrupted": 1} and totals["trays_done"] == 1
    assert totals["interrupted"] == {"trays": 1, "cells_unworked": 3}
    assert totals["throughput_trays_h"] == pytest.approx(3600 / 34.0)
    with pytest.raises(ValueError, match="needs a reason"):
        records.close_tray(a, _summary(1, 0, 0), status="interrupted")


def test_an_older_database_gets_the_new_columns(tmp_path):
    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.executescript("CREATE TABLE trays (id INTEGER PRIMARY KEY, spec TEXT NOT NULL, rows INTEGER NOT NULL,"
                     " cols INTEGER NOT NULL, capture_seq INTEGER, captured_t_s REAL NOT NULL);"
                     "CREATE TABLE jobs (id INTEGER PRIMARY KEY, tray_id INTEGER NOT NULL, round INTEGER NOT NULL,"
                     " job_id INTEGER NOT NULL, command_seq INTEGER, cells TEXT NOT NULL, status TEXT NOT NULL,"
                     " result TEXT, staged_t_s REAL NOT NULL, accepted_t_s REAL, finished_t_s REAL, plc_s REAL);")
    db.close()
    records = Records(path)
    columns = {row["name"] for row in records.query("PRAGMA table_info(jobs)")}
    assert "parameters" in columns and "recovery" in {r["name"] for r in records.query("PRAGMA table_info(trays)")}
    records.close()


def test_csv_export_has_a_row_per_tray(records):
    tray = _tray(records)
    records.record_round(tray, 0, _cells(["healthy"] * 9 + ["empty"], {9}), purpose="capture")
    records.close_tray(tray, _summary(1, 0, 0))
    rows = list(csv.DictReader(io.StringIO(records.export_csv())))
    assert len(rows) == 1 and rows[0]["tray_id"] == str(tray) and rows[0]["Q_pct"] == "100"
    assert rows[0]["empty"] == "1" and rows[0]["M_pct"] == ""
    assert rows[0]["captured"] == "1970-01-01T00:16:40+00:00" and rows[0]["tray_s"] == "34"  # ISO times, the page's tray time


def test_alarms_raised_once_acknowledged_and_cleared(records):
    first = records.raise_alarm("plc", 80, "CONVEYOR_JAM", "tray did not reach a sensor")
    assert records.raise_alarm("plc", 80, "CONVEYOR_JAM", "again") == first
    records.acknowledge_alarm(first, user="ana")
    (active,) = records.alarms(active_only=True)
    assert active["acknowledged_by"] == "ana" and active["cleared_t_s"] is None
    assert records.clear_alarms("plc", 80) == 1
    assert records.alarms(active_only=True) == [] and len(records.alarms()) == 1
    assert records.raise_alarm("plc", 80, "CONVEYOR_JAM", "a new jam") != first
    with pytest.raises(RecordsError):
        records.acknowledge_alarm(999, user="ana")


def test_parameter_changes_keep_who_old_and_new(records):
    records.record_parameter_change("pick.picking_depth_mm", 40.0, 42.5, user="ana", t_s=10.0)
    (change,) = records.parameter_changes()
    assert (change["user"], change["name"], change["old"], change["new"]) == ("ana", "pick.picking_depth_mm", 40.0, 42.5)


def test_counters_survive_reopening_and_skip_zero(tmp_path):
    path = tmp_path / "r.db"
    r = Records(path)
    assert [r.next_counter("seq", modulo=4) for _ in range(4)] == [1, 2, 3, 1]
    r.close()
    r = Records(path)
    assert r.next_counter("seq", modulo=4) == 2
    assert r.next_counter("job", at_least=500) == 500
    r.close()


def test_not_a_database_is_a_clear_error(tmp_path):
    path = tmp_path / "junk.db"
    path.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(RecordsError, match="not a usable SQLite database"):
        Records(path)


WRITER = textwrap.dedent(
    """
    import sys, time
    from host.records import Records
    r = Records(sys.argv[1])
    tray = r.new_tray(spec_name="50", rows=5, cols=10, capture_seq=1, captured_t_s=1.0, method="threshold",
                      path_order="row-major")
    job = r.stage_job(tray, 0, job_id=1, command_seq=1, cells=list(range(50)))
    print("ready", flush=True)
    i = 0
    while True:
        r.record_operation(job, idx=i % 50, position=i % 50, cull_ok=True, replant_ok=True, cycle_s=5.0)
        r.set_state("written", i)
        i += 1
    """
)


def test_a_killed_writer_loses_no_committed_event(tmp_path):
    """SIGKILL in the middle of writing: every event it reported as committed is there."""
    path = tmp_path / "killed.db"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        assert proc.stdout.readline().strip() == "ready"
        reader = Records(path)
        seen = -1
        while seen < 30:
            seen = int(reader.get_state("written", "-1"))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        reader.close()
    finally:  # a failed step must not leave the writer running for ever
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    after = Records(path)
    written = int(after.get_state("written"))
    assert written >= seen
    ops = after.operations(after.open_trays()[0].id)
    # each state write follows its operation in a later transaction: all those operations are there
    assert len(ops) >= min(50, written + 1)
    after.close()


def test_records_of_this_schema_open_while_another_process_holds_the_write_lock(tmp_path):
    """The dashboard or an export opens the records while the host writes: opening reads the schema and takes no write
    lock (before, it waited for one, and a busy writer held it past the 10 s busy timeout: "database is locked")."""
    path = tmp_path / "busy.db"
    Records(path).close()
    writer = sqlite3.connect(str(path), isolation_level=None)
    writer.execute("BEGIN IMMEDIATE")  # the host in the middle of an event
    try:
        reader = Records(path)
        assert reader.open_trays() == []
        reader.close()
    finally:
        writer.execute("ROLLBACK")
        writer.close()
