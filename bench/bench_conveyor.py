"""Conveyor and bench world: stop accuracy at the work station, step costs, a full line, a camera frame.

- stop accuracy: trays through the default line (controller + physical line, 10 ms scan), the
  leading grid edge's distance from the work position at each stop (the issue asks +-2 mm);
- costs per scan of the controller (rule tables) and of the line and of the whole bench world
  (what the PLC's scan pays for its plant);
- a full line: PLC runtime + bench world + a host stand-in that culls from the truth, emulated
  seconds per wall second at speed factor 0;
- one bench-camera frame at the paper's 2548 px across the tray.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from conveyor.camera import BenchCamera
from conveyor.controller import ConveyorController
from conveyor.line import Line, LinePhysics
from conveyor.world import BenchWorld
from core.config import load_config
from core.contract.vocabulary import Command, State
from core.plant_io import PlantInputs, PlantOutputs

SCENARIO = Path(__file__).resolve().parents[1] / "conveyor" / "scenarios" / "five_trays.toml"
SCAN_S = 0.01


def stop_accuracy(trays: int) -> dict:
    config = load_config()
    controller = ConveyorController.for_machine(config)
    line = Line(config.conveyor, LinePhysics.of(config.conveyor.bench), seed=1)
    for i in range(trays):
        line.enqueue(i + 1, controller.geo.tray_length_mm)
    errors, scan_s, line_s = [], 0.0, 0.0
    decision, t_s, at_since, steps = None, 0.0, None, 0
    while len(line.left) < trays and t_s < trays * 60:
        started = time.perf_counter()
        s1, s2 = line.step(decision.belt_run if decision else False, decision.belt_speed_mm_s if decision else 0.0, SCAN_S)
        middle = time.perf_counter()
        decision = controller.scan(t_s, PlantInputs(sensor1=s1, sensor2=s2, belt_moving=line.belt_moving),
                                   auto_on=True, job_done=at_since is not None and t_s - at_since > 0.2, stop=False)
        scan_s += time.perf_counter() - middle
        line_s += middle - started
        steps += 1
        t_s += SCAN_S
        if decision.tray_at_station and at_since is None:
            at_since = t_s
            tray = line.tray_at(config.conveyor.sensor2_mm)
            errors.append(line.grid_lead_error_mm(tray, controller.geo.target_lead_mm - config.conveyor.work_stop_mm))
        elif not decision.tray_at_station:
            at_since = None
    return {
        "stops": len(errors),
        "stop_error_mean_mm": round(statistics.fmean(errors), 3),
        "stop_error_sd_mm": round(statistics.pstdev(errors), 3),
        "stop_error_max_abs_mm": round(max(abs(e) for e in errors), 3),
        "controller_scan_us": round(scan_s / steps * 1e6, 1),
        "line_step_us": round(line_s / steps * 1e6, 1),
    }


def world_step_cost(steps: int) -> float:
    config = load_config()
    world = BenchWorld(config, seed=2)
    outputs = PlantOutputs(belt_run=True, belt_speed_mm_s=150.0, x_mm=655.0, y_mm=250.0, z_mm=100.0)
    world.exchange(outputs, 0.0)
    started = time.perf_counter()
    for _ in range(steps):
        world.exchange(outputs, SCAN_S)
    return (time.perf_counter() - started) / steps * 1e6


def full_line(trays_out: int) -> dict:
    from plc_emulator.runtime import PlcRuntime

    config = load_config(overrides={"plc": {"speed_factor": 0.0}})
    world = BenchWorld(config, SCENARIO, seed=1)
    runtime = PlcRuntime(config, world, seed=1)
    seq = 0

    def send(command):
        nonlocal seq
        seq += 1
        return runtime.command(seq, command)

    started = time.perf_counter()
    send(Command.HOME)
    runtime.run_until(lambda r: r.state == State.IDLE, 200)
    send(Command.AUTO_ON)
    while len(world.finished) < trays_out and runtime.now_s < 3000:
        runtime.run_until(lambda r: r.state in (State.AUTO_WAIT_JOB, State.ALARM) or len(world.finished) >= trays_out, 300)
        status = runtime.status()
        if status.state == State.ALARM:
            if status.alarm_name != "SUPPLY_EXHAUSTED":
                break
            world.replace_supply()
            send(Command.SUPPLY_REPLACED)
            continue
        if status.state != State.AUTO_WAIT_JOB:
            continue
        tray = world.trays[world.capture(status.station_capture_seq).tray_id]
        mask = frozenset(i for i, c in enumerate(tray.cells) if c.cls in config.cull.classes)
        runtime.stage_job(job_id=tray.tray_id, tray_rows=tray.spec.rows, tray_cols=tray.spec.cols, cull_mask=mask)
        send(Command.START_JOB)
        runtime.run_until(lambda r: r.state != State.AUTO_WORKING, 3000)
    wall = time.perf_counter() - started
    summary = world.score_summary()["summary"]
    return {
        "line_trays": len(world.finished),
        "line_emulated_s": round(runtime.now_s, 1),
        "line_wall_s": round(wall, 2),
        "line_emulated_per_wall": round(runtime.now_s / wall, 1),
        "line_q_pct_mean": round(summary["q_pct_mean"], 2) if summary["q_pct_mean"] is not None else None,
        "line_h_pct_mean": round(summary["h_pct_mean"], 2) if summary["h_pct_mean"] is not None else None,
    }


def camera_frame_ms(repeats: int) -> float:
    config = load_config(overrides={"conveyor": {"bench": {"trays": repeats}}})
    world = BenchWorld(config, seed=3)
    controller = ConveyorController.for_machine(config)
    camera = BenchCamera(world, eager=False)
    decision, t_s, seq = None, 0.0, 0
    while seq < repeats and t_s < 600:
        inputs = world.exchange(PlantOutputs(belt_run=bool(decision and decision.belt_run),
                                             belt_speed_mm_s=decision.belt_speed_mm_s if decision else 0.0,
                                             capture_seq=seq), SCAN_S)
        t_s += SCAN_S
        decision = controller.scan(t_s, inputs, auto_on=True, job_done=decision.tray_at_station if decision else False,
                                   stop=False)
        seq += decision.capture
    world.exchange(PlantOutputs(capture_seq=seq), SCAN_S)
    times = []
    for number in range(1, seq + 1):
        started = time.perf_counter()
        camera.jpeg(number)
        times.append(time.perf_counter() - started)
    camera.close()
    return float(np.median(times)) * 1000


def run(quick: bool = False) -> dict:
    figures = stop_accuracy(20 if quick else 200)
    figures["world_exchange_us"] = round(world_step_cost(2000 if quick else 20000), 1)
    figures.update(full_line(2 if quick else 5))
    figures["camera_frame_2548px_ms"] = round(camera_frame_ms(1 if quick else 3))
    return figures
