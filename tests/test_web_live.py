"""The dashboard's live snapshot through the end of a job round (issue 14 point 4: the machine view froze for
seconds at the end of every round, then jumped).

The host against the PLC runtime over real Modbus TCP (tests/test_host_line.py's bench), with the check after each
job (the tray held at the station, re-imaged, retried). The check's picture is held back on an event, so the round
end stays in progress for as long as the test wants; meanwhile the snapshot must go on following the PLC.
"""

from __future__ import annotations

import threading

import pytest
from test_host_line import Bench, _start_line

from core.contract.vocabulary import State
from host.service import HostService


@pytest.fixture
def line(tmp_path):
    b = Bench(tmp_path, seed=4, plc={"hold_tray_after_job": True}, cull={"verify_rounds": 1})
    service = HostService(b.config, plc_url=b.url, camera_source=str(b.image), verify_camera_source=str(b.image),
                          db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    yield b, service
    service.stop()
    b.stop()


def _hold_the_check_picture(service: HostService) -> tuple[threading.Event, threading.Event]:
    """The verify camera's grab waits for `release`; `entered` is set when the round end asks for its picture."""
    camera = service.verify_camera
    grab = camera.grab
    entered, release = threading.Event(), threading.Event()

    def held_grab(*args, **kw):
        entered.set()
        release.wait(60)
        return grab(*args, **kw)

    camera.grab = held_grab
    return entered, release


@pytest.mark.slow
def test_the_snapshot_follows_the_plc_while_the_round_end_waits_for_its_check(line):
    b, service = line
    entered, release = _hold_the_check_picture(service)
    try:
        _start_line(service, b)
        assert entered.wait(90), "the round end never asked for its check picture"
        b.wait(lambda: (service.snapshot().get("tray") or {}).get("phase") == "awaiting check", timeout_s=10,
               what="the tray in the snapshot waiting for its check")
        assert service.line.round_end.checking
        version = service.snapshot()["version"]
        b.rig.rt.set_estop_coil(True)  # the e-stop (its bus coil, as a panel would) pressed while the host waits for the check picture
        b.wait(lambda: (service.snapshot().get("machine") or {}).get("state") == "ESTOP", timeout_s=10,
               what="the e-stop in the published snapshot during the round end")
        assert service.snapshot()["version"] > version
        assert not release.is_set() and service.line.round_end.checking  # the check is still held: nothing waited for it
    finally:
        release.set()


@pytest.mark.slow
def test_a_held_check_then_lets_the_tray_be_retried_or_released_and_done(line):
    b, service = line
    entered, release = _hold_the_check_picture(service)
    try:
        _start_line(service, b)
        assert entered.wait(90), "the round end never asked for its check picture"
        readings = service.plc.readings
        b.wait(lambda: service.plc.readings >= readings + 5, timeout_s=10, what="PLC readings during the check")
        assert service.line.jobs.work.phase.value == "awaiting check" and b.status().state == State.AUTO_WAIT_JOB
        release.set()
        b.wait(lambda: service.line.trays_done >= 1, timeout_s=120, what="the tray done after its check")
    finally:
        release.set()
    (tray,) = service.records.tray_rows()
    assert tray["status"] == "done" and tray["rounds"] >= 1
    assert "verify" in [i["purpose"] for i in service.records.images(tray["tray_id"])]
