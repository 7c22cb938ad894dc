"""The bench world: the plant the emulated PLC controls, with the truth the machine is scored against.

It implements core.plant_io.Plant: every scan the PLC hands over its outputs and gets the
inputs back (exchange). Nothing else passes; the controller never sees the truth. Inside: the
physical line (conveyor.line) carrying trays from a source (conveyor.source, or a scenario),
each tray's truth (conveyor.trays) in machine coordinates at the work station
(conveyor.placement), the supply table, the discard box and what fell where, the jaw that
decides by the pick physics what it grips (conveyor.jaw), and the camera's captures: when the
PLC triggers one (capture_seq), the tray under the camera is recorded with its truth at that
moment; the bench camera (conveyor.camera) renders it on request.

The lab interface (conveyor.lab_server) reads the truth and injects faults through the
methods here; they are thread-safe against the PLC's scan thread.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from conveyor.jaw import Held, Jaw
from conveyor.line import Line, LinePhysics
from conveyor.placement import BeltPlacement, Pose
from conveyor.scenario import Scenario, check_fault, line_spec, load_scenario
from conveyor.scoring import TrayScore, score_all, summarize
from conveyor.source import ScriptedTraySource, SeededTraySource, TrayPlan, TraySource
from conveyor.supply import SupplyTable
from conveyor.trays import WorldTray
from core.config import MachineConfig
from core.errors import UserError
from core.pick_model import PickPhysics
from core.plant_io import PlantInputs, PlantOutputs
from scene import CellTruth

EVENTS_KEPT = 500


@dataclass(frozen=True)
class Capture:
    """One triggered exposure of the camera station: the tray under it and its truth at that moment."""

    number: int  # the PLC's capture_seq
    t_s: float
    tray_id: int  # 0: nothing under the camera
    spec: Any
    truth: tuple[CellTruth, ...]
    material: str
    moisture_pct: float
    offset_tray_mm: tuple[float, float]  # tray centre from the view centre, in tray mm (x, y)
    skew_deg: float  # the tray's turn in the image

    def header(self) -> dict:
        return {"X-Capture-Seq": str(self.number), "X-Tray-Id": str(self.tray_id), "X-Capture-Time-S": f"{self.t_s:.3f}"}


class BenchWorld:
    """core.plant_io.Plant for the lab bench."""

    def __init__(self, config: MachineConfig, source: TraySource | Scenario | str | Path | None = None, *,
                 seed: int = 0, physics: PickPhysics | None = None) -> None:
        self.config = config
        self._lock = threading.RLock()
        scenario = _scenario_of(config, source)
        if scenario is not None and scenario.seed is not None:
            seed = scenario.seed
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.scenario = scenario
        self.spec = line_spec(config)
        bench = config.conveyor.bench
        self.line = Line(config.conveyor, LinePhysics.of(bench), seed=int(self.rng.integers(2**31)))
        self.physics = physics or PickPhysics(np.random.default_rng(int(self.rng.integers(2**31))))
        supply_spec = line_spec(config, scenario.supply.spec) if scenario and scenario.supply else self.spec
        replace_s = scenario.supply.replace_s if scenario and scenario.supply else bench.supply_replace_s
        self.supply = SupplyTable(config, supply_spec, np.random.default_rng(int(self.rng.integers(2**31))), replace_s=replace_s)
        self.jaw = Jaw(config, self.physics)
        self.t_s = 0.0
        self.trays: dict[int, WorldTray] = {}
        self.finished: list[WorldTray] = []
        self.discard: list[Held] = []
        self.floor: list[tuple[Held, str]] = []
        self.events: deque[tuple[float, str]] = deque(maxlen=EVENTS_KEPT)
        self.captures: deque[Capture] = deque(maxlen=config.conveyor.camera.keep_captures)
        self.capture_listeners: list[Callable[[Capture], None]] = []
        self.estop_pressed = False
        self._last_capture_seq = 0
        self._next_id = 1
        self._placements: dict[tuple, BeltPlacement] = {}
        self._faults: list[tuple[float, str, Any]] = []
        self._sources: list[TraySource] = []
        self._load(scenario, source)

    # --- sources and scenarios ------------------------------------------------------------
    def _load(self, scenario: Scenario | None, source: Any) -> None:
        if scenario is None:
            self._sources = [source if source is not None else
                             SeededTraySource(self.spec, np.random.default_rng(int(self.rng.integers(2**31))), self.config.conveyor.bench)]
            return
        feed, placed = scenario.plans(self.config, self.rng)
        self._sources = [ScriptedTraySource(feed)]
        if scenario.source.trays:
            self._sources.append(SeededTraySource(self.spec, np.random.default_rng(int(self.rng.integers(2**31))),
                                                  self.config.conveyor.bench, count=scenario.source.trays))
        for lead_mm, plan in placed:
            self._place(plan, lead_mm)
        self._faults = [(self.t_s + at_s, name, value) for at_s, name, value in scenario.faults]

    def load_scenario(self, scenario: Scenario | str | Path) -> None:
        """Replace the tray source and fault schedule from now on (trays already fed stay where they are)."""
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario, bench=self.config.conveyor.bench)
        with self._lock:
            self.scenario = scenario
            self._load(scenario, None)

    def feed(self, plans: Sequence[TrayPlan]) -> None:
        """Queue these trays next (ahead of the source)."""
        with self._lock:
            self._sources.insert(0, ScriptedTraySource(plans))

    @property
    def source_exhausted(self) -> bool:
        return all(s.exhausted for s in self._sources)

    # --- the plant ------------------------------------------------------------------------
    def exchange(self, outputs: PlantOutputs, dt_s: float) -> PlantInputs:
        with self._lock:
            self.t_s += dt_s
            self._apply_due_faults()
            if outputs.belt_run:
                self._top_up_infeed()
            moving_before = self.line.belt_moving
            s1, s2 = self.line.step(outputs.belt_run, outputs.belt_speed_mm_s, dt_s)
            self._collect_outfeed()
            self.supply.step(self.t_s)
            self.jaw.step(self, outputs)
            self._watch_collisions(outputs, moving_before or self.line.belt_moving)
            while self._last_capture_seq < outputs.capture_seq:
                self._last_capture_seq += 1
                self._capture(self._last_capture_seq)
            return PlantInputs(
                sensor1=s1,
                sensor2=s2,
                estop_pressed=self.estop_pressed,
                jaw_gripping=self.jaw.gripping,
                supply_present=self.supply.present,
                belt_moving=self.line.belt_moving,
            )

    def _top_up_infeed(self) -> None:
        if self.line.queue:
            return
        for source in self._sources:
            plan = source.next_tray(self.t_s)
            if plan is not None:
                tray = self._new_tray(plan)
                tray.body = self.line.enqueue(tray.tray_id, tray.placement.length_mm, tray, width_mm=self._width(tray))
                return
            if not source.exhausted:
                return  # this source's next tray is not due yet: keep the order

    def _new_tray(self, plan: TrayPlan) -> WorldTray:
        tray = WorldTray(self._next_id, plan, self._placement(plan.spec))
        self._next_id += 1
        self.trays[tray.tray_id] = tray
        return tray

    def _place(self, plan: TrayPlan, lead_mm: float) -> None:
        tray = self._new_tray(plan)
        body = self.line.enqueue(tray.tray_id, tray.placement.length_mm, tray, width_mm=self._width(tray))
        self.line.queue.remove(body)
        try:
            self.line.place(body, lead_mm)
        except ValueError as exc:
            raise UserError(f"on_belt tray at {lead_mm:g} mm: {exc}") from None
        tray.body, tray.location = body, "belt"

    def _placement(self, spec) -> BeltPlacement:
        key = (spec.rows, spec.cols, spec.outer_x_mm, spec.outer_y_mm)
        if key not in self._placements:
            self._placements[key] = BeltPlacement.of(self.config, spec)
        return self._placements[key]

    @staticmethod
    def _width(tray: WorldTray) -> float:
        xs = tray.placement.nominal.outer_corners()[:, 0]
        return float(xs.max() - xs.min())

    def _collect_outfeed(self) -> None:
        for body in self.line.trays:
            if body.payload.location == "queued":
                body.payload.location = "belt"
        while self.line.left:
            body = self.line.left.pop(0)
            tray: WorldTray = body.payload
            tray.location, tray.left_at_s = "left", self.t_s
            self.finished.append(tray)
            self.event(f"tray {tray.tray_id} left at the outfeed")

    def _watch_collisions(self, out: PlantOutputs, belt_moving: bool) -> None:
        if belt_moving and out.z_mm > self.config.work_station.z_top_mm + 1.0:
            if self.work_tray_at((out.x_mm, out.y_mm)) is not None:
                self.event(f"collision: jaw tip {out.z_mm - self.config.work_station.z_top_mm:.1f} mm into a moving tray")

    # --- what the jaw reaches (conveyor.jaw.Surroundings) ---------------------------------
    def work_tray_at(self, xy: tuple[float, float]) -> tuple[WorldTray, Pose] | None:
        for body in self.line.trays:
            tray: WorldTray = body.payload
            pose = tray.pose()
            if pose.contains(xy):
                return tray, pose
        return None

    def over_discard_box(self, xy: tuple[float, float]) -> bool:
        d = self.config.discard
        return abs(xy[0] - d.x_mm) <= d.size_x_mm / 2 and abs(xy[1] - d.y_mm) <= d.size_y_mm / 2

    def into_discard_box(self, held: Held) -> None:
        self.discard.append(held)

    def onto_floor(self, held: Held, why: str) -> None:
        self.floor.append((held, why))
        self.event(f"{held.kind} from {held.source} {why}")

    def event(self, text: str) -> None:
        self.events.append((round(self.t_s, 3), text))

    # --- the camera station ---------------------------------------------------------------
    def _capture(self, number: int) -> None:
        cam_mm = self.config.conveyor.camera_mm
        best = None
        for body in self.line.trays:
            centre = body.lead_mm - body.length_mm / 2
            if abs(centre - cam_mm) < body.length_mm and (best is None or abs(centre - cam_mm) < abs(best[1] - cam_mm)):
                best = (body, centre)
        if best is None:
            capture = Capture(number, self.t_s, 0, self.spec, (), self.config.conveyor.bench.material, 0.0, (0.0, 0.0), 0.0)
            self.event(f"capture {number}: no tray under the camera")
        else:
            body, centre = best
            tray: WorldTray = body.payload
            tray.captures.append(number)
            capture = self._view(number, body, centre - cam_mm)
        self.captures.append(capture)
        for listener in list(self.capture_listeners):
            listener(capture)

    def station_view(self, capture_no: int = 0) -> Capture | None:
        """The work-station camera's view now: the tray of capture `capture_no` (0: the tray nearest the work
        position) where it stands, with its truth as it is now (after the job: for the host's re-image)."""
        with self._lock:
            stop = self.config.conveyor.work_stop_mm
            candidates = [b for b in self.line.trays if not capture_no or capture_no in b.payload.captures]
            if not candidates:
                return None
            body = min(candidates, key=lambda b: abs(b.lead_mm - b.payload.placement.stop_lead_mm))
            tray: WorldTray = body.payload
            placement = tray.placement
            if abs(body.lead_mm - placement.grid_lead_mm - stop) > body.length_mm:
                return None  # that tray is not under the work-station camera
            return self._view(capture_no or (tray.captures[-1] if tray.captures else 0), body,
                              body.lead_mm - placement.stop_lead_mm)

    def _view(self, number: int, body, along_mm: float) -> Capture:
        """A camera's record of a tray `along_mm` off the view centre along the belt, as it is now."""
        tray: WorldTray = body.payload
        placement = tray.placement
        across = np.linalg.solve(placement.nominal.matrix, np.array([1.0, 0.0]))
        offset = placement.belt_direction_in_tray() * along_mm + across / np.linalg.norm(across) * body.lateral_mm
        return Capture(number, self.t_s, tray.tray_id, tray.spec, tuple(tray.cells), tray.plan.material,
                       tray.plan.moisture_pct, (float(offset[0]), float(offset[1])), placement.sign * body.skew_deg)

    def capture(self, number: int | None = None) -> Capture | None:
        with self._lock:
            if not self.captures:
                return None
            if number is None:
                return self.captures[-1]
            return next((c for c in self.captures if c.number == number), None)

    # --- lab interface --------------------------------------------------------------------
    def set_fault(self, name: str, value: Any) -> None:
        value = check_fault(name, value)
        with self._lock:
            self._set_fault(name, value)

    def _set_fault(self, name: str, value: Any) -> None:
        if name in ("sensor1", "sensor2"):
            self.line.sensors[int(name[-1]) - 1].fault = value
        elif name == "jam_at_mm":
            self.line.jam_at_mm = value
        elif name == "motor_blocked":
            self.line.motor_blocked = value
        elif name == "estop":
            self.estop_pressed = value
        elif name == "supply_present":
            self.supply.removed_by_fault = not value
        self.event(f"fault {name} = {value!r}")

    def faults(self) -> dict:
        with self._lock:
            return {
                "sensor1": self.line.sensors[0].fault,
                "sensor2": self.line.sensors[1].fault,
                "jam_at_mm": self.line.jam_at_mm,
                "motor_blocked": self.line.motor_blocked,
                "estop": self.estop_pressed,
                "supply_present": not self.supply.removed_by_fault,
                "scheduled": [{"at_s": round(t, 3), "name": n, "value": v} for t, n, v in self._faults],
            }

    def _apply_due_faults(self) -> None:
        while self._faults and self._faults[0][0] <= self.t_s + 1e-9:
            _, name, value = self._faults.pop(0)
            self._set_fault(name, value)

    def replace_supply(self) -> dict:
        with self._lock:
            self.supply.replace()
            self.event(f"supply tray {self.supply.serial} put in place")
            return self.supply.summary()

    def remove_tray(self, tray_id: int) -> None:
        """The operator lifts a tray off the belt (clearing a jam)."""
        with self._lock:
            tray = self.trays.get(tray_id)
            if tray is None or tray.location != "belt":
                raise UserError(f"tray {tray_id} is not on the belt")
            self.line.remove(tray_id)
            tray.location = "removed"
            self.event(f"tray {tray_id} lifted off the belt")

    def tray_summaries(self) -> list[dict]:
        with self._lock:
            return [t.summary() for t in self.trays.values()]

    def truth(self, tray_id: int) -> dict:
        with self._lock:
            tray = self.trays.get(tray_id)
            if tray is None:
                raise UserError(f"no tray {tray_id} (trays 1..{self._next_id - 1})")
            return tray.truth_dict()

    def scores(self, predictions: Mapping[int, Sequence[str]] | None = None) -> list[TrayScore]:
        """The trays that have left at the outfeed, scored against their intake truth."""
        with self._lock:
            return score_all(self.finished, self.config.cull.classes, predictions)

    def score_summary(self, predictions: Mapping[int, Sequence[str]] | None = None) -> dict:
        scores = self.scores(predictions)
        return {"summary": summarize(scores), "trays": [s.to_dict() for s in scores]}

    def state(self) -> dict:
        with self._lock:
            line = self.line
            return {
                "t_s": round(self.t_s, 3),
                "belt": {"speed_mm_s": round(line.v_mm_s, 3), "moving": line.belt_moving, "odometer_mm": round(line.odo_mm, 3),
                         "sensors": list(line.readings)},
                "on_belt": [t.payload.summary() for t in line.trays],
                "queued": [t.payload.summary() for t in line.queue],
                "finished": [t.tray_id for t in self.finished],
                "supply": self.supply.summary(),
                "jaw": {"closed": self.jaw.closed, "holding": self.jaw.held.kind if self.jaw.held else None,
                        "grips": self.jaw.grips, "culls": self.jaw.culls, "cull_failures": self.jaw.cull_failures,
                        "seedlings_taken": self.jaw.seedlings_taken},
                "discard_box": len(self.discard),
                "fell": len(self.floor),
                "captures": [c.number for c in self.captures],
                "faults": self.faults(),
                "source_exhausted": self.source_exhausted,
                "scenario": self.scenario.name if self.scenario else None,
                "events": [{"t_s": t, "text": text} for t, text in list(self.events)[-50:]],
            }


def _scenario_of(config: MachineConfig, source: Any) -> Scenario | None:
    if isinstance(source, Scenario):
        return source
    if isinstance(source, (str, Path)):
        return load_scenario(source, bench=config.conveyor.bench)
    if source is None and config.conveyor.bench.scenario:
        return load_scenario(config.conveyor.bench.scenario, bench=config.conveyor.bench)
    return None
