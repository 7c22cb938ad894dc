"""The host: path planning per tray spec, the optimized order's saving end to end over Modbus TCP, and a line of
trays through the emulator with verification.

- planner: for seeded cull sets (15 % of the cells, as the paper's trays had) per tray spec, the
  optimized order's X/Y travel time against row-major under the axes' profiles (core/tour.py's
  model) and the planning time.
- over the bus: per tray spec, the same seeded jobs worked twice by the emulated PLC (PlcRuntime
  with the scripted plant of plc_emulator/virtual.py, scanning in its thread at speed factor 0, served by
  the emulator's Modbus TCP server), once row-major and once in the order the host plans from the
  PLC's status (host.path.plan_job, as the line does); the host's bus client writes each job and its
  order (cull_order, several requests where needed), starts it, and reads the job time
  (job_time_ms) and the cells' cycle times (cell_cycle_ms) by the PLC's clock. With the calibrated
  pick physics both runs draw the same sequence, so the k-th pick of a job fails or succeeds alike
  in both; a failure still shortens a different cell's cycle in each, so the same jobs are also run
  with every pick succeeding (the order's own effect).
- line: the emulator in this process (PlcRuntime + BenchWorld + Modbus TCP + bench camera, speed
  factor 20) and a HostService against it over Modbus TCP; the bench plays the operator (supply
  trays). Per tray: the cells worked in the first job and in retries, their PLC time (the sum of the
  cycle times the host read from the PLC, waits excluded), the host's re-image cost (grab + classify,
  wall time), status reads per second.
"""

from __future__ import annotations

import statistics
import tempfile
import time

import numpy as np

from core.config import load_config
from core.contract.vocabulary import Command, CommandResult, State
from core.pick_model import PickPhysics
from core.tour import Layout, Motion, plan, tour_s
from core.tray import parse_tray_spec

SPECS = ("21", "32", "50", "72", "128", "200")
BUS_SPECS = ("21", "32", "50", "72", "200")
SPEED = 20.0


def _cull_sets(spec, jobs: int, seed: int = 7) -> list[list[int]]:
    rng = np.random.default_rng(seed)
    return [sorted(rng.choice(spec.cell_count, max(2, round(0.15 * spec.cell_count)), replace=False).tolist())
            for _ in range(jobs)]


def planner(quick: bool) -> dict:
    config = load_config()
    motion = Motion.from_config(config)
    out = {}
    for name in SPECS[:3] if quick else SPECS:
        spec = parse_tray_spec(name)
        saved, shares, plan_ms = [], [], []
        for cells in _cull_sets(spec, 3 if quick else 12):
            layout = Layout.from_config(config, spec, start_xy=(config.axes.park_x_mm, config.axes.park_y_mm))
            started = time.perf_counter()
            order = plan(cells, "optimized", layout, motion)
            plan_ms.append((time.perf_counter() - started) * 1000)
            base, best = tour_s(cells, layout, motion), tour_s(order, layout, motion)
            saved.append(base - best)
            shares.append(100 * (base - best) / base)
        out[f"path_{name}_xy_model_saving_s"] = round(statistics.fmean(saved), 2)
        out[f"path_{name}_xy_model_saving_pct"] = round(statistics.fmean(shares), 2)
        out[f"path_{name}_plan_ms"] = round(statistics.median(plan_ms), 2)
    return out


def over_the_bus(quick: bool) -> dict:
    out = {}
    for name in BUS_SPECS[:2] if quick else BUS_SPECS:
        spec = parse_tray_spec(name)
        jobs = _cull_sets(spec, 3 if quick else 12)
        for picks in ("calibrated", "sure"):
            row_major = bus_jobs(spec, jobs, "row-major", picks=picks)
            optimized = bus_jobs(spec, jobs, "optimized", picks=picks)
            saved = [r["job_s"] - o["job_s"] for r, o in zip(row_major, optimized, strict=True)]
            shares = [100 * d / r["job_s"] for d, r in zip(saved, row_major, strict=True)]
            key = f"bus_{name}_{picks}"
            out[f"{key}_row_major_job_s_mean"] = round(statistics.fmean(r["job_s"] for r in row_major), 2)
            out[f"{key}_saving_s_per_tray"] = round(statistics.fmean(saved), 2)
            out[f"{key}_saving_pct"] = round(statistics.fmean(shares), 2)
            out[f"{key}_saving_s_min_max"] = (round(min(saved), 2), round(max(saved), 2))
            if picks == "calibrated":  # the PLC's mean full cycle for such jobs (the host's cycle_s_mean averages these)
                out[f"bus_{name}_full_cycle_s_mean"] = round(statistics.fmean(
                    c for r in row_major for c in r["full_cycles_s"]), 3)
        out[f"bus_{name}_reordered_jobs"] = f"{sum(o['reordered'] for o in optimized)} of {len(jobs)}"
        out[f"bus_{name}_order_write_requests_max"] = max(o["order_requests"] for o in optimized)
    return out


def bus_jobs(spec, jobs: list[list[int]], kind: str, *, picks: str = "calibrated", seed: int = 0) -> list[dict]:
    """The jobs (cells) one after another on an emulated PLC line over Modbus TCP, in `kind` order; per job the
    PLC's figures. picks: "calibrated" (core.pick_model, seeded) or "sure" (every pick succeeds)."""
    from core.contract.points import MAX_WRITE_REGISTERS
    from host.bus import connect
    from host.path import plan_job
    from plc_emulator.process import Emulator, EmulatorPlan
    from plc_emulator.virtual import VirtualPlc, fast_config

    # deep enough to pull the plug, never into the bottom of a shallow tray (200 holes: 35 mm)
    config = fast_config(tray={"spec": f"{spec.rows}x{spec.cols}"}, pick={"picking_depth_mm": min(40.0, spec.depth_mm - 5)})
    physics = PickPhysics(seed) if picks == "calibrated" else SurePicks(seed)
    rig = VirtualPlc(spec, (), config=config, physics=physics, start_mm={"x": 400.0, "y": 200.0, "z": 100.0})
    emulator = Emulator(config, EmulatorPlan(modbus_tcp=("127.0.0.1", 0), speed_factor=0.0), runtime=rig.rt,
                        world=rig.plant).start()
    host, port = emulator.modbus.tcp_address
    results = []
    try:
        with connect(f"modbus-tcp://{host}:{port}") as plc:
            _command(plc, Command.HOME)
            plc.wait_for(lambda s: s.state == State.IDLE, timeout_s=60, poll_s=0.005)
            _command(plc, Command.AUTO_ON)
            speeds = plc.read_parameters()
            for job_id, cells in enumerate(jobs, start=1):
                status = plc.wait_for(lambda s: s.state == State.AUTO_WAIT_JOB, timeout_s=60, poll_s=0.005)
                rig.plant.load_tray(spec, cells)  # the bench's next tray: these cells to cull
                if status.supply_remaining < len(cells):  # the bench's operator: a fresh supply tray between jobs
                    rig.plant.load_supply(spec)
                    _command(plc, Command.SUPPLY_REPLACED)
                    status = plc.read_status()
                order = plan_job(config, spec, cells, kind, supply_remaining=status.supply_remaining,
                                 head_xy=(status.x_mm, status.y_mm), x_speed_mm_s=speeds["x_speed_mm_s"],
                                 y_speed_mm_s=speeds["y_speed_mm_s"])
                plc.write_job(job_id, spec.rows, spec.cols, cells)
                reordered = order != sorted(order)
                if reordered:
                    plc.write_order(order)
                _command(plc, Command.START_JOB)
                end = plc.wait_for(lambda s, j=job_id: s.last_job_id == j and not s.job_id_active, timeout_s=120,
                                   poll_s=0.005)
                cycles = plc.read_cell_cycles_s(cells)
                if len(cycles) != len(cells):
                    raise RuntimeError(f"bench_host: job {job_id} reports cycle times of {len(cycles)} of {len(cells)} cells")
                ok = plc.read_cell_results().ok
                results.append({"job_s": end.job_time_s, "reordered": reordered,
                                "full_cycles_s": [cycles[i] for i in cells if i in ok],
                                "order_requests": -(-len(order) // MAX_WRITE_REGISTERS) if reordered else 0})
    finally:
        emulator.stop()
    return results


class SurePicks(PickPhysics):
    """Every pick succeeds: what the order alone changes, with no failure shortening some cell's cycle."""

    def cull_succeeds(self, *args) -> bool:
        return True

    def replant_outcome(self, *args) -> str:
        return "ok"


def _command(plc, command: Command) -> None:
    result = plc.send_command(command)
    if result != CommandResult.ACCEPTED:
        raise RuntimeError(f"bench_host: {command.name} refused: {result.name}")


def line(quick: bool) -> dict:
    from cullreplant.commands.demo import free_port
    from host.service import HostService
    from plc_emulator.process import Emulator, EmulatorPlan

    trays = 3 if quick else 10
    config = load_config(overrides={
        "tray": {"spec": "50"}, "plc": {"speed_factor": SPEED, "seed": 1, "hold_tray_after_job": True},
        "conveyor": {"bench": {"trays": trays}},
    })
    modbus, lab = free_port(), free_port()
    emulator = Emulator(config, EmulatorPlan(modbus_tcp=("127.0.0.1", modbus), lab_http=("127.0.0.1", lab),
                                             speed_factor=SPEED, seed=1)).start()
    work = tempfile.mkdtemp(prefix="bench-host-")
    service = HostService(config, plc_url=f"modbus-tcp://127.0.0.1:{modbus}",
                          camera_source=f"snapshot+http://127.0.0.1:{lab}/captures/{{capture_seq}}.jpg",
                          verify_camera_source=f"snapshot+http://127.0.0.1:{lab}/station.jpg?capture={{capture_seq}}",
                          db_path=f"{work}/records.db", image_dir=f"{work}/images").start()
    started = time.monotonic()
    try:
        _wait(lambda: service.plc.health.ok, 30)
        service.command("home", user="bench")
        _wait(lambda: service.snapshot()["machine"]["state"] == "IDLE", 120)
        service.command("auto_on", user="bench")
        reads = []
        while service.line.trays_done < trays and time.monotonic() - started < 1200:
            view = service.plc.view
            if view is not None and view.status.alarm_name.startswith("SUPPLY_"):
                emulator.world.replace_supply()
                service.command("supply_replaced", user="bench")
            reads.append(service.plc.reads_per_s)
            time.sleep(0.5)
        wall_s = time.monotonic() - started
        records = service.records
        first_s, retry_s, retry_cells, verify_wall, cycle_means = [], [], [], [], []
        for tray in records.tray_rows():
            jobs = records.jobs(tray["tray_id"])
            if not jobs:
                continue
            plc_s = {}  # round -> the sum of its cells' cycle times, as the host read them from the PLC
            for op in records.operations(tray["tray_id"]):
                plc_s[op.round] = plc_s.get(op.round, 0.0) + (op.cycle_s or 0.0)
            first_s.append(plc_s.get(0, 0.0))
            retry_s.append(sum(v for r, v in plc_s.items() if r > 0))
            retry_cells.append(sum(len(j.cells) for j in jobs[1:]))
            if tray["cycle_s_mean"] is not None:
                cycle_means.append(tray["cycle_s_mean"])
            verify_wall.append(tray["verify_s"] or 0.0)
        stats = records.statistics()["totals"]
    finally:
        service.stop()
        emulator.stop()
    return {
        "line_trays": len(first_s),
        "line_wall_s": round(wall_s, 1),
        "line_status_reads_per_s": round(statistics.median(r for r in reads if r) if any(reads) else 0.0, 1),
        "first_job_emulated_s_mean": round(statistics.fmean(first_s), 1),
        "records_cycle_s_mean": round(statistics.fmean(cycle_means), 2) if cycle_means else None,
        "verify_retry_cells_per_tray": round(statistics.fmean(retry_cells), 2),
        "verify_retry_emulated_s_per_tray": round(statistics.fmean(retry_s), 1),
        "verify_reimage_wall_s_per_tray": round(statistics.fmean(verify_wall), 2),
        "records_Q_first_pass_pct": _round(stats["Q_pct"]),
        "records_Q_verified_pct": _round(stats["Q_verified_pct"]),
    }


def _wait(predicate, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError("bench_host: the line did not get going")
        time.sleep(0.05)


def _round(value):
    return None if value is None else round(value, 2)


def run(quick: bool = False) -> dict:
    return planner(quick) | over_the_bus(quick) | line(quick)
