"""The host against the real PLC runtime over real Modbus TCP: one tray end to end, a host killed mid-job.

The PLC side is the PLC engineer's runtime with the scripted plant and conveyor of
plc_emulator/virtual.py (the truth of one work tray, pick physics from core.pick_model), served by
the bus engineer's Modbus server; the camera is a rendered photograph of that same truth.
The host sees only the bus and the picture.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from core.contract.vocabulary import CellResult, Command, CommandResult, State
from core.tray import parse_tray_spec
from host.records import Records
from host.service import HostService
from plc_emulator.virtual import ScriptedConveyor, VirtualPlc, fast_config, work_order

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEED = 10.0  # emulated seconds per wall second: fast, and the scan loop (which spins at factor 0) leaves the host CPU


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rendered_tray(spec, seed: int, path):
    """A photograph of a random tray and its truth; returns the unqualified cells."""
    from scene import SceneParams, random_truth, render_tray

    truth = random_truth(spec, np.random.default_rng(seed))
    scene = render_tray(spec, truth, SceneParams(tray_px=1100.0), seed=seed)
    cv2.imwrite(str(path), scene.image)
    return sorted(i for i, t in enumerate(truth) if t.cls != "healthy")


class Bench:
    """PLC runtime + scripted plant over Modbus TCP on a free loopback port."""

    def __init__(self, tmp_path, *, spec_name="21", seed=4, trays=1, plc=None, cull=None):
        from plc_emulator.process import Emulator, EmulatorPlan

        self.spec = parse_tray_spec(spec_name)
        self.image = tmp_path / "tray.jpg"
        self.bad = rendered_tray(self.spec, seed, self.image)
        self.config = fast_config(plc={"speed_factor": SPEED, **(plc or {})}, cull=cull or {"verify_rounds": 0},
                                  tray={"spec": spec_name})
        self.rig = VirtualPlc(self.spec, self.bad, config=self.config, conveyor=ScriptedConveyor(trays=trays), seed=seed)
        self.rig.rt.set_speed_factor(SPEED)
        self.port = free_port()
        self.url = f"modbus-tcp://127.0.0.1:{self.port}"
        self.emulator = Emulator(self.config, EmulatorPlan(modbus_tcp=("127.0.0.1", self.port), speed_factor=SPEED),
                                 runtime=self.rig.rt, world=self.rig.plant).start()

    def status(self):
        return self.rig.rt.status()

    def wait(self, predicate, timeout_s=60.0, what="condition"):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f"{what} not reached in {timeout_s} s; PLC {self.status().state.name} {self.status().alarm_name}")

    def stop(self):
        self.emulator.stop()


@pytest.fixture
def bench(tmp_path):
    made = []

    def make(**kw):
        b = Bench(tmp_path, **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.stop()


def _start_line(service: HostService, bench: Bench) -> None:
    bench.wait(lambda: service.plc.health.ok, what="PLC link")
    assert service.command("home", user="test").ok
    bench.wait(lambda: bench.status().state == State.IDLE, what="homed")
    answer = service.command("auto_on", user="test")
    assert answer.ok, answer


@pytest.mark.slow
def test_one_tray_open_loop_in_the_optimized_order_matches_the_plc(bench, tmp_path):
    # seed 5: three cells the planner orders 15, 12, 6 (row-major would be 6, 12, 15)
    b = bench(seed=5, cull={"verify_rounds": 0, "path_order": "optimized"})
    service = HostService(b.config, plc_url=b.url, camera_source=str(b.image), verify_camera_source="",
                          db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    try:
        _start_line(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="tray done")
        snapshot = service.snapshot()
    finally:
        service.stop()
    plc = b.status()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    (job,) = records.jobs(tray["tray_id"])
    decided = [c.idx for c in records.cells(tray["tray_id"], 0) if c.action == "cull"]
    assert sorted(job.cells) == decided and job.status == "done" and len(decided) >= 2
    assert list(job.cells) != decided and work_order(b.rig.rt) == list(job.cells)  # the planned order went over the bus
    assert len(set(decided) ^ set(b.bad)) <= 1  # the classifier (the default CNN) sees the rendered truth
    ops = records.operations(tray["tray_id"])
    assert sorted(op.idx for op in ops) == decided  # every cell recorded exactly once
    # the paper's counts in the records are the PLC's own
    assert tray["failed_cells"] == len(decided)
    assert tray["not_culled"] == plc.cull_failed and tray["replant_failed"] == plc.replant_failed
    assert b.rig.plant.tally.discarded == plc.culled_ok
    # times by the PLC's clock, read over the bus: the job's, each cell's, and the mean of the full cycles
    assert job.plc_s == pytest.approx(plc.job_time_s, abs=0.001)
    assert all(op.cycle_s == pytest.approx(plc.cell_cycle_s[op.idx], abs=0.001) for op in ops)
    full = [plc.cell_cycle_s[i] for i in decided if plc.cell_results[i] == CellResult.OK]
    assert tray["cycle_s_mean"] == (pytest.approx(sum(full) / len(full), abs=0.001) if full else None)
    assert tray["status"] == "done" and tray["rounds"] == 1 and tray["Q_pct"] == tray["Q_verified_pct"]
    assert snapshot["links"]["plc"]["ok"] and snapshot["machine"]["state"].startswith("AUTO")
    assert snapshot["version"] > 0 and snapshot["alarms"] == []
    records.close()


def _read_line(proc, timeout_s: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline() if ready else ""


@pytest.mark.slow
def test_a_host_killed_mid_job_loses_nothing_and_culls_nothing_twice(bench, tmp_path):
    b = bench(spec_name="32", seed=11)
    config_file = tmp_path / "machine.toml"
    config_file.write_text(b.config.to_toml())
    db = tmp_path / "r.db"
    args = [sys.executable, "-m", "cullreplant", "host", "--plc", b.url, "--camera", str(b.image), "--db", str(db),
            "--no-web", "--config", str(config_file), "--status-every", "0"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    first = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    second = None
    try:
        assert "host: PLC" in _read_line(first, 60)
        # drive the line from this side with a bare bus client, as an integrator's panel would
        from host.bus import connect

        with connect(b.url) as panel:
            assert panel.send_command(Command.HOME) == CommandResult.ACCEPTED
            b.wait(lambda: b.status().state == State.IDLE, what="homed")
            assert panel.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
        b.wait(lambda: b.status().cells_done >= 2 and b.status().state == State.AUTO_WORKING, what="job under way")
        job_id = b.status().job_id_active
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        b.wait(lambda: b.status().alarm_name == "HOST_WATCHDOG", what="PLC notices the dead host")
        second = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        b.wait(lambda: b.status().state in (State.AUTO_RELEASE, State.AUTO_WAIT_TRAY), timeout_s=90, what="job finished")
        records = Records(db)
        b.wait(lambda: records.open_trays() == [], what="tray closed")
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                proc.wait(20)
    plc = b.status()
    (tray,) = records.tray_rows()
    (job,) = records.jobs(tray["tray_id"])
    assert job.job_id == job_id and job.status == "done"
    ops = records.operations(tray["tray_id"])
    assert sorted(op.idx for op in ops) == sorted(job.cells)
    assert plc.cells_done == len(job.cells) and b.rig.plant.tally.discarded == plc.culled_ok  # no cell culled twice
    assert tray["status"] == "done" and tray["not_culled"] == plc.cull_failed
    names = [a["name"] for a in records.alarms()]
    assert "HOST_WATCHDOG" in names and records.alarms(active_only=True) == []
    records.close()
