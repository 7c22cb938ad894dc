"""The conveyor's controller: the PLC calls scan() every cycle with the inputs it read.

It sees only what a PLC sees (the two sensor beams and the belt-moving feedback) and decides
the belt command, when to trigger the camera, when a tray is at the work station, and which
alarm to raise. The decisions come from the rule tables in conveyor/rules.py; this module
only filters the inputs, keeps the belt's dead reckoning and runs the tables.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from conveyor.placement import along_belt
from conveyor.rules import EVENT_RULES, MOTION_RULES
from conveyor.tracking import BeltModel, Geometry, InputFilter, Memory, ScanContext
from core.config import ConveyorConfig, MachineConfig
from core.errors import UserError
from core.plant_io import PlantInputs


@dataclass(frozen=True)
class ConveyorDecision:
    """What the conveyor logic wants this scan."""

    belt_run: bool
    belt_speed_mm_s: float
    capture: bool  # True on exactly one scan per tray: the tray has just met sensor 1 (camera station)
    tray_at_station: bool  # a tray stands still at the work position, ready for its job
    tray_released: bool  # one-scan pulse: the released tray has cleared sensor 2
    alarm: str | None  # "CONVEYOR_JAM", "SENSOR1_STUCK", "SENSOR2_STUCK" (core.contract.vocabulary names); latched
    alarm_detail: str = ""
    capture_no: int = 0  # number of the latest capture (1, 2, ...); a tray keeps its number to the station
    station_capture_no: int = 0  # capture of the tray at sensor 2 (0: none, or a tray never imaged)
    station_phase: str = ""  # "", stopping, at_station, releasing, purging
    trays_tracked: int = 0  # trays seen by sensor 1 not yet at sensor 2
    purged: int = 0  # trays run out unworked (found at power-up, or never seen by sensor 1)
    fired: tuple[str, ...] = ()  # ids of the event rules that fired this scan, then the motion rule


class ConveyorController:
    """Rule-based, sensor-triggered belt logic for one conveyor."""

    def __init__(self, cfg: ConveyorConfig, *, tray_length_mm: float = 280.0, grid_lead_mm: float = 10.0) -> None:
        if not 0 < tray_length_mm < cfg.length_mm:
            raise UserError(f"tray length along the belt {tray_length_mm:g} mm must be > 0 and shorter than the belt")
        if grid_lead_mm < 0:
            raise UserError(f"grid lead {grid_lead_mm:g} mm must be >= 0")
        self.cfg = cfg
        self._tray_length_mm = tray_length_mm
        self._grid_lead_mm = grid_lead_mm
        self.geo = Geometry.of(cfg, tray_length_mm, grid_lead_mm, cfg.speed_mm_s)
        self.belt = BeltModel()
        self._filters = (InputFilter(cfg.debounce_s), InputFilter(cfg.debounce_s))
        self.memory = Memory()
        self._last_s: float | None = None

    @classmethod
    def for_machine(cls, config: MachineConfig) -> ConveyorController:
        """The controller for this machine's line: tray length along the belt and grid lead from the work station's frame."""
        length_mm, grid_lead_mm = along_belt(config)
        return cls(config.conveyor, tray_length_mm=length_mm, grid_lead_mm=grid_lead_mm)

    def set_speed(self, speed_mm_s: float) -> None:
        """Change the running speed (the paper sets it before a run); refused if the work position could not be held."""
        changed = dataclasses.replace(self.cfg, speed_mm_s=speed_mm_s, creep_speed_mm_s=min(self.cfg.creep_speed_mm_s, speed_mm_s))
        problem = changed.validate() if 0 < speed_mm_s <= 1000 else "belt speed must be > 0 and <= 1000 mm/s"
        if problem:
            raise UserError(f"conveyor speed {speed_mm_s:g} mm/s refused: {problem}")
        self.geo = Geometry.of(changed, self._tray_length_mm, self._grid_lead_mm, speed_mm_s)

    def reset_alarm(self) -> None:
        """Clear a latched conveyor alarm; the next scan re-syncs from the sensors as at power-up (no startup run)."""
        memory = Memory(first_power_up=False, captures=self.memory.captures, released=self.memory.released,
                        purged=self.memory.purged)
        self.memory = memory
        for f in self._filters:
            f.reset()

    def power_up(self) -> None:
        """The PLC that runs this program rebooted: all tracking is lost, as at first power-up (the startup run, trays
        found on the belt run out unworked); the capture, release and purge counts are retained memory."""
        self.memory = Memory(captures=self.memory.captures, released=self.memory.released, purged=self.memory.purged)
        self.belt = BeltModel()
        for f in self._filters:
            f.reset()
        self._last_s = None

    def scan(self, now_s: float, inputs: PlantInputs, *, auto_on: bool, job_done: bool, stop: bool) -> ConveyorDecision:
        dt_s = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        self._last_s = now_s
        v_before = self.belt.v_mm_s
        self.belt.advance(dt_s, self.geo.accel_mm_s2)
        v_mean = (v_before + self.belt.v_mm_s) / 2
        s1_edge = self._filters[0].update(now_s, inputs.sensor1, self.belt.odo_mm, dt_s, v_mean)
        s2_edge = self._filters[1].update(now_s, inputs.sensor2, self.belt.odo_mm, dt_s, v_mean)
        m = self.memory
        m.capture = m.tray_released = False
        commanded = self.belt.cmd_run and self.belt.cmd_speed_mm_s > 0
        if not commanded or inputs.belt_moving:
            m.stall_since_s = None
        elif m.stall_since_s is None:
            m.stall_since_s = now_s
        ctx = ScanContext(
            now_s=now_s, dt_s=dt_s, inputs=inputs,
            s1_on=bool(self._filters[0].state), s2_on=bool(self._filters[1].state),
            s1_edge=s1_edge, s2_edge=s2_edge, belt=self.belt, geo=self.geo,
            auto_on=auto_on, job_done=job_done, stop=stop,
        )
        fired = []
        if m.alarm is None:
            for rule in EVENT_RULES:
                if rule.condition(m, ctx):
                    rule.action(m, ctx)
                    fired.append(rule.id)
        speed = 0.0
        for motion in MOTION_RULES:
            if motion.condition(m, ctx):
                speed = motion.command(m, ctx)
                fired.append(motion.id)
                break
        self.belt.cmd_run, self.belt.cmd_speed_mm_s = speed > 0, speed
        station = m.station
        return ConveyorDecision(
            belt_run=speed > 0,
            belt_speed_mm_s=speed,
            capture=m.capture,
            tray_at_station=station is not None and station.phase == "at_station",
            tray_released=m.tray_released,
            alarm=m.alarm,
            alarm_detail=m.alarm_detail,
            capture_no=m.captures,
            station_capture_no=station.capture_no if station else 0,
            station_phase=station.phase if station else "",
            trays_tracked=len(m.between),
            purged=m.purged,
            fired=tuple(fired),
        )
