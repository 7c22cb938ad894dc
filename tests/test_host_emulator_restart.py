"""The emulator process killed in the middle of a job and started again: the host notices, records why, goes on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from core.config import load_config
from cullreplant.commands.demo import free_port
from host.records import Records
from host.service import HostService

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class EmulatorProcess:
    def __init__(self, config_file, modbus: int, lab: int):
        self.args = [sys.executable, "-m", "cullreplant", "emulator", "--config", str(config_file),
                     "--modbus-tcp", f"127.0.0.1:{modbus}", "--lab-http", f"127.0.0.1:{lab}"]
        self.proc = None

    def start(self):
        self.proc = subprocess.Popen(self.args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        for line in self.proc.stdout:
            if line.strip() == "ready":
                return
        raise AssertionError("the emulator did not start")

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(20)


def _wait(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what}: not reached in {timeout_s} s"
        time.sleep(0.02)


def _state(service):
    view = service.plc.view
    return view.status if view is not None and service.plc.health.ok else None


@pytest.mark.slow
def test_emulator_killed_mid_job_tray_closed_with_reason_then_the_line_goes_on(tmp_path):
    config = load_config(overrides={"tray": {"spec": "21"}, "plc": {"speed_factor": 10.0, "seed": 5},
                                    "cull": {"verify_rounds": 0}, "host": {"reconnect_max_s": 0.5}})
    config_file = tmp_path / "machine.toml"
    config_file.write_text(config.to_toml())
    modbus, lab = free_port(), free_port()
    emulator = EmulatorProcess(config_file, modbus, lab)
    emulator.start()
    service = HostService(config, plc_url=f"modbus-tcp://127.0.0.1:{modbus}",
                          camera_source=f"snapshot+http://127.0.0.1:{lab}/captures/{{capture_seq}}.jpg",
                          verify_camera_source="", db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    try:
        _wait(lambda: _state(service) is not None, 30, "PLC link")
        assert service.command("home", user="t").ok
        _wait(lambda: _state(service) and _state(service).state.name == "IDLE", 60, "homed")
        assert service.command("auto_on", user="t").ok
        _wait(lambda: _state(service) and _state(service).state.name == "AUTO_WORKING" and _state(service).cells_done >= 1,
              90, "a job under way")
        in_hand = service.line.tray_in_hand()
        emulator.kill()
        _wait(lambda: any(a["name"] == "PLC_LINK_LOST" for a in service.alarms(active_only=True)), 20, "link loss seen")
        emulator.start()
        _wait(lambda: service.records.tray(in_hand["tray_id"]).status == "interrupted", 30, "tray interrupted")
        assert not any(a["name"] == "PLC_LINK_LOST" for a in service.alarms(active_only=True))
        # the line goes on with the fresh PLC
        assert service.command("home", user="t").ok
        _wait(lambda: _state(service) and _state(service).state.name == "IDLE", 60, "homed again")
        assert service.command("auto_on", user="t").ok
        _wait(lambda: service.line.trays_done >= 1, 120, "a tray done after the restart")
        # homed and back in auto: the PLC restart is over (issue 14)
        assert not any(a["name"] == "PLC_RESTARTED" for a in service.alarms(active_only=True))
    finally:
        service.stop()
        emulator.stop()
    records = Records(tmp_path / "r.db")
    closed = records.tray(in_hand["tray_id"])
    assert "restarted" in closed.close_reason and closed.status == "interrupted"  # cut off, never `done` (issue 14)
    assert closed.cells_unworked and set(json.loads(closed.cells_unworked)) <= set(records.jobs(in_hand["tray_id"])[0].cells)
    (job,) = records.jobs(in_hand["tray_id"])
    assert job.status == "abandoned"
    ops = [op.idx for op in records.operations(in_hand["tray_id"])]
    assert len(ops) == len(set(ops)) and set(ops) <= set(job.cells)
    assert "PLC_RESTARTED" in [a["name"] for a in records.alarms()]
    assert any(t["status"] == "done" and t["tray_id"] > in_hand["tray_id"] for t in records.tray_rows())
    records.close()
