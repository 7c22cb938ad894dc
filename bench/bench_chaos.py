"""A shift of faults (issue 14): the emulator and a host on a records file, faults drawn at random, the records checked
against the bench world's truth.

`cullreplant bench chaos --trays N --seed S`. The emulator runs in this process (PlcRuntime + BenchWorld + Modbus TCP
+ the bench camera, speed factor 0) and a HostService against it over Modbus TCP, with its capture and check cameras
on the bench camera; the bench plays the operator. While the N trays pass it draws, one at a time at random wall-clock
gaps, from:

- estop: the e-stop button (the world's) or the dashboard's e-stop; the operator releases it and recovers through the
  host (reset_alarm, home, auto_on);
- power_cycle: `plc_power_cycle` with a boot of 0.2 .. 2 s; the operator homes and turns auto on through the host;
- host_kill: the host object stopped at once (its heartbeat stops as when its process dies) and a new one started on
  the same records file after 0 .. 2 s; the line must be back in auto by itself (no operator);
- drop_replies: the next 1 .. 6 bus replies lost (`bus_drop_next`);
- slow_replies: every bus reply 0.1 .. 0.6 s late (`bus_delay_s`) for 0.5 .. 2 s;
- stall: an axis blocked (`x_stall` ...) for 0.3 .. 1 s: a move under way times out, the operator clears and recovers;
- jam: the belt motor blocked (`motor_blocked`) for 0.5 .. 2 s: `CONVEYOR_JAM`, the operator clears and recovers.

Drawn with weights (WEIGHTS): a power cycle loses every tray on the belt, so it comes least often. The operator also
replaces an exhausted supply tray. When every tray has left the belt and the host has closed every
record, the checks, from the world's truth and the records:

- no record lost: every tray the camera pictured has exactly one record (by capture number);
- no cell culled twice: no cell had more plugs pulled out than recorded jobs that held it;
- no work unrecorded: a tray recorded without a job (passed, lost track) had no plug pulled out;
- no healthy seedling culled by a retry: no seedling the machine planted healthy was pulled out again by a retry no
  check asked for (one the check's picture was classified unqualified is the classifier's error, counted apart:
  healthy_replants_culled_on_the_checks_word);
- every tray in a final state: done | interrupted | passed | lost track;
- totals equal the sum of the trays (records.statistics);
- no tray passed for want of a picture the camera had; every job that completed had its check (a verify image);
- the line back in auto after each host kill without an operator.

It prints each fault's count, the trays by status, each check (held, or failed with what) and the wall time; the
command exits 1 when a check fails.
"""

from __future__ import annotations

import random
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

from core.config import load_config
from core.contract.vocabulary import State

FAULT_KINDS = ("estop", "power_cycle", "host_kill", "drop_replies", "slow_replies", "stall", "jam")
# how often each is drawn: a power cycle loses every tray on the belt (the conveyor's power-up rule), so it is rarer
WEIGHTS = (2, 1, 3, 2, 2, 2, 2)
FINAL_STATUSES = ("done", "interrupted", "passed", "lost track")
TRAY_SPEC = "21"  # small trays: the host's classification, not the machine, sets the pace at speed factor 0
AUTO_BACK_S = 30.0  # a restarted host must have the line back in auto within this (wall) time
RECOVER_S = 60.0  # the operator's recovery gives up after this long (a check then fails)


class ChaosRun:
    def __init__(self, trays: int, seed: int, work_dir: Path, *, kinds: tuple[str, ...] = FAULT_KINDS,
                 weights: tuple[float, ...] = WEIGHTS, gap_s: tuple[float, float] = (0.5, 4.0), most: int | None = None) -> None:
        """`kinds` drawn with `weights` at wall-clock gaps of `gap_s`, at most `most` faults in all (None: no limit)."""
        self.kinds, self.weights, self.gap_s, self.most = kinds, weights, gap_s, most
        from cullreplant.commands.demo import free_port
        from plc_emulator.process import Emulator, EmulatorPlan

        self.trays, self.rng = trays, random.Random(seed)
        self.config = load_config(overrides={
            "tray": {"spec": TRAY_SPEC},
            "plc": {"speed_factor": 0.0, "seed": seed, "hold_tray_after_job": True},
            "cull": {"verify_rounds": 1},
            # pictures of 1000 px across the tray (the host tests' size): the rendering, not the machine, is the cost
            "conveyor": {"bench": {"tray_spec": TRAY_SPEC, "trays": trays}, "camera": {"tray_px": 1000.0, "keep_captures": 64}},
        })
        modbus, lab = free_port(), free_port()
        self.emulator = Emulator(self.config, EmulatorPlan(modbus_tcp=("127.0.0.1", modbus), lab_http=("127.0.0.1", lab),
                                                           speed_factor=0.0, seed=seed)).start()
        self.world, self.rt, self.faults = self.emulator.world, self.emulator.runtime, self.emulator.faults
        self.plc_url = f"modbus-tcp://127.0.0.1:{modbus}"
        self.camera = f"snapshot+http://127.0.0.1:{lab}/captures/{{capture_seq}}.jpg"
        self.verify_camera = f"snapshot+http://127.0.0.1:{lab}/station.jpg?capture={{capture_seq}}"
        self.work_dir = work_dir
        self.counts: Counter[str] = Counter()
        self.held_at_end: dict[int, str] = {}
        self.misjudged: list[str] = []  # healthy replants re-culled because the check's classification said so
        self.problems: dict[str, list[str]] = {}
        self.service = self._start_host()

    # ---- the host ---------------------------------------------------------------------------------------
    def _start_host(self):
        from host.service import HostService

        return HostService(self.config, plc_url=self.plc_url, camera_source=self.camera,
                           verify_camera_source=self.verify_camera, db_path=str(self.work_dir / "records.db"),
                           image_dir=str(self.work_dir / "images")).start()

    def command(self, name: str) -> None:
        self.service.command(name, user="chaos")

    def problem(self, check: str, text: str) -> None:
        self.problems.setdefault(check, []).append(text)

    # ---- the operator -------------------------------------------------------------------------------------
    def status(self):
        return self.rt.status()

    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.05)
        return False

    def tend_supply(self) -> None:
        s = self.status()
        if s.state == State.ALARM and s.alarm_name.startswith("SUPPLY_"):
            self.world.replace_supply()
            self.command("supply_replaced")

    def recover(self, why: str) -> None:
        """The operator brings the line back to auto through the host: release, reset, home, auto on."""
        deadline = time.monotonic() + RECOVER_S
        self._wait(lambda: self.service.plc.health.ok and not self.rt.faults.booting(), 20)
        while time.monotonic() < deadline:
            s = self.status()
            if s.state.is_auto and not s.alarm_code:
                return
            if s.state == State.ESTOP:
                self.world.set_fault("estop", False)
                self.command("reset_alarm")  # the host releases its e-stop coil first
            elif s.state == State.ALARM and s.alarm_name.startswith("SUPPLY_"):
                self.tend_supply()
            elif s.state == State.ALARM:
                self.command("reset_alarm")
            elif s.state == State.BOOT:
                self.command("home")
                self._wait(lambda: self.status().state != State.HOMING and self.status().state != State.BOOT, 20)
                continue
            elif s.state in (State.IDLE, State.MANUAL):
                self.command("auto_on")
            elif s.state == State.PAUSED:
                self.command("resume")
            time.sleep(0.3)
        self.problem("recovered", f"after {why} the line was not back in auto in {RECOVER_S:g} s "
                                  f"(PLC {self.status().state.name} {self.status().alarm_name})")

    # ---- the faults ------------------------------------------------------------------------------------------
    def inject(self, kind: str) -> None:
        rng = self.rng
        self.counts[kind] += 1
        if kind == "estop":
            if rng.random() < 0.5:
                self.world.set_fault("estop", True)
            else:
                self.command("estop")
            time.sleep(rng.uniform(0.1, 1.0))
            self.recover("an e-stop")
        elif kind == "power_cycle":
            self.faults.set("plc_power_cycle", round(rng.uniform(0.2, 2.0), 2))
            self._wait(lambda: not self.rt.faults.booting(), 5)
            time.sleep(0.5)  # the host sees the PLC back before the operator acts
            self.recover("a power cycle")
        elif kind == "host_kill":
            self.service.stop()
            time.sleep(rng.uniform(0.0, 2.0))
            self.service = self._start_host()
            if not self._wait(lambda: self._tended() and self._in_auto(), AUTO_BACK_S):
                self.problem("auto after host kill", f"kill {self.counts[kind]}: PLC {self.status().state.name} "
                                                     f"{self.status().alarm_name} {AUTO_BACK_S:g} s after the restart")
                self.recover("a host kill")
        elif kind == "drop_replies":
            self.faults.set("bus_drop_next", rng.randint(1, 6))
        elif kind == "slow_replies":
            self.faults.set("bus_delay_s", round(rng.uniform(0.1, 0.6), 2))
            time.sleep(rng.uniform(0.5, 2.0))
            self.faults.set("bus_delay_s", 0.0)
        elif kind == "stall":
            self._wait(lambda: self.status().state == State.AUTO_WORKING, 3.0)  # a stall shows only in a move
            axis = rng.choice("xyz")
            self.faults.set(f"{axis}_stall", True)
            time.sleep(rng.uniform(0.3, 1.0))
            self.faults.set(f"{axis}_stall", False)
            self.recover(f"an {axis.upper()} stall")
        elif kind == "jam":
            self._wait(lambda: self.status().belt_run, 3.0)  # a blocked motor shows only while the belt runs
            self.world.set_fault("motor_blocked", True)
            time.sleep(rng.uniform(0.5, 2.0))
            self.world.set_fault("motor_blocked", False)
            self.recover("a jam")

    def _tended(self) -> bool:
        """The operator's one task while the host comes back: an exhausted supply tray is no fault of the kill."""
        self.tend_supply()
        return True

    def _in_auto(self) -> bool:
        s = self.status()
        return s.state.is_auto and not s.alarm_code

    # ---- the run ---------------------------------------------------------------------------------------------
    def run(self, timeout_s: float) -> None:
        self._wait(lambda: self.service.plc.health.ok, 30)
        self.recover("the start")
        deadline = time.monotonic() + timeout_s
        next_fault = time.monotonic() + self.rng.uniform(*self.gap_s)
        while len(self.world.finished) < self.trays and time.monotonic() < deadline:
            self.tend_supply()
            if not self._in_auto() and self.status().state != State.ALARM:
                self.recover("an unexpected stop")
            more = self.most is None or sum(self.counts.values()) < self.most
            if more and time.monotonic() >= next_fault and self.world.captures:
                self.inject(self.rng.choices(self.kinds, self.weights)[0])
                next_fault = time.monotonic() + self.rng.uniform(*self.gap_s)
            time.sleep(0.05)
        if len(self.world.finished) < self.trays:
            self.problem("finished", f"{len(self.world.finished)} of {self.trays} trays left the belt in {timeout_s:g} s")
        # the host takes the last pictures and closes the last records
        self._wait(lambda: self._host_caught_up() and not self.service.records.open_trays(), 60)
        work = self.service.line.jobs.work  # what the host still holds, for the check's words
        self.held_at_end = {work.pending.tray_id: f"in hand, phase {work.phase.value}, {work.note!r}"} if work else {}
        self.held_at_end |= {p.tray_id: "pictured, waiting for the station" for p in self.service.line.intake.pending.values()}

    def _host_caught_up(self) -> bool:
        intake = self.service.line.intake
        return intake.last_capture == self.status().capture_seq and not intake.in_flight

    def stop(self) -> None:
        self.service.stop()
        self.emulator.stop()


def checks(run: ChaosRun) -> dict[str, str]:
    """Each check: "held", or "FAILED: what"."""
    from host.records import Records

    records = Records(run.work_dir / "records.db")
    try:
        rows = records.tray_rows()
        world_trays = [t for t in run.world.trays.values() if t.captures]
        by_capture = Counter(r["capture_seq"] for r in rows)
        lost = [f"tray {t.tray_id} (capture {c})" for t in world_trays for c in t.captures if not by_capture[c]]
        twice = [f"capture {c}: {n} records" for c, n in by_capture.items() if n > 1]
        run.problems.setdefault("no record lost", []).extend(lost + twice)

        tray_of_capture = {c: t for t in world_trays for c in t.captures}
        culled_twice, healthy = [], []
        for r in rows:
            tray = tray_of_capture.get(r["capture_seq"])
            if tray is None:
                continue
            held = Counter(i for job in records.jobs(r["tray_id"]) for i in job.cells)
            for index, culls in enumerate(tray.culls):
                if len(culls) > held[index]:
                    culled_twice.append(f"tray {tray.tray_id} cell {index}: {len(culls)} culls, in {held[index]} jobs")
                for pulled in culls:
                    origin, cls = pulled.split(" ", 1)
                    if origin == "replant" and cls not in run.config.cull.classes and cls != "fallen":
                        judged = [c for job in records.jobs(r["tray_id"]) if job.round > 0
                                  for c in records.cells(r["tray_id"], job.round) if c.idx == index and c.action == "cull"]
                        text = f"tray {tray.tray_id} cell {index}: a {cls} replant pulled out"
                        if judged:  # the check's picture was classified unqualified: the classifier erred, not the line
                            run.misjudged.append(f"{text} (the check saw {judged[-1].cls}, round {judged[-1].round})")
                        else:
                            healthy.append(text + " by a retry no check asked for")
        run.problems.setdefault("no cell culled twice", []).extend(culled_twice)
        unrecorded = [f"tray {tray_of_capture[r['capture_seq']].tray_id} ({r['status']}): "
                      f"{sum(map(len, tray_of_capture[r['capture_seq']].culls))} culls, no job recorded"
                      for r in rows if r["capture_seq"] in tray_of_capture and not records.jobs(r["tray_id"])
                      and any(tray_of_capture[r["capture_seq"]].culls)]
        run.problems.setdefault("no work unrecorded", []).extend(unrecorded)
        run.problems.setdefault("no healthy seedling culled by a retry", []).extend(healthy)

        unfinished = [f"tray {r['tray_id']}: {r['status']} ({run.held_at_end.get(r['tray_id'], 'not held by the host')}; "
                      f"PLC {run.status().state.name})" for r in rows if r["status"] not in FINAL_STATUSES]
        run.problems.setdefault("every tray in a final state", []).extend(unfinished)
        no_picture = [f"tray {r['tray_id']} (capture {r['capture_seq']}): {r['close_reason']}" for r in rows
                      if r["status"] == "passed" and "no picture" in (r["close_reason"] or "")
                      and run.world.capture(r["capture_seq"]) is not None]
        run.problems.setdefault("no tray passed for a picture the camera had", []).extend(no_picture)
        unchecked = []
        for r in rows:
            done = [j for j in records.jobs(r["tray_id"]) if j.status == "done"]
            verified = [i for i in records.images(r["tray_id"]) if i["purpose"] == "verify"]
            if r["status"] == "done" and len(verified) < len(done):
                unchecked.append(f"tray {r['tray_id']}: {len(done)} jobs done, {len(verified)} checks")
        run.problems.setdefault("every completed job checked", []).extend(unchecked)

        totals = records.statistics()["totals"]
        sums = []
        if totals["trays"] != len(rows) or sum(totals["trays_by_status"].values()) != len(rows):
            sums.append(f"trays {totals['trays']}, by status {totals['trays_by_status']}, rows {len(rows)}")
        done = [r for r in rows if r["status"] == "done"]
        for key in ("culled", "replanted", "failed_cells", "not_culled", "replant_failed"):
            if totals[key] != sum(r[key] or 0 for r in done):
                sums.append(f"{key}: totals {totals[key]} != trays {sum(r[key] or 0 for r in done)}")
        run.problems.setdefault("totals equal the sum of the trays", []).extend(sums)
        run.problems.setdefault("auto after host kill", [])
        run.problems.setdefault("recovered", [])
        run.trays_by_status = dict(Counter(r["status"] for r in rows))
    finally:
        records.close()
    return {name: "held" if not found else f"FAILED: {len(found)}: " + "; ".join(found[:5])
            for name, found in run.problems.items()}


def chaos(trays: int = 40, seed: int = 0, timeout_s: float = 900.0, **draw) -> dict:
    """The run and its checks; `draw`: ChaosRun's kinds, weights, gap_s and most."""
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-chaos-") as work:
        run = ChaosRun(trays, seed, Path(work), **draw)
        try:
            run.run(timeout_s)
        finally:
            run.stop()
        results = checks(run)
    return {
        "trays": trays,
        "seed": seed,
        "faults": {kind: run.counts[kind] for kind in run.kinds},
        "trays_by_status": run.trays_by_status,
        "checks": results,
        "healthy_replants_culled_on_the_checks_word": run.misjudged,  # the classifier's errors, not the line's
        "ok": all(v == "held" for v in results.values()),
        "chaos_wall_s": round(time.perf_counter() - started, 1),
    }


def run(quick: bool = False, trays: int | None = None, seed: int = 0) -> dict:
    return chaos(trays if trays is not None else (4 if quick else 40), seed)
