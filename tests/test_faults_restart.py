"""A shift with faults (issue 14): a restarted host picks up where the line is.

The host is stopped (its heartbeat stops, as when its process dies) and a new one is started on
the same records, against the PLC runtime over real Modbus TCP (tests/test_host_line.py's bench).
"""

from __future__ import annotations

import pytest
from fault_rig import fault_bench, host_on  # noqa: F401 - the fixture
from test_host_line import _start_line

from core.contract.vocabulary import State
from host.records import Records
from host.service import HostService


def _watchdog(b) -> None:
    b.wait(lambda: b.status().alarm_name == "HOST_WATCHDOG", timeout_s=30, what="the PLC's host watchdog")


@pytest.mark.slow
def test_a_restarted_host_turns_auto_back_on_with_no_tray_in_hand(rig, tmp_path):
    b = rig(seed=4, plc={"hold_tray_after_job": True})
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        b.wait(lambda: service.line.trays_done >= 1 and b.status().state == State.AUTO_WAIT_TRAY, what="tray done")
    finally:
        service.stop()
    _watchdog(b)
    service = host_on(b, tmp_path)
    try:
        b.wait(lambda: b.status().state == State.AUTO_WAIT_TRAY and not b.status().alarm_code, what="auto again")
    finally:
        service.stop()


@pytest.mark.slow
def test_a_job_that_ended_while_the_host_was_down_is_checked_and_retried(rig, tmp_path):
    b = rig(seed=4, plc={"hold_tray_after_job": True}, cull={"verify_rounds": 1})

    def start() -> HostService:  # the check re-images the same picture: every bad cell still looks bad
        return HostService(b.config, plc_url=b.url, camera_source=str(b.image), verify_camera_source=str(b.image),
                           db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()

    service = start()
    try:
        _start_line(service, b)
        b.wait(lambda: b.status().state == State.AUTO_WORKING and b.status().cells_done >= len(b.bad) - 1,
               what="the last cell under way")
    finally:
        service.stop()  # the host dies; the PLC finishes the job before its watchdog stops it
    _watchdog(b)
    assert b.rig.rt.sequencer is None and b.status().last_job_id  # the job ended while no host ran
    service = start()
    try:
        b.wait(lambda: service.line.trays_done >= 1, timeout_s=120, what="tray done after the restart")
        b.wait(lambda: b.status().state == State.AUTO_WAIT_TRAY, what="back in auto")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    first, retry = records.jobs(tray["tray_id"])
    assert first.status == "done" and retry.status == "done" and set(retry.cells) <= set(first.cells)
    assert [i["purpose"] for i in records.images(tray["tray_id"])].count("verify") == 2  # each job had its check
    assert tray["status"] == "done"
    records.close()


@pytest.mark.slow
def test_a_capture_taken_while_the_host_was_down_is_fetched_from_the_camera(rig, tmp_path):
    import shutil

    b = rig(seed=4, trays=2, plc={"hold_tray_after_job": True})
    shutil.copy(b.image, tmp_path / "cap1.jpg")  # a camera that keeps its captures by number

    def start() -> HostService:
        return HostService(b.config, plc_url=b.url, camera_source=str(tmp_path / "cap{capture_seq}.jpg"),
                           verify_camera_source="", db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()

    service = start()
    try:
        _start_line(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="tray 1 done")
    finally:
        service.stop()
    b.wait(lambda: b.status().capture_seq == 2, what="tray 2 pictured while no host ran")
    shutil.copy(b.image, tmp_path / "cap2.jpg")  # the camera has it (it had none while the first host ran)
    _watchdog(b)
    service = start()
    try:
        b.wait(lambda: service.line.trays_done >= 1, timeout_s=120, what="tray 2 done")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    trays = {t["capture_seq"]: t for t in records.tray_rows()}
    assert trays[2]["status"] == "done" and trays[2]["close_reason"] is None  # worked, not "no picture"
    assert len(records.jobs(trays[2]["tray_id"])) == 1 and trays[2]["failed_cells"] == trays[1]["failed_cells"] > 0
    records.close()
