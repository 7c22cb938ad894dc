"""What the conveyor controller remembers between scans: filtered inputs, the reckoned belt, tracked trays.

The controller sees only two beams and the belt-moving feedback, so it keeps a picture of
where each tray should be: a tray enters the picture at sensor 1 (where it is imaged), its
leading edge is reckoned forward from the belt's commanded motion, re-anchored precisely at
sensor 2, and stopped by that reckoning. Every rule in conveyor/rules.py reads and updates
this memory; nothing here decides anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from conveyor.belt import ramp_step, stopping_distance_mm
from core.config import ConveyorConfig
from core.plant_io import PlantInputs

# Decelerating on the reckoned profile at 80 % of the drive's ramp leaves the drive headroom to follow it.
PROFILE_DECEL_SHARE = 0.8
# The slowest speed of the final approach: below it the stop is commanded outright.
FLOOR_SPEED_MM_S = 5.0


@dataclass(frozen=True)
class Edge:
    """A filtered sensor edge and how far the belt has run since the raw beam changed (estimated)."""

    rising: bool
    travel_since_raw_mm: float


class InputFilter:
    """The PLC's input filter for one beam.

    A change counts once the raw input has held it for debounce_s, and, so that the flicker
    of a diffuse beam on a moulded edge cannot count as a second tray edge, only once the belt
    has also run EDGE_SPACING_MM since the last counted edge, or the new level has held for
    HOLD_S (a sensor that changes under a standing tray is still seen)."""

    EDGE_SPACING_MM = 3.0
    HOLD_S = 0.2

    def __init__(self, debounce_s: float) -> None:
        self.debounce_s = debounce_s
        self.state: bool | None = None  # None until the first scan after power-up
        self._raw = False
        self._raw_since_s = 0.0
        self._raw_change_odo_mm = 0.0
        self._edge_odo_mm = 0.0

    def reset(self) -> None:
        self.state = None

    def update(self, now_s: float, raw: bool, odo_mm: float, dt_s: float, v_mm_s: float) -> Edge | None:
        if self.state is None:
            self.state = self._raw = raw
            self._raw_since_s = now_s
            self._raw_change_odo_mm = self._edge_odo_mm = odo_mm
            return None
        if raw != self._raw:
            self._raw = raw
            self._raw_since_s = now_s
            # The beam changed at an unknown moment within the last scan: take its middle.
            self._raw_change_odo_mm = odo_mm - v_mm_s * dt_s / 2
        if raw == self.state:
            return None
        held_s = now_s - self._raw_since_s + 1e-9
        spaced = odo_mm - self._edge_odo_mm >= self.EDGE_SPACING_MM
        if held_s >= self.debounce_s and (spaced or held_s >= self.HOLD_S):
            self.state = raw
            self._edge_odo_mm = odo_mm
            return Edge(raw, odo_mm - self._raw_change_odo_mm)
        return None


@dataclass
class Track:
    """One tray as the controller believes it: the leading edge's belt position, reckoned."""

    capture_no: int  # 0: never imaged (found at power-up, or missed by sensor 1)
    anchor_lead_mm: float
    anchor_odo_mm: float
    s1_cleared: bool = False
    phase: str = "between"  # between | stopping | at_station | releasing | purging
    suspect: bool = False  # reached sensor 2 although no tray was expected there

    def lead_mm(self, odo_mm: float) -> float:
        return self.anchor_lead_mm + (odo_mm - self.anchor_odo_mm)

    def anchor(self, lead_mm: float, odo_mm: float) -> None:
        self.anchor_lead_mm, self.anchor_odo_mm = lead_mm, odo_mm


@dataclass(frozen=True)
class Geometry:
    """Belt positions the rules compare against, from the configuration and the line's tray size."""

    s1_mm: float
    s2_mm: float
    tray_length_mm: float
    target_lead_mm: float  # where the tray's leading outer edge stops: grid edge at work_stop_mm
    margin_mm: float
    arrival_tolerance_mm: float  # how early a tracked tray may meet sensor 2 (reckoning error)
    power_up_window_mm: float  # belt travel after power-up in which an unknown tray at sensor 2 is expected
    speed_mm_s: float
    creep_speed_mm_s: float
    creep_before_mm: float
    accel_mm_s2: float
    stall_timeout_s: float
    startup_run_s: float

    @classmethod
    def of(cls, cfg: ConveyorConfig, tray_length_mm: float, grid_lead_mm: float, speed_mm_s: float) -> Geometry:
        leg = cfg.sensor2_mm - cfg.sensor1_mm
        return cls(
            s1_mm=cfg.sensor1_mm,
            s2_mm=cfg.sensor2_mm,
            tray_length_mm=tray_length_mm,
            target_lead_mm=cfg.work_stop_mm + grid_lead_mm,
            margin_mm=cfg.jam_margin_mm,
            arrival_tolerance_mm=20.0 + 0.02 * leg,
            power_up_window_mm=leg + cfg.jam_margin_mm,
            speed_mm_s=speed_mm_s,
            creep_speed_mm_s=min(cfg.creep_speed_mm_s, speed_mm_s),
            creep_before_mm=cfg.creep_before_mm,
            accel_mm_s2=cfg.accel_mm_s2,
            stall_timeout_s=cfg.stall_timeout_s,
            startup_run_s=cfg.startup_run_s,
        )

    @property
    def approach_speed_mm_s(self) -> float:
        return self.creep_speed_mm_s or self.speed_mm_s

    @property
    def creep_from_mm(self) -> float:
        """Lead position of the next tray at which to slow, so it is at creep speed creep_before_mm ahead of sensor 2."""
        slow_down = (self.speed_mm_s**2 - self.creep_speed_mm_s**2) / (2 * self.accel_mm_s2)
        return self.s2_mm - self.creep_before_mm - slow_down

    @property
    def sensor1_check_possible(self) -> bool:
        """A tray shorter than the sensor spacing cannot block both beams: sensor 1 on at arrival is then a fault."""
        return self.tray_length_mm < self.s2_mm - self.s1_mm - self.arrival_tolerance_mm


@dataclass
class BeltModel:
    """The belt as the PLC reckons it from its own commands and the drive's ramp."""

    v_mm_s: float = 0.0
    odo_mm: float = 0.0
    cmd_run: bool = False
    cmd_speed_mm_s: float = 0.0

    def advance(self, dt_s: float, accel_mm_s2: float) -> None:
        target = self.cmd_speed_mm_s if self.cmd_run else 0.0
        self.v_mm_s, distance = ramp_step(self.v_mm_s, target, accel_mm_s2, dt_s)
        self.odo_mm += distance


@dataclass
class Memory:
    """Everything the controller carries from one scan to the next."""

    first_power_up: bool = True
    synced: bool = False  # False at power-up and after an alarm reset: the next scan re-syncs
    alarm: str | None = None
    alarm_detail: str = ""
    startup_until_s: float = -1.0
    window_end_odo_mm: float = 0.0
    between: list[Track] = field(default_factory=list)  # seen by sensor 1, not yet at sensor 2 (head first)
    station: Track | None = None  # the tray at sensor 2
    job_done_armed: bool = False
    stop_commanded: bool = False
    stall_since_s: float | None = None
    captures: int = 0
    released: int = 0
    purged: int = 0
    # pulses of this scan
    capture: bool = False
    tray_released: bool = False

    def raise_alarm(self, name: str, detail: str) -> None:
        if self.alarm is None:
            self.alarm, self.alarm_detail = name, detail

    @property
    def head(self) -> Track | None:
        return self.between[0] if self.between else None


@dataclass(frozen=True)
class ScanContext:
    """One scan's view: time, filtered edges, the reckoned belt and the PLC's requests."""

    now_s: float
    dt_s: float
    inputs: PlantInputs
    s1_on: bool
    s2_on: bool
    s1_edge: Edge | None
    s2_edge: Edge | None
    belt: BeltModel
    geo: Geometry
    auto_on: bool
    job_done: bool
    stop: bool

    @property
    def odo_mm(self) -> float:
        return self.belt.odo_mm

    def rose(self, sensor: int) -> bool:
        edge = self.s1_edge if sensor == 1 else self.s2_edge
        return edge is not None and edge.rising

    def fell(self, sensor: int) -> bool:
        edge = self.s1_edge if sensor == 1 else self.s2_edge
        return edge is not None and not edge.rising

    def edge_lead_mm(self, sensor: int) -> float:
        """Where the leading edge of the tray that just blocked `sensor` is now."""
        edge = self.s1_edge if sensor == 1 else self.s2_edge
        beam = self.geo.s1_mm if sensor == 1 else self.geo.s2_mm
        return beam + (edge.travel_since_raw_mm if edge else 0.0)

    def remaining_mm(self, track: Track) -> float:
        return self.geo.target_lead_mm - track.lead_mm(self.odo_mm)

    def must_stop_now(self, track: Track) -> bool:
        """Stopping now lands nearer the stop position than running one more scan would."""
        v = self.belt.v_mm_s
        return self.remaining_mm(track) <= stopping_distance_mm(v, self.geo.accel_mm_s2) + v * self.dt_s / 2 + 0.01
