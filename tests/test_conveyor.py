"""The conveyor controller driving the physical line: flow, stop accuracy, jams, stuck sensors, power-up.

The controller only ever gets the sensor beams and the belt-moving feedback; the line (the
truth) is read here to check what it did.
"""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conveyor.controller import ConveyorController
from conveyor.line import Line, LinePhysics
from conveyor.rules import EVENT_RULES, MOTION_RULES
from core.config import ConveyorConfig, load_config
from core.plant_io import PlantInputs

TRAY_MM = 280.0
GRID_LEAD_MM = 10.0


class Run:
    """The controller and the line, stepped as the PLC scan would: outputs of one scan drive the next interval."""

    def __init__(self, cfg: ConveyorConfig, *, trays: int = 0, seed: int = 0, dt_s: float = 0.01,
                 physics: LinePhysics | None = None, work_s: float = 0.5) -> None:
        self.cfg, self.dt_s, self.work_s = cfg, dt_s, work_s
        self.ctl = ConveyorController(cfg, tray_length_mm=TRAY_MM, grid_lead_mm=GRID_LEAD_MM)
        self.line = Line(cfg, physics or LinePhysics(), seed=seed)
        for i in range(trays):
            self.line.enqueue(i + 1, TRAY_MM)
        self.t_s = 0.0
        self.decision = None
        self.auto_on, self.stop = True, False
        self.job_done_override: bool | None = None
        self.at_station_since: float | None = None
        self.captured: list[int] = []  # tray ids under sensor 1 when a capture fired
        self.stations: list[tuple[int, int, float]] = []  # (tray id, capture no, stop error mm)
        self.raw_edges: dict[int, list[int]] = {}  # tray id -> sensors in the order their beams first saw it
        self.overlaps = 0
        self.first = True

    def step(self) -> None:
        d = self.decision
        dt = 0.0 if self.first else self.dt_s
        self.first = False
        s1, s2 = self.line.step(d.belt_run if d else False, d.belt_speed_mm_s if d else 0.0, dt)
        self.t_s += dt
        self._record_truth(s1, s2)
        at = self.at_station_since
        job_done = at is not None and self.t_s - at >= self.work_s
        if self.job_done_override is not None:
            job_done = self.job_done_override
        d = self.ctl.scan(self.t_s, PlantInputs(sensor1=s1, sensor2=s2, belt_moving=self.line.belt_moving),
                          auto_on=self.auto_on, job_done=job_done, stop=self.stop)
        self.decision = d
        if d.capture:
            tray = self.line.tray_at(self.cfg.sensor1_mm, tolerance_mm=2.0)  # skew: a corner meets the beam first
            self.captured.append(tray.tray_id if tray else -1)
        if d.tray_at_station and self.at_station_since is None:
            self.at_station_since = self.t_s
            tray = self.line.tray_at(self.cfg.sensor2_mm)
            self.stations.append((tray.tray_id, d.station_capture_no, self.line.grid_lead_error_mm(tray, GRID_LEAD_MM)))
        if not d.tray_at_station:
            self.at_station_since = None

    def _record_truth(self, s1: bool, s2: bool) -> None:
        trays = self.line.trays
        for ahead, behind in zip(trays, trays[1:], strict=False):
            if behind.lead_mm > ahead.trail_mm + 1e-9:
                self.overlaps += 1
        for index, beam in enumerate((self.cfg.sensor1_mm, self.cfg.sensor2_mm)):
            for tray in trays:
                if tray.trail_mm < beam < tray.lead_mm:
                    seen = self.raw_edges.setdefault(tray.tray_id, [])
                    if index + 1 not in seen:
                        seen.append(index + 1)

    def until(self, predicate, limit_s: float = 300.0) -> None:
        end = self.t_s + limit_s
        while not predicate(self):
            if self.t_s > end:
                raise AssertionError(f"not reached in {limit_s} s; decision {self.decision}")
            self.step()

    def run_for(self, seconds: float) -> None:
        end = self.t_s + seconds
        while self.t_s < end:
            self.step()

    def alarmed(self) -> bool:
        return self.decision is not None and self.decision.alarm is not None

    def done(self, trays: int) -> bool:
        return len(self.line.left) == trays or self.alarmed()


def conveyor(**changes) -> ConveyorConfig:
    return dataclasses.replace(load_config().conveyor, **changes)


@st.composite
def lines(draw):
    """Valid lines whose approach is slow enough for the scan: the edge falls somewhere inside a scan, so the
    stop repeats to about +-(approach speed x scan / 2) plus the sensor's and the tray's own scatter (~1 mm)."""
    dt_s = draw(st.sampled_from([0.005, 0.01, 0.02]))
    speed = draw(st.floats(60, 400))
    creep = draw(st.sampled_from([0.0, 20.0, 50.0]))
    if creep == 0.0:
        speed = min(speed, 1.2 / dt_s)
    accel = draw(st.floats(200, 1500))
    debounce = draw(st.sampled_from([0.0, 0.01, 0.02, 0.03]))
    base = conveyor(speed_mm_s=speed, creep_speed_mm_s=creep, accel_mm_s2=accel, debounce_s=debounce)
    cfg = dataclasses.replace(base, sensor2_mm=base.work_stop_mm - base.stop_distance_mm() - 0.5 - draw(st.floats(0, 40)))
    assert cfg.validate() is None
    return cfg, dt_s


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(line=lines(), trays=st.integers(1, 4), seed=st.integers(0, 2**16), work_s=st.floats(0.0, 3.0))
def test_trays_flow_in_order_without_overlap_and_stop_within_2_mm(line, trays, seed, work_s):
    cfg, dt_s = line
    run = Run(cfg, trays=trays, seed=seed, dt_s=dt_s, work_s=work_s)
    run.until(lambda r: r.done(trays))
    assert not run.alarmed(), run.decision.alarm_detail
    assert run.overlaps == 0
    ids = list(range(1, trays + 1))
    assert [t.tray_id for t in run.line.left] == ids
    assert run.captured == ids  # one capture per tray, each of the tray under sensor 1
    assert [s[0] for s in run.stations] == ids and [s[1] for s in run.stations] == ids
    assert all(run.raw_edges[i] == [1, 2] for i in ids)  # sensor 1 then sensor 2, once each
    errors = [s[2] for s in run.stations]
    assert max(abs(e) for e in errors) <= 2.0, errors


def test_a_pause_during_the_approach_still_stops_on_the_mark():
    run = Run(conveyor(), trays=1)
    run.until(lambda r: r.decision and r.decision.station_phase == "stopping")
    run.stop = True
    run.run_for(1.0)
    assert run.line.v_mm_s == 0.0 and not run.decision.tray_at_station
    run.stop = False
    run.until(lambda r: r.stations)
    assert abs(run.stations[0][2]) <= 2.0


def test_job_done_left_high_does_not_release_the_next_tray():
    run = Run(conveyor(), trays=2)
    run.until(lambda r: r.decision and r.decision.tray_at_station)
    run.job_done_override = True
    run.until(lambda r: r.decision.tray_released)
    run.until(lambda r: r.decision.tray_at_station)
    run.run_for(5.0)
    assert run.decision.tray_at_station and run.decision.station_capture_no == 2
    run.job_done_override = False
    run.step()
    run.job_done_override = True
    run.until(lambda r: r.decision.tray_released)


def test_jam_between_the_sensors_raises_conveyor_jam():
    run = Run(conveyor(), trays=2)
    run.line.jam_at_mm = 1200.0
    run.until(lambda r: r.alarmed())
    assert run.decision.alarm == "CONVEYOR_JAM" and "did not reach sensor 2" in run.decision.alarm_detail
    assert not run.decision.belt_run
    assert run.overlaps == 0  # the second tray closed up against the held one, never into it


def test_a_tray_that_will_not_leave_the_station_is_a_jam():
    run = Run(conveyor(), trays=1)
    run.until(lambda r: r.decision and r.decision.tray_at_station)
    run.line.jam_at_mm = run.line.trays[0].lead_mm + 5.0
    run.until(lambda r: r.alarmed())
    assert run.decision.alarm == "CONVEYOR_JAM" and "did not clear sensor 2" in run.decision.alarm_detail


def test_a_blocked_belt_drive_is_a_jam():
    run = Run(conveyor(), trays=1)
    run.run_for(3.0)
    run.line.motor_blocked = True
    run.until(lambda r: r.alarmed(), limit_s=5.0)
    assert run.decision.alarm == "CONVEYOR_JAM" and "not moving" in run.decision.alarm_detail


def test_sensor1_stuck_on_is_detected_when_its_tray_reaches_sensor2():
    run = Run(conveyor(), trays=2)
    run.until(lambda r: r.captured)
    run.line.sensors[0].fault = "stuck_on"
    run.until(lambda r: r.alarmed())
    assert run.decision.alarm == "SENSOR1_STUCK"


def test_a_dead_sensor1_is_detected_when_an_unseen_tray_passes_sensor2():
    run = Run(conveyor(), trays=1)
    run.run_for(6.0)  # past the power-up window
    run.line.sensors[0].fault = "dead"
    run.line.enqueue(2, TRAY_MM)
    run.until(lambda r: r.alarmed())
    assert run.decision.alarm == "SENSOR1_STUCK" and "never saw" in run.decision.alarm_detail
    assert run.captured == [1]  # tray 2 was never imaged


def test_sensor2_stuck_on_with_no_tray_near_is_detected():
    run = Run(conveyor(), trays=0)
    run.run_for(12.0)
    run.line.sensors[1].fault = "stuck_on"
    run.until(lambda r: r.alarmed(), limit_s=10.0)
    assert run.decision.alarm == "SENSOR2_STUCK"


def test_sensor2_dying_under_the_tray_at_the_station_is_detected():
    run = Run(conveyor(), trays=1)
    run.job_done_override = False
    run.until(lambda r: r.decision and r.decision.tray_at_station)
    run.line.sensors[1].fault = "dead"
    run.run_for(0.2)
    assert run.decision.alarm == "SENSOR2_STUCK"


@pytest.mark.parametrize("lead_mm", [1800.0, 1300.0, 820.0])
def test_a_tray_on_the_belt_at_power_up_is_run_out_unworked(lead_mm):
    """At sensor 2, between the sensors, or straddling sensor 1: it was never imaged as a whole."""
    run = Run(conveyor(), trays=0)
    leftover = run.line.enqueue(99, TRAY_MM)
    run.line.queue.remove(leftover)
    run.line.place(leftover, lead_mm)
    run.line.enqueue(1, TRAY_MM)
    run.until(lambda r: r.done(2))
    assert not run.alarmed(), run.decision.alarm_detail
    assert [t.tray_id for t in run.line.left] == [99, 1]
    assert run.captured == [1] and [s[0] for s in run.stations] == [1]
    assert run.decision.purged == 1


def test_the_startup_run_moves_the_belt_without_auto():
    run = Run(conveyor(), trays=0)
    run.auto_on = False
    run.run_for(1.0)
    assert run.decision.belt_run and run.line.belt_moving
    run.run_for(2.0)
    assert not run.decision.belt_run
    assert run.line.odo_mm == pytest.approx(150.0 * 2.0, rel=0.05)


def test_reset_after_a_jam_resyncs_and_the_line_flows_again():
    run = Run(conveyor(), trays=2)
    run.line.jam_at_mm = 1200.0
    run.until(lambda r: r.alarmed())
    run.line.jam_at_mm = None  # the operator clears the belt: the jammed tray is lifted off
    run.line.remove(1)
    run.ctl.reset_alarm()
    run.step()
    assert not run.alarmed()
    run.until(lambda r: len(r.line.left) == 1 or r.alarmed())
    assert not run.alarmed(), run.decision.alarm_detail
    assert run.overlaps == 0 and [t.tray_id for t in run.line.left] == [2]


def test_speed_change_that_cannot_hold_the_work_position_is_refused():
    ctl = ConveyorController(conveyor(creep_speed_mm_s=0.0, sensor2_mm=1600.0))
    ctl.set_speed(150.0)
    with pytest.raises(ValueError, match="refused"):
        ctl.set_speed(400.0)


def test_every_rule_has_an_id_condition_and_action_text():
    ids = [r.id for r in EVENT_RULES] + [r.id for r in MOTION_RULES]
    assert len(ids) == len(set(ids))
    for rule in (*EVENT_RULES, *MOTION_RULES):
        assert rule.when and rule.then
