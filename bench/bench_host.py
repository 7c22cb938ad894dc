"""The host: path planning per tray spec, and a line of trays through the emulator with verification.

- planner: for seeded cull sets (15 % of the cells, as the paper's trays had) per tray spec, the
  optimized order's X/Y travel time against row-major under the axes' profiles (host/path.py's
  model), the planning time, and the same jobs run both ways on the emulated PLC (PlcRuntime with
  the scripted plant of tests/plc_rig.py, discrete time, the same pick-physics seed for both
  orders): the job time it saves. The PLC runtime takes an order (stage_job(cull_order=)); the
  bus contract does not carry one yet, so over the bus the host still sends row-major.
- line: the emulator in this process (PlcRuntime + BenchWorld + Modbus TCP + bench camera, speed
  factor 20) and a HostService against it over Modbus TCP; the bench plays the operator (supply
  trays). Per tray: the cells worked in the first job and in retries, the PLC's emulated job
  times (sum of its cells' step times, waits excluded, read from the runtime by the bench, not
  by the host), the host's re-image cost (grab + classify, wall time), status reads per second.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from core.config import load_config
from core.contract.vocabulary import Command, CommandResult
from core.tray import parse_tray_spec
from host.path import Layout, Motion, plan, tour_s

SPECS = ("21", "32", "50", "72", "128", "200")
SPEED = 20.0


def planner(quick: bool) -> dict:
    config = load_config()
    motion = Motion.from_config(config)
    out = {}
    for name in SPECS[:3] if quick else SPECS:
        spec = parse_tray_spec(name)
        rng = np.random.default_rng(7)
        saved, shares, plan_ms, job_saved, job_shares = [], [], [], [], []
        for k in range(3 if quick else 12):
            cells = sorted(rng.choice(spec.cell_count, max(2, round(0.15 * spec.cell_count)), replace=False).tolist())
            layout = Layout.from_config(config, spec, start_xy=(config.axes.park_x_mm, config.axes.park_y_mm))
            started = time.perf_counter()
            order = plan(cells, "optimized", layout, motion)
            plan_ms.append((time.perf_counter() - started) * 1000)
            base, best = tour_s(cells, layout, motion), tour_s(order, layout, motion)
            saved.append(base - best)
            shares.append(100 * (base - best) / base)
            row_major_s, optimized_s = (emulated_job_s(spec, cells, o, seed=k) for o in (cells, order))
            job_saved.append(row_major_s - optimized_s)
            job_shares.append(100 * (row_major_s - optimized_s) / row_major_s)
        out[f"path_{name}_xy_model_saving_s"] = round(statistics.fmean(saved), 2)
        out[f"path_{name}_xy_model_saving_pct"] = round(statistics.fmean(shares), 2)
        out[f"path_{name}_emulated_job_saving_s"] = round(statistics.fmean(job_saved), 2)
        out[f"path_{name}_emulated_job_saving_pct"] = round(statistics.fmean(job_shares), 2)
        out[f"path_{name}_plan_ms"] = round(statistics.median(plan_ms), 2)
    return out


def emulated_job_s(spec, cells: list[int], order: list[int], *, seed: int) -> float:
    """One job on the emulated PLC, in that order: emulated seconds from START_JOB to its end."""
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    from plc_rig import Rig, fast_config

    from core.pick_model import PickPhysics

    # deep enough to pull the plug, never into the bottom of a shallow tray (200 and 288 holes: 35 and 28 mm)
    config = fast_config(tray={"spec": f"{spec.rows}x{spec.cols}"}, pick={"picking_depth_mm": min(40.0, spec.depth_mm - 5)})
    rig = Rig(spec, cells, config=config, physics=PickPhysics(seed),
              start_mm={"x": 400.0, "y": 200.0, "z": 100.0})
    rig.home()
    rig.to_wait_job()
    rig.rt.stage_job(job_id=1, tray_rows=spec.rows, tray_cols=spec.cols, cull_mask=frozenset(cells),
                     cull_order=tuple(order))
    started = rig.rt.now_s
    if rig.send(Command.START_JOB) != CommandResult.ACCEPTED:
        raise RuntimeError(rig.rt.status().command_message)
    if not rig.finish_job():
        raise RuntimeError(f"job on tray {spec.name} did not finish: {rig.rt.status().alarm_name}")
    return rig.rt.now_s - started


class JobClock:
    """Samples the runtime's status to keep each job's emulated duration (sum of its cells' step times)."""

    def __init__(self, runtime):
        self.runtime = runtime
        self.jobs: dict[int, float] = {}
        self._stop = threading.Event()
        self._last_job = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            status = self.runtime.status()
            job = status.job_id_active or self._last_job
            if status.job_id_active:
                self._last_job = status.job_id_active
            if job and status.cell_cycle_s:
                self.jobs[job] = sum(status.cell_cycle_s.values())

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)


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
    clock = JobClock(emulator.runtime)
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
        first_s, retry_s, retry_cells, verify_wall = [], [], [], []
        for tray in records.tray_rows():
            jobs = records.jobs(tray["tray_id"])
            if not jobs:
                continue
            first_s.append(clock.jobs.get(jobs[0]["job_id"], 0.0))
            retry_s.append(sum(clock.jobs.get(j["job_id"], 0.0) for j in jobs[1:]))
            retry_cells.append(sum(len(j["cells"]) for j in jobs[1:]))
            verify_wall.append(tray["verify_s"] or 0.0)
        stats = records.statistics()["totals"]
    finally:
        service.stop()
        clock.stop()
        emulator.stop()
    return {
        "line_trays": len(first_s),
        "line_wall_s": round(wall_s, 1),
        "line_status_reads_per_s": round(statistics.median(r for r in reads if r) if any(reads) else 0.0, 1),
        "first_job_emulated_s_mean": round(statistics.fmean(first_s), 1),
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
    return planner(quick) | line(quick)
