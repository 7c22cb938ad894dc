"""What bench chaos found (issue 14), each as a test: the host against the PLC runtime over Modbus TCP
(tests/test_host_line.py's bench), the fault made by hand at the moment the chaos run met it."""

from __future__ import annotations

import pytest
from fault_rig import fault_bench, host_on  # noqa: F401 - the fixture
from test_host_line import _start_line

from core.contract.vocabulary import CommandResult
from host.records import Records


@pytest.mark.slow
def test_a_job_refused_because_the_machine_lost_its_homing_is_sent_again_after_the_operators_home(rig, tmp_path):
    """Chaos: a stall (position lost) between the host's reading and its START_JOB: the PLC answered REFUSED_NOT_HOMED
    and the host gave the tray up (JOB_REFUSED, closed unworked) although the operator homes and starts again."""
    b = rig(seed=4)
    service = host_on(b, tmp_path)
    link = service.plc
    real_call = link.call
    refused = []

    def call(what, function):
        if what == "START_JOB" and not refused:
            refused.append(what)
            return CommandResult.REFUSED_NOT_HOMED  # the PLC's answer had it lost its homing just before
        return real_call(what, function)

    link.call = call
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
    link = service.plc
    real_call = link.call
    rebooted = []

    def call(what, function):
        if what == "START_JOB" and not rebooted:
            rebooted.append(what)
            rt.faults.power_cycle(0.0)
            assert rt.command(901, Command.HOME) == CommandResult.ACCEPTED
            b.wait(lambda: rt.state == State.IDLE, what="homed")
            assert rt.command(902, Command.AUTO_ON) == CommandResult.ACCEPTED
            b.wait(lambda: rt.state == State.AUTO_WAIT_JOB, what="the tray at the station again")
        return real_call(what, function)

    link.call = call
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
