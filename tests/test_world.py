"""The bench world under the real PLC runtime: trays from a scenario through the whole line, scored.

The host is stood in for by a test driver that reads the truth through the world (the lab
interface's data) and culls exactly the unqualified cells, as the issue's acceptance asks:
what is measured is the line and the mechanism, not a classifier.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from conveyor.scenario import ScenarioError, load_scenario
from conveyor.scoring import upright_healthy
from conveyor.world import BenchWorld
from core.config import load_config
from core.contract.vocabulary import Command, State
from plc_emulator.runtime import PlcRuntime

SCENARIOS = Path(__file__).resolve().parents[1] / "conveyor" / "scenarios"
UNQUALIFIED = ("empty", "weak")


class TruthHost:
    """Drives the PLC like a host whose classifier is always right: it reads the tray's truth."""

    def __init__(self, world: BenchWorld, runtime: PlcRuntime) -> None:
        self.world, self.rt, self.seq = world, runtime, 0
        self.jobs: dict[int, dict] = {}  # tray id -> what was culled and what the PLC reported
        self.stop_errors_mm: list[float] = []

    def send(self, command: Command):
        self.seq += 1
        return self.rt.command(self.seq, command)

    def start(self) -> None:
        assert self.send(Command.HOME).name == "ACCEPTED"
        assert self.rt.run_until(lambda r: r.state == State.IDLE, 200), self.rt.status().alarm_name
        assert self.send(Command.AUTO_ON).name == "ACCEPTED"

    def run(self, trays_out: int, timeout_s: float = 3000, *, until_alarm: bool = False) -> None:
        end = self.rt.now_s + timeout_s
        while len(self.world.finished) < trays_out:
            assert self.rt.now_s < end, "line did not finish"
            self.rt.run_until(lambda r: r.state in (State.AUTO_WAIT_JOB, State.ALARM)
                              or len(self.world.finished) >= trays_out, 300)
            status = self.rt.status()
            if until_alarm and status.state == State.ALARM:
                return
            assert status.state != State.ALARM, (status.alarm_name, list(self.world.events)[-5:])
            if status.state == State.AUTO_WAIT_JOB:
                self._work(status.station_capture_seq)

    def _work(self, capture_no: int) -> None:
        capture = self.world.capture(capture_no)
        body = next(b for b in self.world.line.trays if b.tray_id == capture.tray_id)
        tray = body.payload
        self.stop_errors_mm.append(self.world.line.grid_lead_error_mm(body, tray.placement.grid_lead_mm))
        mask = frozenset(i for i, cell in enumerate(tray.cells) if cell.cls in UNQUALIFIED or not cell.plug)
        self.rt.stage_job(job_id=tray.tray_id, tray_rows=tray.spec.rows, tray_cols=tray.spec.cols, cull_mask=mask)
        assert self.send(Command.START_JOB).name == "ACCEPTED", self.rt.status().command_message
        while True:
            self.rt.run_until(lambda r: r.state not in (State.AUTO_WORKING,), 3000)
            status = self.rt.status()
            if status.state == State.ALARM and status.alarm_name == "SUPPLY_EXHAUSTED":
                self.world.replace_supply()
                self.send(Command.SUPPLY_REPLACED)
                continue
            break
        assert status.state == State.AUTO_RELEASE, status.alarm_name
        self.jobs[tray.tray_id] = {"mask": mask, "culled_ok": status.culled_ok, "cull_failed": status.cull_failed,
                                   "replant_failed": status.replant_failed}


def line(scenario: str, **overrides):
    config = load_config(overrides={"plc": {"speed_factor": 0.0}, **overrides})
    world = BenchWorld(config, SCENARIOS / scenario, seed=1)
    runtime = PlcRuntime(config, world, seed=1)
    host = TruthHost(world, runtime)
    host.start()
    return world, runtime, host


def test_five_scripted_trays_run_through_the_whole_line_and_are_scored():
    world, runtime, host = line("five_trays.toml")
    host.run(5)
    finished = world.finished
    assert [t.tray_id for t in finished] == [1, 2, 3, 4, 5]
    assert all(len(t.captures) == 1 for t in finished)  # imaged once each, at sensor 1
    assert max(abs(e) for e in host.stop_errors_mm) <= 2.0, host.stop_errors_mm
    for tray in finished:
        job = host.jobs[tray.tray_id]
        for i, (intake, now) in enumerate(zip(tray.intake, tray.cells, strict=True)):
            if i not in job["mask"]:
                assert now == intake  # the truth changes only where the machine worked
    scores = {s.tray_id: s for s in world.scores()}
    for tray in finished:
        s, job = scores[tray.tray_id], host.jobs[tray.tray_id]
        assert s.failed_cells == len(job["mask"]) == sum(c.cls in UNQUALIFIED for c in tray.intake)
        assert s.not_culled == job["cull_failed"]  # the PLC saw each failed cull (jaw empty after the lift)
        assert s.replant_failed >= job["replant_failed"]  # plus the ones that fell over, which it cannot see
        assert s.healthy_culled == 0
        assert s.ok_at_outfeed == sum(upright_healthy(c) for c in tray.cells)
        assert s.q_pct == pytest.approx(100 * (s.failed_cells - s.not_culled - s.replant_failed) / s.failed_cells)
        assert s.h_pct is not None and 0 < s.h_pct < 100
    assert len(world.discard) == sum(j["culled_ok"] for j in host.jobs.values())
    summary = world.score_summary()["summary"]
    assert summary["trays"] == 5 and 50 < summary["q_pct_mean"] <= 100


def test_a_tray_left_on_the_belt_at_power_up_runs_out_unworked():
    world, runtime, host = line("power_up_tray.toml")
    host.run(3)
    assert [t.tray_id for t in world.finished] == [1, 2, 3]
    leftover = world.finished[0]
    assert leftover.captures == [] and leftover.cells == list(leftover.intake)
    assert sorted(host.jobs) == [2, 3]


def test_a_dead_sensor_raises_its_alarm_through_the_plc():
    world, runtime, host = line("sensor_faults.toml")
    host.run(6, until_alarm=True)
    status = runtime.status()
    assert status.alarm_name == "SENSOR1_STUCK", (status.alarm_name, list(world.events)[-5:])
    runtime.run_for(1.0)  # the belt ramps down
    assert runtime.now_s > 40 and not world.line.belt_moving


def test_scenario_refusals_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[tray]]\ncells = "HHX"\nspec = "3x1"\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: tray\[0\]: cells has unknown letter\(s\) X"):
        BenchWorld(load_config(), bad)
    bad.write_text("[[fault]]\nat_s = 3\nsensor3 = 'dead'\n")
    with pytest.raises(ScenarioError, match=r"fault\[0\]: unknown fault 'sensor3'"):
        load_scenario(bad)
    bad.write_text("[[tray]]\nmoisture = 3\n")
    with pytest.raises(ScenarioError, match=r"unknown key 'tray\[0\].moisture' \(did you mean 'tray\[0\].moisture_pct'\?\)"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "none.toml")
