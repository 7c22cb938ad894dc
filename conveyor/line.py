"""The physical conveyor: a belt with a ramping drive, trays riding it as bodies, two diffuse laser sensors.

This is the truth the controller never sees. Positions are mm along the belt from the infeed
end; a tray's `lead_mm` is its leading outer edge on the belt's centre line. What makes a real
stop imperfect is modelled here and nowhere else: the drive's small speed error against its
nominal setting, a tray's small skew and lateral play between the guide rails, and the way a
diffuse laser (BF-M12JG-30 in the paper) meets a moulded tray edge: it switches a little behind
the edge, not exactly at the same point every time, and may chatter over a fraction of a
millimetre before it settles (hence the PLC's input filter).

Trays move with the belt unless something holds them (a jam at a belt position): a held tray
stays put while the belt slides under it, and the trays behind it close up against it, so two
trays never overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from conveyor.belt import ramp_step
from core.config import BenchWorldConfig, ConveyorConfig

SENSOR_FAULTS = ("", "stuck_on", "dead")


@dataclass(frozen=True)
class LinePhysics:
    """How the real line departs from its nominal settings (drawn once per world, or per tray)."""

    speed_error_pct: float = 0.3  # drive speed against its setting, drawn uniformly within +-
    # Where a diffuse beam switches against the tray's physical edge: a systematic part (the integrator
    # takes it out when commissioning work_stop_mm, so 0 by default) and a repeatability scatter.
    edge_offset_mm: float = 0.0
    edge_jitter_mm: float = 0.15  # standard deviation, per tray and sensor
    chatter_mm: float = 0.3  # width around the switching point where the output flickers
    rail_clearance_mm: float = 1.0  # lateral play between the guide rails: bounds a tray's offset and skew

    @classmethod
    def of(cls, bench: BenchWorldConfig) -> LinePhysics:
        return cls(speed_error_pct=bench.speed_error_pct, edge_jitter_mm=bench.edge_jitter_mm, chatter_mm=bench.chatter_mm,
                   rail_clearance_mm=bench.rail_clearance_mm)


@dataclass
class TrayBody:
    """One tray on the belt."""

    tray_id: int
    length_mm: float  # along the belt
    lead_mm: float  # leading outer edge, on the belt's centre line
    width_mm: float = 540.0  # across the belt
    lateral_mm: float = 0.0  # offset across the belt (towards the sensors' side positive)
    skew_deg: float = 0.0  # positive: the sensors' side leads
    edge_offsets_mm: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.0, 0.0))  # per sensor: (leading, trailing)
    payload: Any = None  # what the world carries with the tray (its truth)
    held: bool = False  # stopped by a jam: the belt slides under it

    @property
    def trail_mm(self) -> float:
        return self.lead_mm - self.length_mm

    @property
    def side_lead_mm(self) -> float:
        """The leading edge where the sensors look (the belt's side): skew moves it against the centre line."""
        return self.lead_mm + self.width_mm / 2 * math.sin(math.radians(self.skew_deg))


@dataclass
class Sensor:
    beam_mm: float
    fault: str = ""

    def read(self, trays: list[TrayBody], index: int, chatter_mm: float, rng: np.random.Generator) -> bool:
        if self.fault == "stuck_on":
            return True
        if self.fault == "dead":
            return False
        for tray in trays:
            side_lead = tray.side_lead_mm
            on_at, off_at = tray.edge_offsets_mm[index]
            front = side_lead - on_at  # blocked once the leading edge has run on_at past the beam
            back = side_lead - tray.length_mm - off_at  # clear once the trailing edge has run off_at past it
            inside_mm = min(front - self.beam_mm, self.beam_mm - back)  # < 0: outside this tray
            if inside_mm >= chatter_mm / 2:
                return True
            if inside_mm > -chatter_mm / 2 and rng.random() < 0.5:
                return True
        return False


@dataclass
class Line:
    """Belt, trays on it, the infeed queue and the outfeed, and the two sensors."""

    cfg: ConveyorConfig
    physics: LinePhysics = field(default_factory=LinePhysics)
    seed: int = 0

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.speed_factor = 1.0 + self.rng.uniform(-1, 1) * self.physics.speed_error_pct / 100
        self.v_mm_s = 0.0
        self.odo_mm = 0.0
        self.motor_blocked = False
        self.jam_at_mm: float | None = None  # an obstruction no leading edge can pass
        self.trays: list[TrayBody] = []  # on the belt, front (largest lead) first
        self.queue: list[TrayBody] = []  # waiting at the infeed, next first
        self.left: list[TrayBody] = []  # passed the outfeed, in order
        self.removed: list[TrayBody] = []  # lifted off by hand
        self.sensors = (Sensor(self.cfg.sensor1_mm), Sensor(self.cfg.sensor2_mm))
        self.readings = (False, False)

    # --- feeding ------------------------------------------------------------------------
    def enqueue(self, tray_id: int, length_mm: float, payload: Any = None, width_mm: float = 540.0) -> TrayBody:
        """Put a tray in the infeed queue; it goes on the belt once there is room (min_gap_mm behind the last)."""
        clearance = self.physics.rail_clearance_mm
        max_skew = math.degrees(math.asin(min(1.0, clearance / max(length_mm, 1.0)))) / 2
        body = TrayBody(
            tray_id=tray_id,
            length_mm=length_mm,
            lead_mm=length_mm,
            width_mm=width_mm,
            lateral_mm=float(self.rng.uniform(-clearance / 2, clearance / 2)),
            skew_deg=float(self.rng.uniform(-max_skew, max_skew)),
            edge_offsets_mm=tuple(
                tuple(float(self.rng.normal(self.physics.edge_offset_mm, self.physics.edge_jitter_mm)) for _ in range(2))
                for _ in range(2)
            ),
            payload=payload,
        )
        self.queue.append(body)
        return body

    def place(self, body: TrayBody, lead_mm: float) -> None:
        """Put a tray straight onto the belt (a tray left there at power-up); refused where it would overlap another."""
        body.lead_mm = lead_mm
        for other in self.trays:
            if body.trail_mm < other.lead_mm and other.trail_mm < body.lead_mm:
                raise ValueError(f"tray {body.tray_id} at {lead_mm:g} mm would overlap tray {other.tray_id}")
        self.trays.append(body)
        self.trays.sort(key=lambda t: -t.lead_mm)

    def remove(self, tray_id: int) -> TrayBody:
        """An operator lifts a tray off the belt (clearing a jam)."""
        for tray in self.trays:
            if tray.tray_id == tray_id:
                self.trays.remove(tray)
                self.removed.append(tray)
                return tray
        raise KeyError(tray_id)

    def _feed(self) -> None:
        while self.queue:
            body = self.queue[0]
            last_trail = self.trays[-1].trail_mm if self.trays else math.inf
            if last_trail - body.length_mm < self.cfg.min_gap_mm:
                return
            self.queue.pop(0)
            body.lead_mm = body.length_mm
            self.trays.append(body)

    # --- motion -------------------------------------------------------------------------
    def step(self, belt_run: bool, belt_speed_mm_s: float, dt_s: float) -> tuple[bool, bool]:
        """Run the belt for dt_s under the drive command; return the raw sensor outputs at its end."""
        target = max(0.0, belt_speed_mm_s) * self.speed_factor if belt_run and not self.motor_blocked else 0.0
        if self.motor_blocked:
            self.v_mm_s = 0.0
            distance = 0.0
        else:
            self.v_mm_s, distance = ramp_step(self.v_mm_s, target, self.cfg.accel_mm_s2, dt_s)
        self.odo_mm += distance
        self._move_trays(distance)
        self._feed()
        self.readings = tuple(
            sensor.read(self.trays, i, self.physics.chatter_mm, self.rng) for i, sensor in enumerate(self.sensors)
        )
        return self.readings

    def _move_trays(self, distance_mm: float) -> None:
        limit = math.inf
        for tray in self.trays:  # front first: each may close up against the one ahead, never pass it
            new_lead = tray.lead_mm + distance_mm
            if self.jam_at_mm is not None and tray.lead_mm <= self.jam_at_mm:
                new_lead = min(new_lead, self.jam_at_mm)
            new_lead = min(new_lead, limit)
            tray.held = new_lead < tray.lead_mm + distance_mm - 1e-9
            tray.lead_mm = max(tray.lead_mm, new_lead)
            limit = tray.trail_mm
        while self.trays and self.trays[0].trail_mm >= self.cfg.length_mm:
            self.left.append(self.trays.pop(0))

    @property
    def belt_moving(self) -> bool:
        return self.v_mm_s > 1.0

    # --- truth for the world and the tests ----------------------------------------------
    def tray_at(self, belt_mm: float, tolerance_mm: float = 0.0) -> TrayBody | None:
        for tray in self.trays:
            if tray.trail_mm - tolerance_mm <= belt_mm <= tray.lead_mm + tolerance_mm:
                return tray
        return None

    def grid_lead_error_mm(self, tray: TrayBody, grid_lead_mm: float) -> float:
        """How far the tray's leading grid edge (centre line) stands from the work position."""
        return tray.lead_mm - grid_lead_mm - self.cfg.work_stop_mm
