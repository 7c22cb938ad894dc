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
