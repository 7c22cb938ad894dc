"""The virtual machine: the product's PlcRuntime on a scripted plant and conveyor, driven like a host would.

As OctoPrint's virtual printer, it lets tests and benchmarks run the real controller without
a bench world or a bus: the plant keeps the truth of one work tray and one supply tray and
decides what the jaw grips with core.pick_model.PickPhysics, exactly as the bench world is
asked to; the controller sees none of it, only PlantInputs. The scripted conveyor stands for
conveyor.controller where the gantry is the subject: a tray arrives after a few seconds of
belt and leaves when released. `VirtualPlc` drives one runtime by direct calls,
`run_trays` scores trays of one size against the plant's truth, `WorldHost` drives the runtime
over the real bench world and conveyor controller with a perfect classifier.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from core.config import PAPER_PROFILE_TOML, MachineConfig, load_config
from core.contract.vocabulary import Command, State
from core.pick_model import PickPhysics
from core.plant_io import PlantInputs, PlantOutputs
from core.tray import TraySpec
from plc_emulator.runtime import PlcRuntime


class VirtualMachineError(AssertionError):
    """The virtual machine did not get where it was driven (the message says where it is instead)."""


def _expect(ok: object, what: object) -> None:
    if not ok:
        raise VirtualMachineError(what)


@dataclass
class Decision:
    belt_run: bool = False
    belt_speed_mm_s: float = 0.0
    capture: bool = False
    tray_at_station: bool = False
    tray_released: bool = False
    alarm: str | None = None
    station_capture_no: int = 0


class ScriptedConveyor:
    """Trays arrive after `arrive_s` of running belt and leave after `leave_s`; no sensors needed."""

    def __init__(self, trays: int = 1_000_000, arrive_s: float = 3.0, leave_s: float = 2.0, speed_mm_s: float = 150.0) -> None:
        self.trays = trays
        self.arrive_s = arrive_s
        self.leave_s = leave_s
        self.speed = speed_mm_s
        self.phase = "empty"  # empty -> arriving -> at_station -> leaving -> empty
        self.run_s = 0.0
        self.last_s: float | None = None
        self.alarm: str | None = None
        self.released = 0
        self.captures = 0  # numbered as the PLC counts its captures: the tray at the station keeps its number

    def scan(self, now_s, inputs, *, auto_on, job_done, stop) -> Decision:
        dt = 0.0 if self.last_s is None else now_s - self.last_s
        self.last_s = now_s
        d = Decision(alarm=self.alarm)
        if self.alarm:
            return d
        running = auto_on and not stop
        if self.phase == "empty" and running and self.trays > 0:
            self.trays -= 1
            self.captures += 1
            self.phase, self.run_s, d.capture = "arriving", 0.0, True
        if self.phase == "arriving" and running:
            self.run_s += dt
            d.belt_run = True
            if self.run_s >= self.arrive_s:
                self.phase = "at_station"
                d.belt_run = False
        if self.phase == "at_station":
            d.tray_at_station = True
            d.station_capture_no = self.captures
            if job_done and running:
                self.phase, self.run_s = "leaving", 0.0
        if self.phase == "leaving" and running:
            self.run_s += dt
            d.belt_run = True
            d.tray_at_station = False
            if self.run_s >= self.leave_s:
                self.phase = "empty"
                d.tray_released = True
                self.released += 1
        d.belt_speed_mm_s = self.speed if d.belt_run else 0.0
        return d

    def reset_alarm(self) -> None:
        self.alarm = None


# work-tray cell truth
BAD, GOOD, EMPTY, REPLANTED, FALLEN = "bad", "good", "empty", "replanted", "fallen"


@dataclass
class Tally:
    discarded: int = 0
    debris: int = 0  # plugs or seedlings dropped outside the box / outside a cell
    breakage_pct: list = field(default_factory=list)


class ScriptedPlant:
    """The truth of a work tray and a supply tray, and the jaw's physics, seen through PlantInputs only."""

    def __init__(self, config: MachineConfig, spec: TraySpec, bad_cells=(), *, physics: PickPhysics | None = None,
                 moisture_pct: float = 61.0, supply_spec: TraySpec | None = None) -> None:
        self.config = config
        self.physics = physics or PickPhysics(0)
        self.moisture = moisture_pct
        self.estop_pressed = False
        self.supply_present = True
        self.tally = Tally()
        self.t_s = 0.0
        self.outputs = PlantOutputs()
        self._holding: tuple | None = None  # ("plug", cell) | ("seedling", outcome, (x, y))
        self._slipping = False
        self._jaw_was_closed = False
        self.load_tray(spec, bad_cells)
        self.load_supply(supply_spec or spec)

    def load_tray(self, spec: TraySpec, bad_cells=()) -> None:
        self.spec = spec
        bad = set(bad_cells)
        self.work = [BAD if i in bad else GOOD for i in range(spec.cell_count)]
        self.work_frame = self.config.work_station.frame(spec, self.config.tray)

    def load_supply(self, spec: TraySpec, empty_cells=()) -> None:
        self.supply_spec = spec
        self.supply = [i not in set(empty_cells) for i in range(spec.cell_count)]
        self.supply_frame = self.config.supply.frame(spec, self.config.tray)

    # ---- the terminal block -------------------------------------------------------------------
    def exchange(self, outputs: PlantOutputs, dt_s: float) -> PlantInputs:
        self.t_s += dt_s
        self.outputs = outputs
        closed = outputs.jaw_closed
        if closed and not self._jaw_was_closed:
            self._close(outputs)
        elif not closed and self._jaw_was_closed:
            self._open(outputs)
        self._jaw_was_closed = closed
        self._carry(outputs)
        gripping = closed and (self._holding is not None or self._slipping)
        return PlantInputs(sensor1=False, sensor2=False, estop_pressed=self.estop_pressed, jaw_gripping=gripping,
                           supply_present=self.supply_present, belt_moving=outputs.belt_run)

    def _cell_under(self, frame, spec, x, y):
        pitch = min(spec.pitch_x_mm, spec.pitch_y_mm)
        best, best_d = None, 0.3 * pitch
        for cell in spec.cells():
            cx, cy = frame.machine_xy(cell.row, cell.col)
            d = math.hypot(cx - x, cy - y)
            if d <= best_d:
                best, best_d = cell.index, d
        return best

    def _at_depth(self, z_mm: float, station) -> bool:
        return z_mm >= station.z_top_mm + 5.0

    def _params(self, o: PlantOutputs):
        return (o.carry_speed_x_mm_s, o.carry_speed_z_mm_s, o.picking_depth_mm, self.moisture)

    def _close(self, o: PlantOutputs) -> None:
        cell = self._cell_under(self.work_frame, self.spec, o.x_mm, o.y_mm)
        if cell is not None:
            if self._at_depth(o.z_mm, self.config.work_station) and self.work[cell] != EMPTY:
                if self.physics.cull_succeeds(self.spec, *self._params(o)):
                    self._holding = ("plug", cell, self.work[cell])
                    self.work[cell] = EMPTY
                else:
                    self._slipping = True
            return
        cell = self._cell_under(self.supply_frame, self.supply_spec, o.x_mm, o.y_mm)
        if cell is not None and self._at_depth(o.z_mm, self.config.supply) and self.supply[cell]:
            self.supply[cell] = False
            outcome = self.physics.replant_outcome(self.supply_spec, *self._params(o))
            self._holding = ("seedling", outcome, (o.x_mm, o.y_mm))

    def _carry(self, o: PlantOutputs) -> None:
        if self._slipping and o.z_mm < self.config.work_station.z_top_mm:
            self._slipping = False  # the plug stayed in its cell; the jaw came up empty
        h = self._holding
        if h is not None and h[0] == "seedling" and h[1] == "dropped":
            if math.hypot(o.x_mm - h[2][0], o.y_mm - h[2][1]) > 20.0:
                self._holding = None
                self.tally.debris += 1

    def _open(self, o: PlantOutputs) -> None:
        self._slipping = False
        h, self._holding = self._holding, None
        if h is None:
            return
        if h[0] == "plug":
            d = self.config.discard
            inside = abs(o.x_mm - d.x_mm) <= d.size_x_mm / 2 and abs(o.y_mm - d.y_mm) <= d.size_y_mm / 2
            if inside:
                self.tally.discarded += 1
            else:
                self.tally.debris += 1
            return
        cell = self._cell_under(self.work_frame, self.spec, o.x_mm, o.y_mm)
        if cell is not None and self._at_depth(o.z_mm, self.config.work_station) and self.work[cell] == EMPTY:
            self.work[cell] = REPLANTED if h[1] == "ok" else FALLEN
            self.tally.breakage_pct.append(self.physics.substrate_breakage_pct(self.spec, *self._params(o)))
        else:
            self.tally.debris += 1


def work_order(rt: PlcRuntime) -> list[int]:
    """The cells of the runtime's last job in the order the sequencer went to them."""
    seen: list[int] = []
    for cell, step, *_ in rt.last_job.timings:
        if step == "to_cell" and cell not in seen:
            seen.append(cell)
    return seen


def fast_config(**sections) -> MachineConfig:
    """The default machine at factor 0 (as fast as possible), optionally with overrides."""
    overrides = {"plc": {"speed_factor": 0.0}}
    for key, value in sections.items():
        overrides.setdefault(key, {}).update(value)
    return load_config(overrides=overrides)


class VirtualPlc:
    """A runtime wired to the scripted plant and conveyor, with helpers to drive it like a host."""

    def __init__(self, spec: TraySpec | None = None, bad_cells=(), *, config: MachineConfig | None = None, seed: int = 0,
                 physics: PickPhysics | None = None, start_mm=None, conveyor=None, plant=None) -> None:
        self.config = config or fast_config()
        self.spec = spec or self.config.tray.tray_spec()
        self.plant = plant or ScriptedPlant(self.config, self.spec, bad_cells, physics=physics or PickPhysics(seed))
        self.conveyor = conveyor or ScriptedConveyor()
        start = start_mm or {"x": 400.0, "y": 200.0, "z": 100.0}
        self.rt = PlcRuntime(self.config, self.plant, seed=seed, conveyor=self.conveyor, start_mm=start)
        self.seq = 0
        self.xy_moves: list[tuple[float, float, float, float]] = []
        self.rt.gantry.on_xy_move = lambda x, y, z, travel: self.xy_moves.append((x, y, z, travel))

    def send(self, command: Command):
        self.seq += 1
        return self.rt.command(self.seq, command)

    def home(self) -> None:
        _expect(self.send(Command.HOME).name == "ACCEPTED", f"HOME refused: {self.rt.status().command_message}")
        _expect(self.rt.run_until(lambda r: r.state == State.IDLE, 200), self.rt.status().alarm_name)

    def to_wait_job(self) -> None:
        self.send(Command.AUTO_ON)
        _expect(self.rt.run_until(lambda r: r.state == State.AUTO_WAIT_JOB, 60), self.rt.state)

    def start_job(self, cells, job_id: int = 1, spec: TraySpec | None = None):
        spec = spec or self.spec
        self.rt.stage_job(job_id=job_id, tray_rows=spec.rows, tray_cols=spec.cols, cull_mask=frozenset(cells))
        return self.send(Command.START_JOB)

    def finish_job(self, timeout_s: float = 2000) -> bool:
        return self.rt.run_until(lambda r: r.sequencer is None and r.state != State.AUTO_WORKING, timeout_s)

    def press_estop(self, how: str) -> None:
        """E-stop by command, coil or button; returns when the PLC's next scan reads it.

        The button is wired to the plant's side: it shows in the input image at the end of the
        scan during which it was pressed, so one scan passes here before the PLC can know."""
        if how == "command":
            self.send(Command.ESTOP)
        elif how == "coil":
            self.rt.set_estop_coil(True)
        else:
            self.plant.estop_pressed = True
            self.rt.scan()


def run_trays(holes: str, trays: int, *, seed: int = 0, config: MachineConfig | None = None,
              unqualified: float = 0.15) -> tuple[list, VirtualPlc]:
    """Trays of one size through the whole machine at the paper's operating point, scored against the plant's truth.

    Each tray gets ~`unqualified` bad cells (seeded); the job culls exactly those (a perfect classifier),
    so what is measured is the mechanism: per tray CullCounts(S, S1 not culled, S2 not replanted)."""
    import numpy as np

    from core.metrics import CullCounts

    config = config or fast_config()
    spec = config.tray.tray_spec(holes)
    rng = np.random.default_rng(seed)
    rig = VirtualPlc(spec, (), config=config, physics=PickPhysics(np.random.default_rng(seed + 1)), seed=seed,
              plant=ScriptedPlant(config, spec, (), physics=PickPhysics(np.random.default_rng(seed + 1)), supply_spec=spec))
    rig.home()
    rig.rt.stage_job(tray_rows=spec.rows, tray_cols=spec.cols)
    rig.send(Command.SUPPLY_REPLACED)
    rig.send(Command.AUTO_ON)
    counts = []
    for job_id in range(1, trays + 1):
        _expect(rig.rt.run_until(lambda r: r.state == State.AUTO_WAIT_JOB, 120), rig.rt.status().alarm_name)
        bad = [i for i in range(spec.cell_count) if rng.random() < unqualified]
        rig.plant.load_tray(spec, bad)
        _expect(rig.start_job(bad, job_id=job_id).name == "ACCEPTED", rig.rt.status().command_message)
        while True:
            rig.rt.run_until(lambda r: r.state != State.AUTO_WORKING, 3000)
            if rig.rt.state == State.ALARM and rig.rt.status().alarm_name == "SUPPLY_EXHAUSTED":
                rig.plant.load_supply(spec)
                rig.send(Command.SUPPLY_REPLACED)
                continue
            break
        _expect(rig.rt.sequencer is None, rig.rt.status().alarm_name)
        work = rig.plant.work
        counts.append(CullCounts(len(bad), sum(work[i] == BAD for i in bad),
                                 sum(work[i] in (EMPTY, FALLEN) for i in bad)))
    return counts, rig


class WorldHost:
    """Drives PlcRuntime over the real bench world and conveyor controller as a host would, except that
    the cull mask is read from the world's intake truth (a perfect classifier): the mechanism is measured."""

    def __init__(self, holes: str = "50", *, seed: int = 0, config: MachineConfig | None = None, trays: int = 0) -> None:
        from conveyor.world import BenchWorld

        config = config or fast_config(conveyor={"bench": {"tray_spec": holes, "trays": trays}})
        self.config = config
        self.world = BenchWorld(config, None, seed=seed)
        self.rt = PlcRuntime(config, self.world, seed=seed)
        self.seq = 0
        self.jobs = 0

    def send(self, command: Command):
        self.seq += 1
        return self.rt.command(self.seq, command)

    def start(self) -> None:
        rt = self.rt
        _expect(self.send(Command.HOME).name == "ACCEPTED", f"HOME refused: {self.rt.status().command_message}")
        _expect(rt.run_until(lambda r: r.state == State.IDLE, 300), rt.status().alarm_name)
        spec = self.world.spec
        rt.stage_job(tray_rows=spec.rows, tray_cols=spec.cols)
        self.send(Command.SUPPLY_REPLACED)
        _expect(self.send(Command.AUTO_ON).name == "ACCEPTED", f"AUTO_ON refused: {rt.status().command_message}")

    def work_tray(self, timeout_s: float = 600.0) -> dict:
        """Wait for the next tray at the work station, cull its unqualified cells, return the PLC's report."""
        rt = self.rt
        _expect(rt.run_until(lambda r: r.state in (State.AUTO_WAIT_JOB, State.ALARM), timeout_s), rt.state)
        s = rt.status()
        _expect(s.state == State.AUTO_WAIT_JOB, (s.alarm_name, s.command_message))
        capture = self.world.capture(s.station_capture_seq)
        truth = self.world.truth(capture.tray_id)
        cells = [c["index"] for c in truth["cells"] if c["intake"] in self.config.cull.classes]
        self.jobs += 1
        spec = capture.spec
        rt.stage_job(job_id=self.jobs, tray_rows=spec.rows, tray_cols=spec.cols, cull_mask=frozenset(cells))
        import time

        started = time.perf_counter()
        result = self.send(Command.START_JOB)
        _expect(result.name == "ACCEPTED", rt.status().command_message)
        while True:
            rt.run_until(lambda r: r.state != State.AUTO_WORKING, timeout_s)
            if rt.state == State.ALARM and rt.status().alarm_name == "SUPPLY_EXHAUSTED":
                _expect(rt.run_until(lambda r: self.world.supply.present and self.world.supply.tray.remaining, 120),
                        "the bench's operator brought no fresh supply tray in 120 s")
                self.send(Command.SUPPLY_REPLACED)
                continue
            break
        s = rt.status()
        _expect(rt.sequencer is None and s.alarm_code == 0, s.alarm_name)
        return {"tray_id": capture.tray_id, "cells": cells, "status": s, "job_wall_s": time.perf_counter() - started}

    def finish(self, trays: int, timeout_s: float = 600.0) -> None:
        """Run the belt until `trays` trays have left at the outfeed (so the world scores them); trays that
        arrive meanwhile are let through with an empty job."""
        rt = self.rt
        end = rt.now_s + timeout_s
        while len(self.world.finished) < trays:
            _expect(rt.now_s < end, len(self.world.finished))
            rt.run_until(lambda r: len(self.world.finished) >= trays or r.state == State.AUTO_WAIT_JOB, end - rt.now_s)
            if rt.state == State.AUTO_WAIT_JOB and len(self.world.finished) < trays:
                self.jobs += 1
                rt.stage_job(job_id=self.jobs, cull_mask=frozenset())
                self.send(Command.START_JOB)
                rt.run_until(lambda r: r.state != State.AUTO_WAIT_JOB, 60)


PAPER_TOML = PAPER_PROFILE_TOML


def paper_config(**sections) -> MachineConfig:
    """The paper's machine (examples/paper-2023.toml: sequential, row-major, its optimum speeds) at factor 0."""
    overrides = {"plc": {"speed_factor": 0.0}}
    for key, value in sections.items():
        overrides.setdefault(key, {}).update(value)
    return load_config(PAPER_TOML, overrides=overrides)
