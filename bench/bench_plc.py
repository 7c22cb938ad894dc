"""PLC emulator: a 50-hole tray job as fast as possible (target <= 1 s wall), the cycle breakdown by
step at the paper's optimum speeds, and the Q figures of 100 emulated trays per tray size.

The plant is the scripted test plant (plc_emulator/virtual.py: work and supply tray truth, jaw physics
by core.pick_model.PickPhysics), so the figures are the controller's own.
"""

from __future__ import annotations

import statistics
import time

from core.contract.vocabulary import CellResult, Command
from core.metrics import mean_pct
from core.pick_model import CALIBRATION, fit_report, operating_point_pct
from plc_emulator import virtual


def _job(holes: str, cells: list[int] | None, seed: int = 0) -> dict:
    config = virtual.paper_config()  # the paper's machine (examples/paper-2023.toml)
    spec = config.tray.tray_spec(holes)
    cells = list(range(spec.cell_count)) if cells is None else cells
    rig = virtual.VirtualPlc(spec, cells, config=config, seed=seed)
    rig.home()
    rig.rt.stage_job(tray_rows=spec.rows, tray_cols=spec.cols)
    rig.send(Command.SUPPLY_REPLACED)
    rig.to_wait_job()
    started_wall = time.perf_counter()
    started = rig.rt.now_s
    scans = rig.rt.clock.scans
    rig.start_job(cells)
    rig.finish_job()
    wall = time.perf_counter() - started_wall
    s = rig.rt.status()
    full = [i for i in cells if s.cell_results[i] == CellResult.OK]
    cycles = [s.cell_cycle_s[i] for i in full]
    steps: dict[str, list[float]] = {}
    for t in s.step_timings:
        if t.cell_index in full:
            steps.setdefault(t.step, []).append(t.duration_s)
    return {
        "cells": len(cells),
        "wall_s": round(wall, 3),
        "emulated_s": round(rig.rt.now_s - started, 2),
        "scans": rig.rt.clock.scans - scans,
        "us_per_scan": round(1e6 * wall / max(1, rig.rt.clock.scans - scans), 1),
        "cycle_mean_s": round(statistics.mean(cycles), 3) if cycles else None,
        "cycle_min_s": round(min(cycles), 3) if cycles else None,
        "cycle_max_s": round(max(cycles), 3) if cycles else None,
        "steps_s": {k: round(statistics.mean(v), 3) for k, v in steps.items() if statistics.mean(v) > 0},
    }


def _world(quick: bool) -> dict:
    """The same through the real bench world and conveyor controller, scored at the outfeed."""
    out: dict = {}
    trays = 10 if quick else 100
    for cal in CALIBRATION:
        host = virtual.WorldHost(str(cal.holes), seed=cal.holes)
        host.start()
        worked, walls, jobs = [], [], []
        for _ in range(trays):
            started = time.perf_counter()
            report = host.work_tray()
            worked.append(report["tray_id"])
            walls.append(time.perf_counter() - started)
            jobs.append(report["job_wall_s"])
        host.finish(worked[-1])
        scores = [s for s in host.world.scores() if s.tray_id in set(worked)]
        out[f"world_q_{cal.holes}_q1_q2_q_pct"] = tuple(
            round(mean_pct(getattr(s, k) for s in scores), 2) for k in ("q1_pct", "q2_pct", "q_pct"))
        out[f"world_{cal.holes}_trays_scored"] = len(scores)
        out[f"world_{cal.holes}_tray_wall_s_mean"] = round(statistics.mean(walls), 3)  # arrival + job
        out[f"world_{cal.holes}_job_wall_s_mean_max"] = (round(statistics.mean(jobs), 3), round(max(jobs), 3))
        out[f"world_{cal.holes}_us_per_scan"] = round(1e6 * sum(walls) / max(1, host.rt.clock.scans), 1)
    return out


def run(quick: bool = False) -> dict:
    _rows, rms = fit_report()
    figures: dict = {"pick_model_rms_pct": round(rms, 3), "pick_model_optimum_pct": round(operating_point_pct(), 2)}
    spec50 = virtual.fast_config().tray.tray_spec("50")
    typical = [i for i in range(spec50.cell_count) if i % 7 == 3]  # 7 of 50 cells, as in the paper's trays
    job = _job("50", typical)
    figures["job_50_typical_cells"] = job["cells"]
    figures["job_50_typical_wall_s"] = job["wall_s"]
    figures["job_50_typical_emulated_s"] = job["emulated_s"]
    full = _job("50", None)
    figures["job_50_full_wall_s"] = full["wall_s"]
    figures["job_50_full_emulated_s"] = full["emulated_s"]
    figures["us_per_scan"] = full["us_per_scan"]
    for holes in ("21", "32", "50"):
        cycle = full if holes == "50" else _job(holes, None)
        figures[f"cycle_{holes}_mean_s"] = cycle["cycle_mean_s"]
        figures[f"cycle_{holes}_min_max_s"] = (cycle["cycle_min_s"], cycle["cycle_max_s"])
    figures["cycle_50_steps_s"] = full["steps_s"]
    figures.update(_world(quick))
    seeds = range(1) if quick else range(5)
    for cal in CALIBRATION:
        per_seed = []
        for seed in seeds:
            counts, _ = virtual.run_trays(str(cal.holes), 100, seed=seed, config=virtual.paper_config(plc={"scan_s": 0.05}))
            per_seed.append(tuple(mean_pct(getattr(c, k) for c in counts) for k in ("q1_pct", "q2_pct", "q_pct")))
        paper = (cal.paper_q1_pct, cal.paper_q2_pct, cal.paper_q_pct)
        figures[f"q_{cal.holes}_seed0_q1_q2_q_pct"] = tuple(round(v, 2) for v in per_seed[0])
        figures[f"q_{cal.holes}_paper_q1_q2_q_pct"] = paper
        if len(per_seed) > 1:
            figures[f"q_{cal.holes}_mean_over_seeds_pct"] = tuple(round(statistics.mean(p[k] for p in per_seed), 2) for k in range(3))
            figures[f"q_{cal.holes}_sd_over_seeds_pct"] = tuple(round(statistics.stdev(p[k] for p in per_seed), 2) for k in range(3))
            figures[f"q_{cal.holes}_seeds_within_3_points"] = (
                f"{sum(all(abs(p[k] - paper[k]) <= 3 for k in range(3)) for p in per_seed)}/{len(per_seed)}")
    return figures
