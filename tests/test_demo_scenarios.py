"""Scripted shifts (issue 14): `cullreplant demo --headless --scenario FILE --json` on the shipped acceptance
scenarios, the operator's actions given through the host's command API on the PLC's clock; the outcomes are
read from the summary and from the host's own records in the work folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from host.records import Records

SCENARIOS = Path(__file__).resolve().parents[1] / "conveyor" / "scenarios"


def _demo(cli, tmp_path: Path, name: str, *extra: str) -> dict:
    result = cli("demo", "--headless", "--scenario", str(SCENARIOS / name), "--json", "--workdir", str(tmp_path), *extra,
                 timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)
    assert all(row["ok"] for row in summary["operator"]), summary["operator"]
    return summary


def _bad_cells(records: Records, tray_id: int) -> list[int]:
    return sorted(c.idx for c in records.cells(tray_id, 0) if c.action == "cull")


@pytest.mark.slow
def test_an_estop_mid_job_then_reset_home_start_finishes_the_tray(cli, tmp_path):
    summary = _demo(cli, tmp_path, "estop_recovery.toml")
    assert [o["action"] for o in summary["operator"]] == ["estop", "reset_alarm", "home", "auto_on"]
    assert summary["operator"][0]["state_before"] == "AUTO_WORKING"
    (tray,) = summary["trays"]
    assert tray["status"] == "done" and tray["cells_unworked"] == []
    assert summary["totals"]["trays_by_status"] == {"done": 1} and summary["totals"]["Q_pct"] is not None
    records = Records(tmp_path / "records.db")
    cut, *rest = records.jobs(tray["tray"])
    assert cut.status == "stopped" and rest and rest[0].status == "done"
    ops = records.operations(tray["tray"])
    done_first = {op.idx for op in ops if op.job_row == cut.id}
    # the rest of the job is the cells the cut one left, from the PLC's bitmaps: every bad cell worked, none twice
    assert done_first and sorted(done_first | set(rest[0].cells)) == _bad_cells(records, tray["tray"])
    assert not done_first & set(rest[0].cells)
    # no plug culled twice: a cell is culled again only after a replant of it (a replanted seedling the check found
    # fallen over or weak), never the same plug twice
    last: dict[int, object] = {}
    for op in sorted(ops, key=lambda o: (o.job_row, o.position)):
        if op.cull_ok == 1 and op.idx in last:
            assert last[op.idx].replant_ok, f"cell {op.idx} culled twice without a replant between"
        last[op.idx] = op
    assert {op.idx for op in ops} <= set(_bad_cells(records, tray["tray"]))  # no healthy cell touched
    # a cell whose plug was out (culled, not replanted: the cell in hand at the e-stop, or a lost replant) is
    # replanted without a cull afterwards, never culled again gripping nothing
    emptied = {op.idx for op in ops if op.cull_ok == 1 and not op.replant_ok}
    later = [op for op in ops if op.idx in emptied and op.cull_ok != 1]
    assert all(op.cull_ok is None for op in later) and {op.idx for op in later} == emptied
    records.close()


@pytest.mark.slow
def test_an_estop_mid_job_with_let_pass_records_the_tray_interrupted_and_out_of_q(cli, tmp_path):
    summary = _demo(cli, tmp_path, "estop_let_pass.toml")
    (tray,) = summary["trays"]
    assert tray["status"] == "interrupted" and "let pass by the operator" in tray["close_reason"]
    assert tray["cells_unworked"] and tray["rounds"] == 1
    totals = summary["totals"]
    assert totals["trays_by_status"] == {"interrupted": 1}
    assert totals["Q_pct"] is None and totals["Q1_pct"] is None and totals["Q2_pct"] is None  # excluded, not Q 0
    records = Records(tmp_path / "records.db")
    assert not {op.idx for op in records.operations(tray["tray"])} & set(tray["cells_unworked"])
    records.close()


@pytest.mark.slow
def test_a_parameter_changed_mid_job_reaches_the_next_job_without_a_busy_alarm(cli, tmp_path):
    summary = _demo(cli, tmp_path, "parameter_change.toml")
    (change,) = summary["operator"]
    assert change["state_before"] == "AUTO_WORKING" and change["result"] == "SAVED"
    first, second = summary["trays"]
    assert first["parameters"]["picking_depth_mm"] == pytest.approx(41.0)  # the job it ran with
    assert second["parameters"]["picking_depth_mm"] == pytest.approx(38.0)
    assert first["status"] == second["status"] == "done"
    assert not [a for a in summary["alarms"] if a["name"] == "PARAMETER_REFUSED" or "busy" in a["text"]], summary["alarms"]


@pytest.mark.slow
def test_a_plc_power_cycle_mid_job_the_host_resumes_and_says_it_in_words(cli, tmp_path):
    summary = _demo(cli, tmp_path, "power_cycle.toml")
    (cut,) = summary["faults_set"]
    assert cut["ok"] and cut["state_before"] == "AUTO_WORKING"  # mid-job: after its second cell
    assert [o["action"] for o in summary["operator"]] == ["home", "auto_on"]
    assert summary["operator"][0]["state_before"] == "BOOT"  # the PLC's memory was lost: unhomed
    first = summary["trays"][0]
    assert first["status"] == "interrupted" and "restarted" in first["close_reason"] and first["cells_unworked"]
    lost = [a for a in summary["alarms"] if a["name"] == "PLC_LINK_LOST"]
    for alarm in lost:  # the link may ride through a 2 s boot; if it did not, the words and the clearing
        assert alarm["text"].startswith("The machine's controller does not answer since ") and alarm["cleared"]
        assert "Modbus" not in alarm["text"]
    assert all(a["cleared"] for a in summary["alarms"]), summary["alarms"]  # back in auto: PLC_RESTARTED cleared
    assert summary["operator"][1]["state_after"].startswith("AUTO_")  # the line is back in auto
    # no record lost: every tray the camera pictured has one, in a final state with its reason; a tray the reboot caught
    # before the camera is run out unpictured by the conveyor's power-up run (no host could know it): counted apart
    assert summary["world_trays_without_record"] == []
    assert len(summary["trays"]) + len(summary["world_trays_never_pictured"]) == 2
    for tray in summary["trays"][1:]:
        assert tray["status"] == "done" or (tray["status"] == "lost track" and "restarted" in tray["close_reason"])

