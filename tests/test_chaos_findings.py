"""What bench chaos found (issue 14), each as a test: the host against the PLC runtime over Modbus TCP
(tests/test_host_line.py's bench), the fault made by hand at the moment the chaos run met it."""

from __future__ import annotations

import pytest
from fault_rig import fault_bench, host_on, on_first_call  # noqa: F401 - the fixture
from test_host_line import _start_line

from core.contract.vocabulary import CommandResult
from host.records import Records


@pytest.mark.slow
def test_a_job_refused_because_the_machine_lost_its_homing_is_sent_again_after_the_operators_home(rig, tmp_path):
    """Chaos: a stall (position lost) between the host's reading and its START_JOB: the PLC answered REFUSED_NOT_HOMED
    and the host gave the tray up (JOB_REFUSED, closed unworked) although the operator homes and starts again."""
    b = rig(seed=4)
    service = host_on(b, tmp_path)
    # the PLC's answer had it lost its homing just before
    refused = on_first_call(service, "START_JOB", lambda: CommandResult.REFUSED_NOT_HOMED)
    try:
        _start_line(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="the tray done")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    (job,) = records.jobs(tray["tray_id"])
    assert refused and tray["status"] == "done" and job.status == "done"
    assert "JOB_REFUSED" not in [a["name"] for a in records.alarms()]
    records.close()


@pytest.mark.slow
def test_a_job_decided_before_a_reboot_is_not_started_on_the_machine_homed_again_since(rig, tmp_path):
    """Chaos: the PLC rebooted, was homed and started again and brought a tray to the station between the host's
    reading and its START_JOB; the job, meant for the tray before the reboot, culled a cell of the next one."""
    from core.contract.vocabulary import Command, State

    b = rig(seed=4)
    rt = b.rig.rt
    service = host_on(b, tmp_path)

    def reboot_home_and_start():
        rt.faults.power_cycle(0.0)
        assert rt.command(901, Command.HOME) == CommandResult.ACCEPTED
        b.wait(lambda: rt.state == State.IDLE, what="homed")
        assert rt.command(902, Command.AUTO_ON) == CommandResult.ACCEPTED
        b.wait(lambda: rt.state == State.AUTO_WAIT_JOB, what="the tray at the station again")

    rebooted = on_first_call(service, "START_JOB", reboot_home_and_start)
    try:
        _start_line(service, b)
        b.wait(lambda: rebooted and not service.records.open_trays(), what="the tray closed")
        b.wait(lambda: rt.state == State.AUTO_WAIT_TRAY, what="the tray released")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    assert tray["status"] in ("interrupted", "passed") and "restarted" in tray["close_reason"]
    assert b.rig.plant.tally.discarded == 0 and (rt.last_job is None or not rt.last_job.cells)  # nothing was culled
    records.close()


@pytest.mark.slow
def test_a_supply_exhausted_while_no_host_ran_is_in_the_records_of_the_host_started_after(rig, tmp_path):
    """Issue 14 item 9: the alarm the PLC raised while no host ran is read from its state on connecting and recorded."""
    from core.contract.vocabulary import State

    b = rig(seed=4)
    rt = b.rig.rt
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        b.wait(lambda: b.status().state == State.AUTO_WORKING, what="a job under way")
    finally:
        service.stop()  # the host dies with the job under way
    with rt._lock:
        rt.supply.next_index = rt.supply.spec.cell_count  # the supply tray ran out meanwhile
    b.wait(lambda: b.status().alarm_name == "SUPPLY_EXHAUSTED", what="SUPPLY_EXHAUSTED while no host runs")
    service = host_on(b, tmp_path)
    try:
        b.wait(lambda: "SUPPLY_EXHAUSTED" in [a["name"] for a in service.alarms(active_only=True)], what="recorded")
    finally:
        service.stop()


@pytest.mark.slow
def test_no_picture_passes_the_tray_and_its_alarm_clears_with_the_next_tray_pictured(rig, tmp_path):
    """Issue 14 item 6: the NO_PICTURE alarm was never cleared, and the tray was closed `closed` rather than `passed`."""
    import shutil

    from host.service import HostService

    b = rig(seed=4, trays=2)
    shutil.copy(b.image, tmp_path / "cap2.jpg")  # the camera has no picture of capture 1
    service = HostService(b.config, plc_url=b.url, camera_source=str(tmp_path / "cap{capture_seq}.jpg"),
                          verify_camera_source="", db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    try:
        _start_line(service, b)
        b.wait(lambda: b.rig.conveyor.released >= 2 and not service.records.open_trays(), what="both trays through")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    unseen, seen = records.tray_rows()
    assert unseen["status"] == "passed" and "no picture" in unseen["close_reason"] and seen["status"] == "done"
    (alarm,) = [a for a in records.alarms() if a["name"] == "NO_PICTURE"]
    assert alarm["cleared_t_s"] is not None
    records.close()
